"""Lockstep flight against the HIL plant with sensors at the rates an ArduSub vehicle with a DVL gives.

``hil-plant --stream ATTITUDE=50 --stream ATTITUDE_QUATERNION=0 --stream LOCAL_POSITION_NED=10``: the
attitude and its rates at 50 Hz (Euler ATTITUDE, as ArduSub streams it), position and velocity at 10 Hz
(a DVL's rate); HIGHRES_IMU, the lockstep frame marker, still comes every frame (100 Hz body rates).
The loop asks the vehicle for every stream at its own rate until the inputs arrive
(SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM), and the plant obeys, so here those requests are dropped
on the way out (:class:`SensorRateVehicle`): a DVL's rate is the sensor's, not the one asked for.

Measured (true position error, max over the last half, from the plant's truth log), full rate → these
rates: paper-helix 20 s 0.0808 → 0.0855 m (×1.06), bluerov-helix 40 s 0.0668 → 0.0712 m (×1.07); with
position at 25 Hz ×1.00 / ×1.06. At 5 Hz neither flies (paper-helix diverges at 34 m, bluerov-helix
1.7 m): the velocity comes in the same message, and the velocity loops do not stand its 0–200 ms hold
(the position between samples is propagated; the velocity would need an IMU-aided or model-based
estimate, as a real vehicle's EKF gives between DVL fixes).
"""
import pytest

import autopilot.sim.demo as demo_mod
from auv.wire.mavlink import mavlink2
from autopilot.io.mavlink_link import MavlinkLink

STREAMS = ("--stream", "ATTITUDE=50", "--stream", "ATTITUDE_QUATERNION=0", "--stream", "LOCAL_POSITION_NED=10")
FACTOR = 1.25
"""Sensor-rate error / full-rate error, at most (measured 1.06 and 1.07)."""
CASES = [("paper-helix", 20.0), ("bluerov-helix", 40.0)]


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
    demo = demo_mod.Demo(demo_mod.DemoOptions(scenario=scenario, duration_s=duration_s, run_dir=str(run_dir),
                                              plant_args=tuple(plant_args)))
    s = demo.run()
    return s, demo.runner


@pytest.mark.parametrize("scenario, duration_s", CASES)
def test_lockstep_at_ardusub_rates_tracks_near_full_rate(tmp_path, monkeypatch, scenario, duration_s):
    full, _ = _fly(tmp_path, monkeypatch, scenario, duration_s)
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
