"""The failsafes one by one (autopilot.safety.*), pure: message → trigger, debounce, unknown values, off.

Messages are built with pymavlink's own constructors (the wire format the vehicle sends), not with
the project's encoders, so a wrong field in an encoder cannot hide a wrong decoder here.
"""
import argparse
import math

import numpy as np
import pytest

from auv.wire.mavlink import mavlink2
from autopilot.routes.options import add_run_arguments, safety_config
from autopilot.safety.battery import BatteryFailsafe
from autopilot.safety.config import SafetyConfig
from autopilot.safety.envelope import EnvelopeFailsafe
from autopilot.safety.estimator import EstimatorFailsafe
from autopilot.safety.leak import LeakFailsafe
from autopilot.safety.monitor import SafetyMonitor
from autopilot.safety.takeover import TakeoverFailsafe

M = mavlink2
UNKNOWN = 0xFFFF
GOOD_EKF = (M.EKF_ATTITUDE | M.EKF_VELOCITY_HORIZ | M.EKF_VELOCITY_VERT | M.EKF_POS_HORIZ_REL | M.EKF_POS_VERT_ABS)


def sys_status(mv, pct=-1):
    return M.MAVLink_sys_status_message(0, 0, 0, 0, mv, -1, pct, 0, 0, 0, 0, 0, 0)


def battery_status(cells_mv, pct=-1, function=M.MAV_BATTERY_FUNCTION_ALL, bid=0):
    cells = list(cells_mv) + [UNKNOWN] * (10 - len(cells_mv))
    return M.MAVLink_battery_status_message(bid, function, M.MAV_BATTERY_TYPE_LION, 32767, cells, -1, -1, -1, pct)


def heartbeat(armed, mode=19, autopilot=M.MAV_AUTOPILOT_ARDUPILOTMEGA):
    base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return M.MAVLink_heartbeat_message(M.MAV_TYPE_SUBMARINE, autopilot, base, mode, M.MAV_STATE_ACTIVE, 3)


def ekf(flags, var=0.1):
    return M.MAVLink_ekf_status_report_message(flags, var, var, var, var, 0.0)


def text(t, sev=M.MAV_SEVERITY_CRITICAL):
    return M.MAVLink_statustext_message(sev, t.encode(), 0, 0)


# ---------------------------------------------------------------- battery


def test_battery_trips_after_the_debounce_not_before():
    b = BatteryFailsafe(13.2, None, 10.0)
    assert b.on_message(sys_status(14800), 0.0) == (None, None)
    fault, warning = b.on_message(sys_status(13100), 1.0)
    assert fault is None and "13.10 V" in warning
    assert b.on_message(sys_status(13100), 10.99) == (None, None)  # 9.99 s low: not yet
    fault, _ = b.on_message(sys_status(13100), 11.0)  # 10 s low
    assert fault is not None and "13.10 V < 13.2 V" in fault
    assert b.on_message(sys_status(12000), 12.0) == (None, None)  # said once


def test_battery_sag_under_thrust_is_not_a_failsafe():
    b = BatteryFailsafe(13.2, None, 10.0)
    for k in range(100):  # 9 s low, 1 s recovered, for 100 s: never 10 s in a row
        mv = 12900 if k % 10 != 9 else 14000
        fault, _ = b.on_message(sys_status(mv), float(k))
        assert fault is None
    assert b.fault is None


def test_battery_unknown_values_change_nothing():
    b = BatteryFailsafe(13.2, 10.0, 0.0)
    for m in (sys_status(UNKNOWN), sys_status(0), battery_status([UNKNOWN]), sys_status(UNKNOWN, -1)):
        assert b.on_message(m, 0.0) == (None, None)
    assert b.fault is None and b.low_since_s is None
    b2 = BatteryFailsafe(13.2, None, 5.0)
    b2.on_message(sys_status(13000), 0.0)
    b2.on_message(sys_status(UNKNOWN), 3.0)  # an unknown reading in the middle does not reset the debounce
    fault, _ = b2.on_message(sys_status(13000), 5.0)
    assert fault is not None


def test_battery_status_sums_the_cells_and_reads_remaining():
    b = BatteryFailsafe(13.2, None, 0.0)
    assert b.on_message(battery_status([3400, 3400, 3400, 3400]), 0.0)[0] is None  # 13.6 V
    fault, _ = b.on_message(battery_status([3250, 3250, 3250, 3250]), 1.0)  # 13.0 V
    assert fault is not None and "13.00 V" in fault and "battery 0" in fault
    p = BatteryFailsafe(None, 10.0, 0.0)
    assert p.on_message(sys_status(16000, 11), 0.0)[0] is None
    fault, _ = p.on_message(sys_status(16000, 9), 1.0)
    assert fault is not None and "9 % < 10 %" in fault


def test_battery_of_the_avionics_and_config_off_are_ignored():
    b = BatteryFailsafe(13.2, None, 0.0)
    assert b.on_message(battery_status([5000], function=M.MAV_BATTERY_FUNCTION_AVIONICS), 0.0) == (None, None)
    off = BatteryFailsafe(None, None, 0.0)
    assert off.on_message(sys_status(1000, 1), 0.0) == (None, None) and off.fault is None


