"""One lockstep run of ``autopilot run --gcs`` against the HIL plant, driven by a pymavlink ground station over
the ground station's own endpoint, then ``autopilot replay`` of it.

The ground station (tests/test_gcs_harness.py) does, in order: a mode request from system 42 (not allowed); a
parameter read, set, read back, and sets out of range; a mission upload with its third item lost once (the
protocol's retry), a download; bad uploads (NaN, an unknown command, a frame we do not fly, more items than
announced), each followed by a download; AUTO; a GUIDED target; HOLD; a clear and a download. Each test below
judges one part of that script from what the ground station heard, with oracles outside the code under test:
the scenario file's helix in closed form, the scenario's gain from its TOML, the MAVLink spec's result codes,
the items as sent. The replay test then asks ``autopilot replay`` for the run bit for bit (commands, cycle rows
and what we told the ground station).

One run for all (a module fixture): starting the two processes costs about 2 s; the module takes 12–15 s, the
replay 4–5 s of it.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
import tomllib

import numpy as np
import pytest

from auv.wire.mavlink import mavlink2 as M
from tests.test_gcs_harness import AUTO, GUIDED, HOLD, ROOT, Flight, item_int

L = M.MAV_FRAME_LOCAL_NED
NAN = float("nan")
SCENARIO = "bluerov-helix"
DURATION_S = 20.0
"""Plant time of the run. Measured: the script below ends at 8.5–10.5 s of plant time (it waits for four
1 Hz HEARTBEATs and one 1 s mission retry; lockstep at 3–5× real time on the shared 2 cores); 20 s leaves it
about 2× that."""
GOOD = [(0, L, 16, 0, 0, 0, 0, 0, 0, 0),
        (1, L, 178, 1, 0.4, -1, 0, 0, 0, 0),
        (2, L, 16, 1, 0.5, 0, NAN, 10.0, -4.0, 0.5),
        (3, L, 16, 0, 1.0, 0, NAN, 7.5, -6.5, 1.0)]
BAD = {  # name: (items, the MAV_MISSION_RESULT the spec gives for it)
    "nan_hold_time": ([GOOD[0], (1, L, 16, NAN, 0.5, 0, NAN, 1.0, 2.0, 1.0)], M.MAV_MISSION_INVALID_PARAM1),
    "nan_depth": ([GOOD[0], (1, L, 16, 0, 0.5, 0, NAN, 1.0, 2.0, NAN)], M.MAV_MISSION_INVALID_PARAM7),
    "unknown_command": ([GOOD[0], (1, L, 31999, 0, 0, 0, 0, 1.0, 2.0, 1.0)], M.MAV_MISSION_UNSUPPORTED),
    "body_frame": ([GOOD[0], (1, M.MAV_FRAME_BODY_FRD, 16, 0, 0, 0, NAN, 1.0, 2.0, 1.0)],
                   M.MAV_MISSION_UNSUPPORTED_FRAME),
}


def _helix(t: float):
    """bluerov-helix's reference from its TOML, in closed form: radius 10 m, 0.02 rad/s, direction −1 (clockwise
    seen from above, so east decreases at first), climbing 0.02 m/s, centred at the origin."""
    sc = tomllib.loads((ROOT / "auv" / "config" / "scenarios" / f"{SCENARIO}.toml").read_text())["reference"]
    r, w, d, c = sc["radius_m"], sc["omega_radps"], sc["direction"], sc["climb_mps"]
    return r * math.cos(w * t), d * r * math.sin(w * t), -c * t


def _try(out: dict, key: str, fn):
    """Run one step of the script; a step that times out records None (its test fails, the others still run)."""
    try:
        out[key] = fn()
    except AssertionError as exc:
        out[key] = None
        out.setdefault("errors", []).append(f"{key}: {exc}")


def _script(f: Flight) -> dict:
    st = f.station
    out: dict = {}
    st.connect()
    out["target"] = st.target

    # a mode request from a system that is not allowed (the run obeys 255 only)
    other = f.station_as(42)
    other.heartbeat()
    _try(out, "denied_ack", lambda: other.set_mode(GUIDED))
    _try(out, "hb_after_denied", lambda: st.wait_type("HEARTBEAT", 5.0))
    _try(out, "ref_after_denied", lambda: st.wait_type("POSITION_TARGET_LOCAL_NED", 5.0))

    # parameters: read, set, read back, refused out of range
    _try(out, "lam1_read", lambda: st.param_read("NNB_LAM1"))
    _try(out, "lam1_set", lambda: st.param_set("NNB_LAM1", 55.0))
    _try(out, "lam1_back", lambda: st.param_read("NNB_LAM1"))
    _try(out, "lam1_too_big", lambda: st.param_set("NNB_LAM1", 5000.0))
    _try(out, "speed_too_big", lambda: st.param_set("GUID_SPEED", 0.6))
    _try(out, "speed_back", lambda: st.param_read("GUID_SPEED"))
    _try(out, "lam1_from_42", lambda: other.param_set("NNB_LAM1", 70.0))
    _try(out, "lam1_final", lambda: st.param_read("NNB_LAM1"))

    # a mission, its item 2 lost once, then downloaded
    _try(out, "upload", lambda: st.upload(GOOD, drop_first_of=2))
    _try(out, "download", lambda: st.download())
    for name, (items, _) in BAD.items():
        _try(out, f"bad_{name}", lambda items=items: st.upload(items))
        _try(out, f"after_{name}", lambda: st.download())

    # more items than announced: count 2, then an item seq 2 (MAV_MISSION_INVALID_SEQUENCE)
    def count_mismatch():
        ts, tc = st.target
        st.drain()
        st.send(M.MAVLink_mission_count_message(ts, tc, 2, M.MAV_MISSION_TYPE_MISSION))
        st.wait_type("MISSION_REQUEST_INT", 5.0, seq=0)
        st.send(item_int(ts, tc, (2, L, 16, 0, 0, 0, NAN, 1.0, 2.0, 1.0)))
        return st.wait_type("MISSION_ACK", 5.0)
    _try(out, "bad_count", count_mismatch)
    _try(out, "after_count", lambda: st.download())

    # modes: AUTO (the mission), GUIDED by a target, HOLD
    _try(out, "auto_ack", lambda: st.set_mode(AUTO))
    _try(out, "hb_auto", lambda: st.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 191
                                         and m.custom_mode == AUTO, 5.0, "HEARTBEAT in AUTO"))
    st.goto(12.0, -6.0, 1.0)
    _try(out, "hb_guided", lambda: st.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 191
                                           and m.custom_mode == GUIDED, 5.0, "HEARTBEAT in GUIDED"))
    _try(out, "guided_ref", lambda: st.wait_type("POSITION_TARGET_LOCAL_NED", 5.0))
    _try(out, "hold_ack", lambda: st.set_mode(HOLD))
    _try(out, "hb_hold", lambda: st.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 191
                                         and m.custom_mode == HOLD, 5.0, "HEARTBEAT in HOLD"))

    def clear():
        ts, tc = st.target
        st.drain()
        st.send(M.MAVLink_mission_clear_all_message(ts, tc, M.MAV_MISSION_TYPE_MISSION))
        return st.wait_type("MISSION_ACK", 5.0)
    _try(out, "clear", clear)
    _try(out, "after_clear", lambda: st.download())
    out["script_end_ref"] = st.wait_type("POSITION_TARGET_LOCAL_NED", 5.0).time_boot_ms / 1e3
    out["rc"] = f.finish()
    out["texts"] = st.texts()
    out["texts_42"] = other.texts()
    return out


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    f = Flight(tmp_path_factory.mktemp("gcs-session"), SCENARIO, DURATION_S)
    try:
        out = _script(f)
    finally:
        f.close()
    print(json.dumps({k: v for k, v in out.items() if k in ("errors", "script_end_ref", "rc", "texts", "texts_42")},
                     indent=1))
    return f, out


def _same_items(got, sent) -> bool:
    """MISSION_ITEM_INTs downloaded equal to the items sent (x/y in the frame's integer units, the params and z
    as the float32 the wire carries, NaN = NaN)."""
    def eq(a, b):
        a, b = float(np.float32(a)), float(np.float32(b))
        return (math.isnan(a) and math.isnan(b)) or a == b

    if len(got) != len(sent):
        return False
    for m, (seq, frame, cmd, p1, p2, p3, p4, x, y, z) in zip(got, sent):
        want = item_int(0, 0, (seq, frame, cmd, p1, p2, p3, p4, x, y, z))
        if (m.seq, m.frame, m.command, m.x, m.y) != (want.seq, want.frame, want.command, want.x, want.y):
            return False
        if not all(eq(float(getattr(m, k)), float(getattr(want, k))) for k in ("param1", "param2", "param3",
                                                                              "param4", "z")):
            return False
    return True


def test_the_script_ran_in_the_run(session):
    _, out = session
    assert out.get("errors") is None, out.get("errors")
    assert out["rc"] == 0
    assert out["target"] == (1, 191)  # the vehicle's system, MAV_COMP_ID_ONBOARD_COMPUTER


def test_a_mode_request_from_a_system_not_allowed_is_denied_and_nothing_changes(session):
    f, out = session
    ack = out["denied_ack"]
    assert ack.result == M.MAV_RESULT_DENIED and (ack.target_system, ack.target_component) == (42, 190)
    assert out["hb_after_denied"].custom_mode == 32  # still PATH: the scenario's helix
    ref = out["ref_after_denied"]
    t = ref.time_boot_ms / 1e3
    # the reference is still the helix of the scenario file (float32 on the wire; the reference may lead the
    # loop time by the predictor's horizon: 0.2 m/s × 0.05 s = 0.01 m)
    assert math.dist((ref.x, ref.y, ref.z), _helix(t)) < 0.01


def test_parameters_set_read_back_and_refused_end_to_end(session):
    _, out = session
    want = tomllib.loads((ROOT / "auv" / "config" / "scenarios" / f"{SCENARIO}.toml").read_text())
    assert out["lam1_read"].param_value == pytest.approx(want["controller"]["all"]["lambda1"], rel=1e-7)
    assert out["lam1_set"].param_value == 55.0
    assert out["lam1_back"].param_value == 55.0
    assert out["lam1_too_big"].param_value == 55.0  # refused (range 0.1 … 1000): the unchanged value
    assert out["speed_too_big"].param_value == pytest.approx(0.3, rel=1e-7)  # bluerov's cruise; max 0.5
    assert out["speed_back"].param_value == pytest.approx(0.3, rel=1e-7)
    assert out["lam1_from_42"].param_value == 55.0  # system 42 may read, not set
    assert out["lam1_final"].param_value == 55.0
    for m in (out["lam1_read"], out["lam1_set"], out["lam1_too_big"]):
        assert m.param_type == M.MAV_PARAM_TYPE_REAL32 and m.param_count > 40


def test_upload_with_a_lost_item_and_download(session):
    _, out = session
    ack, requests = out["upload"]
    assert ack.type == M.MAV_MISSION_ACCEPTED
    assert requests == [0, 1, 2, 2, 3]  # item 2 was asked for again after we did not answer (the retry)
    assert _same_items(out["download"], GOOD)


@pytest.mark.parametrize("name", list(BAD) + ["count"])
def test_a_bad_upload_is_refused_with_its_code_and_the_old_mission_kept(session, name):
    _, out = session
    if name == "count":
        want, ack, after = M.MAV_MISSION_INVALID_SEQUENCE, out["bad_count"], out["after_count"]
    else:
        want, (ack, _), after = BAD[name][1], out[f"bad_{name}"], out[f"after_{name}"]
    assert ack.type == want, (ack.type, want)
    assert _same_items(after, GOOD)  # the mission uploaded before is still there, item for item


def test_modes_switch_and_are_announced_in_the_heartbeat(session):
    _, out = session
    assert out["auto_ack"].result == M.MAV_RESULT_ACCEPTED and out["hb_auto"].custom_mode == AUTO
    assert out["hb_auto"].base_mode & M.MAV_MODE_FLAG_AUTO_ENABLED
    assert out["hb_guided"].custom_mode == GUIDED
    assert out["hold_ack"].result == M.MAV_RESULT_ACCEPTED and out["hb_hold"].custom_mode == HOLD


def test_clear_empties_the_mission(session):
    _, out = session
    assert out["clear"].type == M.MAV_MISSION_ACCEPTED and out["after_clear"] == []


def test_the_run_replays_bit_for_bit(session):
    """``autopilot replay`` of the run above (mode changes, a target, uploads good and bad, parameter changes):
    exit 0, the thruster commands, the cycle rows and what we told the ground station identical."""
    f, out = session
    assert out["rc"] == 0
    r = subprocess.run([sys.executable, "-m", "autopilot", "replay", "--json", "--no-out", str(f.dir / "ap")],
                       capture_output=True, text=True, timeout=60, cwd=f.dir)
    assert r.returncode == 0, r.stderr[-2000:]
    rep = json.loads(r.stdout)
    assert rep["complete"] and rep["cycles"] == rep["recorded_cycles"] == round(DURATION_S * 100)
    assert rep["compared"] == rep["identical"] == rep["recorded_commands"] > 0 and rep["max_abs_diff"] == 0.0
    assert rep["rows_compared"] == rep["rows_identical"] > 0
    assert rep["gcs_out_recorded"] == rep["gcs_out_replayed"] == rep["gcs_out_identical"] > 0
    assert rep["inbound_left"] == 0


def test_refusals_and_mode_changes_are_told_on_the_gcs_endpoint(session):
    """docs/ground-station.md: a refused request gets 'a STATUSTEXT naming the system', mode changes are
    announced in STATUSTEXT. The ground station on our own endpoint must hear them."""
    _, out = session
    assert any("from system 42 refused" in t for t in out["texts_42"]), out["texts_42"]
    assert any("AUTO" in t for t in out["texts"]), out["texts"]
