"""Lockstep flight against the HIL plant with sensors at the rates an ArduSub vehicle with a DVL gives.

``hil-plant --stream ATTITUDE=50 --stream ATTITUDE_QUATERNION=0 --stream LOCAL_POSITION_NED=10``: the
attitude and its rates at 50 Hz (Euler ATTITUDE, as ArduSub streams it), position and velocity at 10 Hz
(a DVL's rate); HIGHRES_IMU, the lockstep frame marker, still comes every frame (100 Hz body rates).
The loop asks the vehicle for every stream at its own rate until the inputs arrive
(SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM), and the plant obeys, so here those requests are dropped
on the way out (:class:`SensorRateVehicle`): a DVL's rate is the sensor's, not the one asked for.

Measured (true position error, max over the last half, from the plant's truth log), full rate → these
rates: bluerov-helix 40 s 0.0669 → 0.0698 m (×1.04; its velocity propagated between fixes, ``[filter]
velocity_between_fixes = "model"``; held: 0.0711 m); paper-helix 20 s without the law's roll/pitch attitude
feedback (``attitude_gain = [0, 0]``) 0.0811 → 0.0926 m (×1.14). With the shipped feedback (k = 1/s) the
paper vehicle does not stand a held position: at 10 Hz and at 25 Hz alike an oscillation of the rate loops
grows from about 10 s (0.0785 → 2.55 m at 10 Hz; 2.45 m at 25 Hz; k = 0.3/s 0.103 m, k = 0.5/s 0.124 m,
k = 2/s 0.95 m), while the 50 Hz ATTITUDE alone costs nothing (0.0785 m). The stability model of the gain
schedule has one loop delay, the rate sample's age, and does not see the hold of the velocity samples; an
open defect (issue 12's note), kept here as a strict xfail. (Before the plant delivered its thrusters' exact
impulse and before the attitude feedback: 0.0808 → 0.0855 m.) At 5 Hz (the velocity in the same message,
held for up to 200 ms) paper-helix does not fly (10.7 m), and bluerov-helix flies with its velocity
propagated between fixes (0.0762 m, ×1.14; held, 1.38 m: the last test).
"""
from pathlib import Path

import pytest

import autopilot.sim.demo as demo_mod
from auv.wire.mavlink import mavlink2
from autopilot.io.mavlink_link import MavlinkLink

STREAMS = ("--stream", "ATTITUDE=50", "--stream", "ATTITUDE_QUATERNION=0", "--stream", "LOCAL_POSITION_NED=10")
FACTOR = 1.25
"""Sensor-rate error / full-rate error, at most (measured 1.14 and 1.04)."""
CASES = [
    pytest.param("paper-helix", 20.0, marks=pytest.mark.xfail(
        strict=True, reason="the attitude feedback with a held position grows an oscillation (module docstring)")),
    ("paper-helix-no-attitude-feedback", 20.0),
    ("bluerov-helix", 40.0),
]


def _scenario(tmp_path, name: str) -> str:
    """A scenario name, or paper-helix with ``attitude_gain = [0, 0]`` written to a file (``…-no-attitude-…``)."""
    if name != "paper-helix-no-attitude-feedback":
        return name
    src = (Path(__file__).resolve().parents[1] / "auv" / "config" / "scenarios" / "paper-helix.toml").read_text()
    path = tmp_path / f"{name}.toml"
    path.write_text(src.replace('name = "paper-helix"', f'name = "{name}"')
                    + "\n[controller.all]\nattitude_gain = [0.0, 0.0]\n")
    return str(path)


class SensorRateVehicle(MavlinkLink):
    """The demo's link with our stream requests dropped on the way out (see the module docstring)."""

    def send(self, msg) -> bool:
        kind = msg.get_type()
        if kind == "REQUEST_DATA_STREAM" or (kind == "COMMAND_LONG"
                                             and msg.command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL):
            return True
        return super().send(msg)