# ---------------------------------------------------------------- leak


def test_leak_statustext_latches_and_other_texts_do_not():
    lk = LeakFailsafe()
    assert lk.on_message(text("Depth sensor error!")) is None
    assert lk.on_message(text("Leak sensor configured")) is None
    fault = lk.on_message(text("Leak Detected"))
    assert fault == "vehicle leak: Leak Detected"
    assert lk.on_message(text("LEAK DETECTED")) is None and lk.fault == fault  # latched, said once
    assert LeakFailsafe(enabled=False).on_message(text("Leak Detected")) is None


# ---------------------------------------------------------------- estimator


def test_ekf_flags_unusable_is_missing_until_good_again():
    e = EstimatorFailsafe()
    assert e.on_message(ekf(GOOD_EKF), 0.0) is None and e.missing() == []
    bad = M.EKF_ATTITUDE | M.EKF_VELOCITY_VERT | M.EKF_POS_VERT_ABS | M.EKF_CONST_POS_MODE
    said = e.on_message(ekf(bad), 1.0)
    assert "no VELOCITY_HORIZ" in said and "no POS_HORIZ_REL" in said and "CONST_POS_MODE" in said
    assert len(e.missing()) == 1 and "POS_HORIZ_REL" in e.missing()[0]
    assert e.on_message(ekf(bad), 2.0) is None  # said once
    assert e.on_message(ekf(GOOD_EKF), 3.0) == "vehicle EKF healthy again" and e.missing() == []
    assert e.on_message(ekf(GOOD_EKF | M.EKF_UNINITIALIZED), 4.0) is not None


def test_ekf_variance_debounced_and_nan_is_high():
    e = EstimatorFailsafe(max_variance=0.8, debounce_s=2.0)
    e.on_message(ekf(GOOD_EKF, 0.9), 0.0)
    e.on_message(ekf(GOOD_EKF, 0.9), 1.99)
    assert e.missing() == []
    assert "variance 0.90" in e.on_message(ekf(GOOD_EKF, 0.9), 2.0) and e.missing()
    e.on_message(ekf(GOOD_EKF, 0.1), 3.0)
    assert e.missing() == []
    e.on_message(ekf(GOOD_EKF, math.nan), 4.0)
    e.on_message(ekf(GOOD_EKF, math.nan), 6.0)
    assert e.missing()
    flags_only = EstimatorFailsafe(max_variance=None)
    flags_only.on_message(ekf(GOOD_EKF, 5.0), 0.0)
    flags_only.on_message(ekf(GOOD_EKF, 5.0), 10.0)
    assert flags_only.missing() == []


def test_ekf_off_or_never_reported_checks_nothing():
    assert EstimatorFailsafe().missing() == []
    off = EstimatorFailsafe(enabled=False)
    assert off.on_message(ekf(0), 0.0) is None and off.missing() == []


# ---------------------------------------------------------------- pilot takeover


def test_disarm_after_engage_and_armed_is_a_takeover():
    t = TakeoverFailsafe()
    assert t.on_heartbeat(heartbeat(False)) is None
    t.engage()  # ACTIVE, the vehicle not armed yet (our arm request is on its way)
    assert t.on_heartbeat(heartbeat(False)) is None  # never armed: not a takeover
    assert t.on_heartbeat(heartbeat(True)) is None
    assert t.on_heartbeat(heartbeat(False)) == "pilot took over: vehicle disarmed"
    assert t.on_heartbeat(heartbeat(False)) is None  # said once


def test_mode_change_after_engage_is_a_takeover_and_release_rearms_the_watch():
    t = TakeoverFailsafe()
    t.on_heartbeat(heartbeat(True, mode=19))
    assert t.on_heartbeat(heartbeat(True, mode=2)) is None  # not engaged: the pilot's business
    t.engage()
    assert t.on_heartbeat(heartbeat(True, mode=2)) is None
    assert t.on_heartbeat(heartbeat(True, mode=9)) == "pilot took over: mode ALT_HOLD -> SURFACE"
    t.release()
    t.engage()  # the operator released: the mode now (SURFACE) is the loop's
    assert t.on_heartbeat(heartbeat(True, mode=9)) is None
    px4 = TakeoverFailsafe()
    px4.on_heartbeat(heartbeat(True, mode=1 << 16, autopilot=M.MAV_AUTOPILOT_PX4))
    px4.engage()
    assert "custom_mode 65536 -> custom_mode 131072" in px4.on_heartbeat(
        heartbeat(True, mode=2 << 16, autopilot=M.MAV_AUTOPILOT_PX4))
    off = TakeoverFailsafe(enabled=False)
    off.engage()
    off.on_heartbeat(heartbeat(True))
    assert off.on_heartbeat(heartbeat(False)) is None


# ---------------------------------------------------------------- fence and depth


