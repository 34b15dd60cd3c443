"""The operator gate (autopilot/safety/operator.py): which COMMAND_LONGs are ours, and what each one does.

Messages are built as a ground station would (``mavlink2.MAVLink(None, srcSystem=…, srcComponent=…)``) and parsed
back from their bytes. Oracles: the MAVLink numbers from pymavlink's dialect; for addressing, the ground-station
command parser (``autopilot.gcs.commands.parse``), which must draw the same line, and the cases written out by
hand (MAVProxy's default target component is 0: ``set target_component`` in its settings).
"""
import itertools

import pytest

from auv.wire.mavlink import mavlink2 as M
from autopilot.gcs.commands import parse
from autopilot.safety.operator import OperatorAction, OperatorGate

US = (1, 191)  # the vehicle's system, MAV_COMP_ID_ONBOARD_COMPUTER


def wire(msg, sys=255, comp=190):
    buf = msg.pack(M.MAVLink(None, srcSystem=sys, srcComponent=comp))
    return M.MAVLink(None).parse_char(buf)


def long(cmd, p1=0.0, ts=1, tc=191, sys=255, p2=0.0):
    return wire(M.MAVLink_command_long_message(ts, tc, cmd, 0, p1, p2, 0, 0, 0, 0, 0), sys=sys)


@pytest.fixture
def gate():
    return OperatorGate(*US, allowed=(255,))


def test_a_broadcast_disarm_is_the_flight_controllers_unless_on_our_own_endpoint(gate):
    # MAVProxy on the vehicle's link, `disarm` with its default target component 0: for ArduSub, not for us
    disarm = long(M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, ts=1, tc=0)
    assert not gate.addressed_to_us(disarm)
    assert gate.addressed_to_us(disarm, accept_broadcast=True)  # on --gcs nobody else listens
    everyone = long(M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, ts=0, tc=0)
    assert not gate.addressed_to_us(everyone) and gate.addressed_to_us(everyone, accept_broadcast=True)
    ours = long(M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)
    assert gate.addressed_to_us(ours) and gate.addressed_to_us(ours, accept_broadcast=True)
    for ts, tc in ((1, 1), (2, 191), (0, 191), (2, 0)):  # the flight controller, another vehicle, half-ours
        m = long(M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, ts=ts, tc=tc)
        assert not gate.addressed_to_us(m) and not gate.addressed_to_us(m, accept_broadcast=True), (ts, tc)


def test_only_command_long_reaches_the_gate(gate):
    cint = wire(M.MAVLink_command_int_message(1, 191, 0, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0, 0))
    assert not gate.addressed_to_us(cint) and not gate.addressed_to_us(cint, accept_broadcast=True)
    hb = wire(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
    assert not gate.addressed_to_us(hb, accept_broadcast=True)


def test_the_gate_and_the_command_parser_draw_the_same_line(gate):
    """Every (target system, target component, accept_broadcast): a DISARM is the gate's exactly when a
    DO_SET_MODE with the same targets is the parser's."""
    for ts, tc, bc in itertools.product((0, 1, 2, 255), (0, 1, 190, 191), (False, True)):
        arm = long(M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, ts=ts, tc=tc)
        mode = long(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ts=ts, tc=tc, p2=16)
        assert gate.addressed_to_us(arm, accept_broadcast=bc) == (
            parse(mode, US, (255,), accept_broadcast=bc) is not None), (ts, tc, bc)


@pytest.mark.parametrize("cmd, p1, kind", [
    (M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, "hold"), (M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, "release"),
    (M.MAV_CMD_DO_FLIGHTTERMINATION, 1.0, "terminate"), (M.MAV_CMD_DO_FLIGHTTERMINATION, 0.0, "unsupported"),
    (M.MAV_CMD_DO_SET_SERVO, 1.0, "unsupported")])
def test_what_each_command_does_and_its_ack(gate, cmd, p1, kind):
    ack, action = gate.handle(long(cmd, p1))
    result = M.MAV_RESULT_UNSUPPORTED if kind == "unsupported" else M.MAV_RESULT_ACCEPTED
    assert (ack.command, ack.result, ack.target_system, ack.target_component) == (cmd, result, 255, 190)
    assert action.kind == kind and action.sysid == 255 and gate.refused == 0


def test_other_systems_are_refused_and_counted(gate):
    ack, action = gate.handle(long(M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, sys=42))
    assert ack.result == M.MAV_RESULT_DENIED and ack.target_system == 42
    assert action == OperatorAction("refused", 42, "command 400 from system 42 refused (allowed: [255])")
    assert gate.refused == 1