def _fly(tmp_path, monkeypatch, scenario, duration_s, plant_args=()):
    monkeypatch.setattr(demo_mod, "MavlinkLink", SensorRateVehicle)
    run_dir = tmp_path / f"{scenario}-{'rates' if plant_args else 'full'}"
    demo = demo_mod.Demo(demo_mod.DemoOptions(scenario=_scenario(tmp_path, scenario), duration_s=duration_s,
                                              run_dir=str(run_dir),
                                              plant_args=tuple(plant_args)))
    s = demo.run()
    return s, demo.runner


@pytest.fixture(scope="module")
def full_rate(tmp_path_factory):
    """The full-rate flight of a scenario, flown once for the module (the 5 Hz test compares with the same one)."""
    flown: dict = {}

    def get(scenario: str, duration_s: float) -> dict:
        if (scenario, duration_s) not in flown:
            with pytest.MonkeyPatch.context() as mp:
                flown[scenario, duration_s] = _fly(tmp_path_factory.mktemp("full"), mp, scenario, duration_s)[0]
        return flown[scenario, duration_s]

    return get


@pytest.mark.parametrize("scenario, duration_s", CASES)
def test_lockstep_at_ardusub_rates_tracks_near_full_rate(tmp_path, monkeypatch, full_rate, scenario, duration_s):
    full = full_rate(scenario, duration_s)
    slow, runner = _fly(tmp_path, monkeypatch, scenario, duration_s, STREAMS)
    for s in (full, slow):
        assert s["diverged_at_s"] is None and s["mode"] == "lockstep"
    hold = runner.hold
    assert hold.interval_s("LOCAL_POSITION_NED") == pytest.approx(0.1)  # the plant kept the DVL's rate
    assert hold.interval_s("ATTITUDE") == pytest.approx(0.02) and hold.get("ATTITUDE_QUATERNION") is None
    assert not any(text.startswith("FAILSAFE") for _, text in runner.events)
    ratio = slow["max_pos_err_last_half_m"] / full["max_pos_err_last_half_m"]
    print(f"{scenario}: full rate {full['max_pos_err_last_half_m']:.4f} m, "
          f"ATTITUDE 50 Hz + position 10 Hz {slow['max_pos_err_last_half_m']:.4f} m (x{ratio:.3f})")
    assert ratio < FACTOR


STREAMS_5HZ = ("--stream", "ATTITUDE=50", "--stream", "ATTITUDE_QUATERNION=0", "--stream", "LOCAL_POSITION_NED=5")
FACTOR_5HZ = 1.4
"""bluerov-helix at 5 Hz position / full rate, at most (measured 1.14: 0.0762 against 0.0669 m)."""


def test_bluerov_at_5hz_position_flies_with_the_velocity_propagated_between_fixes(tmp_path, monkeypatch, full_rate):
    """ArduSub's rates with a slow DVL: position and velocity at 5 Hz. With the velocity held between fixes
    this left the path (1.38 m; in real time 1.63 m, 90 % saturated); propagated with the nominal model's
    acceleration and the bias learnt from the fixes (tests/test_velocity_between_fixes.py) it flies."""
    full = full_rate("bluerov-helix", 40.0)
    slow, runner = _fly(tmp_path, monkeypatch, "bluerov-helix", 40.0, STREAMS_5HZ)
    assert slow["diverged_at_s"] is None and runner.hold.interval_s("LOCAL_POSITION_NED") == pytest.approx(0.2)
    assert not any(text.startswith("FAILSAFE") for _, text in runner.events)
    ratio = slow["max_pos_err_last_half_m"] / full["max_pos_err_last_half_m"]
    print(f"bluerov-helix: full rate {full['max_pos_err_last_half_m']:.4f} m, position 5 Hz "
          f"{slow['max_pos_err_last_half_m']:.4f} m (x{ratio:.3f})")
    assert ratio < FACTOR_5HZ
