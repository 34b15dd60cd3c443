"""``autopilot run`` in real time against the HIL plant starts from the thrust the plant's thrusters hold.

With ``[initial] thrusters = "trim"`` the plant holds the hover trim until the loop flies it (paper-helix: −120.4 N
on each heave thruster). The loop's lag model and predictor used to start from 0 N in real time (only lockstep
passed the trim), so its first period was a thrust step; offline, that start alone took the shipped paper law to
2.3 m after 20 s against 0.080 m (docs/design.md §8.7). The oracle is the plant's own truth log: the thrust its
thrusters produced in its first frame.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hil_plant.truth_log import load_truth
from tests.procs import end_processes, free_udp_port

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(ROOT))


@pytest.mark.realtime
def test_a_realtime_run_against_the_plant_starts_from_the_thrust_it_holds(tmp_path):
    port = free_udp_port()
    procs = []
    try:
        procs.append(subprocess.Popen([sys.executable, "-m", "hil_plant", "--scenario", "paper-helix", "--mode",
                                       "realtime", "--url", f"udpout:127.0.0.1:{port}", "--duration", "12",
                                       "--run-dir", str(tmp_path / "plant")], env=ENV, cwd=ROOT,
                                      stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        ap = subprocess.Popen([sys.executable, "-m", "autopilot", "run", "--connect", f"udpin:127.0.0.1:{port}",
                               "--scenario", "paper-helix", "--duration", "2", "--json", "--quiet",
                               "--log-dir", str(tmp_path / "ap")], env=ENV, cwd=ROOT, stdin=subprocess.DEVNULL,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        procs.append(ap)
        out, err = ap.communicate(timeout=120)
        assert ap.returncode in (0, 4), err[-2000:]  # a 2 s run is judged, not asserted on
    finally:
        end_processes(*procs)
    config = json.loads((tmp_path / "ap" / "config.json").read_text())
    truth, _ = load_truth(tmp_path / "plant" / "truth.npz")
    held = truth["thrust_N"][0]
    assert np.abs(held[2:]).min() > 100.0  # the heave thrusters hold the trim (−120.4 N)
    assert config["initial_thrust_N"] == pytest.approx(list(held), abs=1e-9)
