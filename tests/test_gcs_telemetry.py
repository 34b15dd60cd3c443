"""Our component's telemetry (autopilot/gcs/telemetry.py): the fields, the rates, the wire.

Each message is packed as system 1 component 191 and parsed back by pymavlink (an independent decoder); the
numbers are checked against the MAVLink definitions (pymavlink's enums), not against the code's constants."""
import math

import numpy as np
import pytest

from auv.wire.mavlink import mavlink2
from autopilot.gcs.telemetry import (CustomMode, RateLimiter, Telemetry, TelemetrySample, autopilot_version,
                                     bytes_per_second, flight_sw_version_of, heartbeat, named_values,
                                     position_target)

T = mavlink2


def wire(msg):
    return mavlink2.MAVLink(None).parse_char(msg.pack(mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)))


@pytest.mark.parametrize("loop,status", [("WAIT_SENSORS", 3), ("ACTIVE", 4), ("FAILSAFE", 5)])
def test_heartbeat_fields(loop, status):
    """MAV_STATE: 3 STANDBY, 4 ACTIVE, 5 CRITICAL (common.xml); base_mode bits 1 custom, 8 guided, 4 auto,
    128 armed."""
    hb = wire(heartbeat(CustomMode.AUTO, loop))
    assert (hb.type, hb.autopilot, hb.custom_mode, hb.system_status) == (18, 8, 3, status)
    assert hb.base_mode == 1 | 8 | 4 | (128 if loop == "ACTIVE" else 0)
    hb = wire(heartbeat(CustomMode.HOLD, "ACTIVE", terminating=True))
    assert hb.system_status == T.MAV_STATE_FLIGHT_TERMINATION == 8 and hb.base_mode == 1 | 8  # not armed
    with pytest.raises(ValueError):
        heartbeat(CustomMode.HOLD, "RUNNING")


def test_autopilot_version_fields():
    v = wire(autopilot_version("1.2.3", uid=77))
    assert v.flight_sw_version == 0x01020300  # FIRMWARE_VERSION_TYPE_DEV = 0
    assert v.uid == 77
    for cap in ("MISSION_INT", "PARAM_FLOAT", "SET_POSITION_TARGET_LOCAL_NED", "COMMAND_INT", "MAVLINK2"):
        assert v.capabilities & getattr(T, f"MAV_PROTOCOL_CAPABILITY_{cap}")
    assert not v.capabilities & T.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert flight_sw_version_of("0.1.0rc2", T.FIRMWARE_VERSION_TYPE_RC) == 0x000100C0
    with pytest.raises(ValueError):
        flight_sw_version_of("300.0.0")


def test_the_check_decodes_our_version_as_we_wrote_it():
    """The preflight's decoder (autopilot/preflight/check.py) reads our AUTOPILOT_VERSION back."""
    from autopilot.preflight.check import firmware_version
    assert firmware_version(wire(autopilot_version("0.1.0", fw_type=255)).flight_sw_version) == "0.1.0 official"


def test_position_target_carries_the_reference():
    m = wire(position_target(12.345, (1.0, -2.0, 3.0), (0.1, 0.2, -0.3), (0.01, 0.0, -0.02)))
    assert m.time_boot_ms == 12345 and m.coordinate_frame == T.MAV_FRAME_LOCAL_NED
    assert (m.x, m.y, m.z, m.vx, m.vy, m.vz) == pytest.approx((1, -2, 3, 0.1, 0.2, -0.3), abs=1e-6)
    assert (m.afx, m.afy, m.afz) == pytest.approx((0.01, 0, -0.02), abs=1e-7)
    assert m.type_mask == T.POSITION_TARGET_TYPEMASK_YAW_IGNORE | T.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
    assert not m.type_mask & T.POSITION_TARGET_TYPEMASK_FORCE_SET  # acceleration, not force
    m = wire(position_target(0, (0, 0, 0), (0, 0, 0), (0, 0, 0), yaw_rad=1.5))
    assert m.type_mask == T.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE and m.yaw == pytest.approx(1.5)
    with pytest.raises(ValueError):
        position_target(0, (math.nan, 0, 0), (0, 0, 0), (0, 0, 0))


def test_named_values_names_fit_and_non_finite_are_left_out():
    ms = [wire(m) for m in named_values(1.0, 0.07, (1.7, 2.2, math.nan, 0.9))]
    assert [(m.name, round(m.value, 5)) for m in ms] == [("E1", 0.07), ("W1", 1.7), ("V1", 2.2), ("V2", 0.9)]
    assert all(len(m.name) <= 10 for m in ms)
    assert named_values(1.0, math.nan) == []


def test_rate_limiter_mean_rate_and_no_burst():
    """A 3 Hz limiter asked by a 100 Hz loop for 10 s: 30 messages (exactly: the grid advances by whole periods);
    after 5 s away, one message, not 15."""
    r = RateLimiter(3.0)
    assert sum(r.due(k / 100) for k in range(1000)) == 30
    r = RateLimiter(3.0)
    assert r.due(0.0) and not r.due(0.1)
    assert r.due(5.0) and not r.due(5.01) and not r.due(5.3) and r.due(5.34)
    assert not any(RateLimiter(0.0).due(t) for t in range(5))


def test_telemetry_rates_over_ten_seconds_and_the_bandwidth():
    s = TelemetrySample(CustomMode.HOLD, "ACTIVE", ((1., 2., 3.), (0.1, 0, 0), (0, 0, 0)), 0.05, (1.7, 2.2, 0.5, 0.9))
    tel = Telemetry()
    kinds = [m.get_type() for k in range(1000) for m in tel.messages(k / 100, s)]
    assert kinds.count("HEARTBEAT") == 10 and kinds.count("POSITION_TARGET_LOCAL_NED") == 20
    assert kinds.count("NAMED_VALUE_FLOAT") == 5 * 20
    # 367 B/s measured (21 B + 2 × 63 B + 2 × 5 × 22 B per second): the module docstring's figure
    assert bytes_per_second(Telemetry(), s) == pytest.approx(21 + 2 * 63 + 10 * 22)
    before = Telemetry().messages(0.0, TelemetrySample(CustomMode.PATH, "WAIT_SENSORS"))
    assert [m.get_type() for m in before] == ["HEARTBEAT"]  # no reference and no ‖e1‖ before the loop engaged
