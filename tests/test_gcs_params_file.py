"""``autopilot run --params FILE`` and ``--save-params FILE`` end to end against the HIL plant (lockstep).

A MAVProxy-format file sets a gain and a guidance limit before the first cycle; a ground station reads them back
over the link (the oracle: the PARAM_VALUE the component sends, not the store); at the end ``--save-params`` writes
the values in use, which pymavlink's own parameter-file reader loads. A bad file refuses the run (exit 2, the file,
the line and the name in the message) before anything is commanded: no run directory summary, no thrust.
"""
from __future__ import annotations

import subprocess
import sys

import pytest

from tests.test_gcs_harness import ROOT, Flight

def test_a_parameter_file_is_in_use_from_the_first_cycle_and_saved_at_the_end(tmp_path):
    pfile = tmp_path / "tune.parm"
    pfile.write_text("# bluerov-helix, a lower surge gain\nNNB_LAM1 40\nGUID_SPEED 0.25\n")
    saved = tmp_path / "saved.parm"
    f = Flight(tmp_path, "bluerov-helix", 8.0, ap_args=("--params", pfile, "--save-params", saved))
    try:
        f.station.connect()
        lam1 = f.station.param_read("NNB_LAM1").param_value
        speed = f.station.param_read("GUID_SPEED").param_value
        rc = f.finish()
    finally:
        f.close()
    assert rc == 0, f.stderr()
    assert lam1 == pytest.approx(40.0) and speed == pytest.approx(0.25, abs=1e-6)  # float32 on the wire
    from pymavlink import mavparm

    back = mavparm.MAVParmDict()
    back.load(str(saved))
    assert back["NNB_LAM1"] == pytest.approx(40.0) and back["GUID_SPEED"] == pytest.approx(0.25)
    assert (tmp_path / "ap" / "params.parm").read_text() == pfile.read_text()  # the copy replay loads
    from autopilot.replay.run import replay_run

    r = replay_run(tmp_path / "ap").result  # the file applied before the first cycle in the replay too
    assert r["first_divergence"] is None and r["first_row_divergence"] is None and r["compared"] > 0, r


def test_a_bad_parameter_file_refuses_the_run_naming_the_line(tmp_path):
    pfile = tmp_path / "bad.parm"
    pfile.write_text("NNB_LAM1 40\nNNB_LAMBDA9 1\n")
    out = subprocess.run([sys.executable, "-m", "autopilot", "run", "--connect", "udpin:127.0.0.1:9",
                          "--params", str(pfile), "--vehicle-timeout", "0.5", "--log-dir", str(tmp_path / "ap")],
                         cwd=ROOT, capture_output=True, text=True, timeout=60)
    # checked before the wait for the vehicle (nobody answers on port 9: that wait would end with exit 3)
    assert out.returncode == 2, out.stderr
    assert f"{pfile}:2" in out.stderr and "NNB_LAMBDA9" in out.stderr, out.stderr
    assert "HEARTBEAT" not in out.stderr, out.stderr  # refused before waiting
