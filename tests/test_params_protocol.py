"""The MAVLink parameter protocol, message by message, with pymavlink as the ground station."""
from __future__ import annotations

import numpy as np

from auv.config import load_scenario, load_vehicle
from auv.wire.mavlink import mavlink2
from autopilot.params.protocol import ParamServer, param_name
from autopilot.params.store import SetContext, store_for
from autopilot.pipeline import ControlPipeline
from autopilot.safety.config import SafetyConfig

SYS, COMP = 1, 191
CTX = SetContext(engaged=True)


def _server(**kw):
    sc = load_scenario("paper-helix")
    pipe = ControlPipeline(load_vehicle(sc.vehicle), sc, "mlnn", 1 / sc.rate_hz, actuators="thrusters")
    return ParamServer(store_for(pipe, SafetyConfig()), SYS, COMP, allowed_sysids=(255,), **kw)


def _wire(msg, src=(255, 190)):
    """``msg`` packed by a sender ``src`` and parsed as a receiver sees it (srcSystem, float32 values, ...)."""
    tx = mavlink2.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    rx = mavlink2.MAVLink(None)
    return rx.parse_char(msg.pack(tx))


def _gcs_sees(msgs):
    return [_wire(m, (SYS, COMP)) for m in msgs]


def test_list_streams_every_parameter_once_at_a_bounded_pace():
    s = _server(per_tick=2, interval_s=0.02)
    n = len(s.store.table)
    assert s.handle(_wire(mavlink2.MAVLink_param_request_list_message(SYS, COMP)), 0.0, CTX).messages == []
    got, t = [], 0.0
    while s.streaming:
        out = s.tick(t)
        assert len(out) <= 2
        got += _gcs_sees(out)
        assert s.tick(t + 0.01) == []  # nothing before the interval
        t += 0.02
    assert [m.param_index for m in got] == list(range(n)) and {m.param_count for m in got} == {n}
    assert abs(t - 0.02 * ((n + 1) // 2)) < 1e-9  # two per 20 ms: ceil(n / 2) ticks
    by_name = {m.param_id: m for m in got}
    assert by_name["NNB_LAM1"].param_value == 32.0 and by_name["NNB_LAM1"].param_type == mavlink2.MAV_PARAM_TYPE_REAL32
    assert by_name["NNB_RHO1"].param_value == np.float32(0.048)


def test_read_by_name_and_by_index_and_unknown():
    s = _server()
    out = _gcs_sees(s.handle(_wire(mavlink2.MAVLink_param_request_read_message(SYS, COMP, b"NNB_LAM3", -1)), 0, CTX).messages)
    assert len(out) == 1 and out[0].param_id == "NNB_LAM3" and out[0].param_value == 2000.0
    i = s.store.table.index["FS_TRK_ERR"]
    out = _gcs_sees(s.handle(_wire(mavlink2.MAVLink_param_request_read_message(SYS, COMP, b"", i)), 0, CTX).messages)
    assert out[0].param_id == "FS_TRK_ERR" and out[0].param_index == i and out[0].param_value == 2.0
    out = s.handle(_wire(mavlink2.MAVLink_param_request_read_message(SYS, COMP, b"NOPE", -1)), 0, CTX).messages
    assert [m.get_type() for m in out] == ["STATUSTEXT"]  # no PARAM_VALUE: the GCS times out


def test_set_accepted_refused_and_not_allowed():
    s = _server()
    r = s.handle(_wire(mavlink2.MAVLink_param_set_message(SYS, COMP, b"NNB_LAM1", 40.0, 9)), 0, CTX)
    out = _gcs_sees(r.messages)
    assert [m.get_type() for m in out] == ["PARAM_VALUE"] and out[0].param_value == 40.0
    assert s.store.pending == [("NNB_LAM1", 40.0)] and r.sets[0][3].accepted
    # out of range: the unchanged value, and a STATUSTEXT with the reason
    out = _gcs_sees(s.handle(_wire(mavlink2.MAVLink_param_set_message(SYS, COMP, b"FS_TRK_ERR", 500.0, 9)), 0,
                             CTX).messages)
    assert [m.get_type() for m in out] == ["PARAM_VALUE", "STATUSTEXT"]
    assert out[0].param_value == 2.0 and "outside" in out[1].text
    # read-only
    out = _gcs_sees(s.handle(_wire(mavlink2.MAVLink_param_set_message(SYS, COMP, b"CTL_RATE_HZ", 50.0, 9)), 0,
                             CTX).messages)
    assert out[0].param_value == 100.0 and "read-only" in out[1].text
    # a system that may not set: unchanged
    out = _gcs_sees(s.handle(_wire(mavlink2.MAVLink_param_set_message(SYS, COMP, b"NNB_LAM1", 50.0, 9), (42, 1)),
                             0, CTX).messages)
    assert out[0].param_value == 40.0 and s.store.get("NNB_LAM1") == 40.0 and "may not" in out[1].text


def test_addressing_ours_or_broadcast_only():
    s = _server()
    for ts, tc, answered in ((SYS, COMP, True), (SYS, 0, True), (0, 0, True), (SYS, 1, False), (2, COMP, False)):
        out = s.handle(_wire(mavlink2.MAVLink_param_request_read_message(ts, tc, b"NNB_LAM1", -1)), 0, CTX).messages
        assert bool(out) == answered, (ts, tc)


def test_names_of_sixteen_bytes_and_bytes_or_str():
    assert param_name(b"NNB_LAM1\0\0\0\0\0\0\0\0") == "NNB_LAM1"
    assert param_name("ABCDEFGHIJKLMNOP") == "ABCDEFGHIJKLMNOP"
    s = _server()
    out = _gcs_sees(s.handle(_wire(mavlink2.MAVLink_param_request_read_message(SYS, COMP, b"FS_DEPTH_MAX", -1)), 0,
                             CTX).messages)
    assert out[0].param_id == "FS_DEPTH_MAX"  # 12 characters, NUL-padded on the wire