def test_fence_about_the_engage_point():
    f = EnvelopeFailsafe(half_m=(10.0, 10.0, None))
    assert f.pose([100.0, 50.0, 30.0]) is None  # the engage point
    assert f.pose([109.9, 40.1, 500.0]) is None  # inside; down unbounded
    fault = f.pose([100.0, 61.0, 30.0])
    assert fault == "fence: east +11.0 m from start, limit 10 m"
    assert f.pose([100.0, 80.0, 30.0]) is None and f.fault == fault  # latched, said once


def test_absolute_fence_and_depth_envelope():
    f = EnvelopeFailsafe(min_ned_m=(None, -5.0, None), max_ned_m=(20.0, None, None))
    assert f.pose([19.0, -4.0, 0.0]) is None
    assert f.pose([19.0, -5.5, 0.0]) == "fence: east -5.5 m < -5 m"
    d = EnvelopeFailsafe(min_depth_m=0.5, max_depth_m=30.0)
    assert d.pose([0, 0, 60.0], depth_m=10.0) is None  # the pressure depth, not η1's down component
    assert d.pose([0, 0, 10.0], depth_m=30.5) == "depth 30.50 m > max 30 m"
    d2 = EnvelopeFailsafe(min_depth_m=0.5)
    assert d2.pose([0, 0, 0.2]) == "depth 0.20 m < min 0.5 m"  # no pressure depth: η1's down component
    assert EnvelopeFailsafe().pose([1e4, 1e4, 1e4]) is None  # off
    assert EnvelopeFailsafe(half_m=(1.0, 1.0, 1.0)).pose([np.nan, 0, 0]) == "position not finite"


# ---------------------------------------------------------------- the monitor


def test_monitor_latches_the_first_and_release_keeps_the_leak():
    mon = SafetyMonitor(SafetyConfig(battery_debounce_s=0.0), vehicle_component=1)
    said = mon.on_message(sys_status(12000), 0.0)
    assert any("battery failsafe" in s for s in said) and "12.00 V" in mon.latched
    mon.on_message(text("Leak Detected"), 1.0)
    assert "12.00 V" in mon.latched  # the first that tripped
    assert mon.release() == "vehicle leak: Leak Detected"  # the battery is released, the leak stays
    assert mon.latched == "vehicle leak: Leak Detected"


def test_monitor_heartbeat_component_and_missing():
    mon = SafetyMonitor(SafetyConfig(heartbeat_timeout_s=1.0), vehicle_component=1)
    assert mon.missing(0.0) == ["vehicle heartbeat"]
    cam = heartbeat(True)
    cam.get_srcComponent = lambda: 100  # a camera's heartbeat on the vehicle's system
    mon.on_message(cam, 0.0)
    assert mon.missing(0.5) == ["vehicle heartbeat"]
    hb = heartbeat(True)
    hb.get_srcComponent = lambda: 1
    mon.on_message(hb, 0.5)
    assert mon.missing(1.5) == []
    assert mon.missing(1.51) == ["vehicle heartbeat"]
    mon.on_message(ekf(0), 1.0)
    assert mon.missing(1.0)[0].startswith("vehicle EKF (")


def test_config_rejects_bad_values_naming_the_field():
    for kw, word in [({"battery_min_v": -1.0}, "battery_min_v"), ({"battery_min_pct": 150.0}, "battery_min_pct"),
                     ({"min_depth_m": 5.0, "max_depth_m": 2.0}, "min_depth_m"),
                     ({"fence_half_m": (1.0, 2.0)}, "fence_half_m"), ({"fence_half_m": (1.0, -1.0, None)}, "fence_half_m"),
                     ({"battery_debounce_s": math.nan}, "battery_debounce_s")]:
        with pytest.raises(ValueError, match=word):
            SafetyConfig(**kw)


def _parse(*argv):
    p = argparse.ArgumentParser()
    add_run_arguments(p)
    return p.parse_args(list(argv))


def test_options_defaults_off_and_the_vehicle_envelope():
    class Envelope:
        min_depth_m, max_depth_m = 0.5, 100.0

    class Vehicle:
        envelope = Envelope()

    c = safety_config(_parse(), Vehicle())
    assert (c.battery_min_v, c.battery_min_pct, c.max_tracking_error_m, c.fence_half_m) == (13.2, 10.0, 2.0,
                                                                                           (100.0, 100.0, None))
    assert (c.min_depth_m, c.max_depth_m) == (0.5, 100.0)  # from the vehicle file
    c = safety_config(_parse("--battery-min-v", "off", "--leak-failsafe", "off", "--fence", "20,off,5",
                             "--min-depth", "off", "--max-depth", "40", "--takeover-failsafe", "off"), Vehicle())
    assert c.battery_min_v is None and not c.leak and not c.takeover and c.fence_half_m == (20.0, None, 5.0)
    assert (c.min_depth_m, c.max_depth_m) == (None, 40.0)
    assert safety_config(_parse("--fence", "off"), object()).fence_half_m is None
    old = argparse.Namespace(heartbeat_timeout=3.0, max_tracking_error=None, command_sysid=None)  # an older recording
    c = safety_config(old, object())
    assert c.max_tracking_error_m is None and c.battery_min_v == 13.2 and c.min_depth_m is None
    with pytest.raises(SystemExit):
        _parse("--fence", "1,2")
