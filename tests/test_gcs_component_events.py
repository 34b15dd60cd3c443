"""Our component tells the ground station which mission item is current as soon as AUTO starts, whichever way
AUTO starts (autopilot/gcs/component.py). Found end to end (tests/test_gcs_flight.py, paper by the protocol):
after DO_SET_MODE AUTO the ground station heard no MISSION_CURRENT at all until the first waypoint was reached,
while ``--mission --auto`` sent it at once: the guidance's ``current`` events of ``start_mission`` / ``resume``
were dropped on the command path.

In process, no sockets: the pipeline of bluerov-helix engaged by one measured cycle on its helix, the component
built as ``autopilot run`` builds it, messages packed and parsed as from (255, 190). Oracle: the MAVLink mission
protocol (MISSION_CURRENT carries the item being flown; here the first waypoint, seq 2, after home and a
DO_CHANGE_SPEED)."""
from __future__ import annotations

import math

import numpy as np

from auv.config import load_scenario, load_vehicle
from auv.wire.mavlink import mavlink2 as M
from autopilot.gcs.build import build_component
from autopilot.loop.state import Mode as LoopMode
from autopilot.mission.wpl import parse_wpl
from autopilot.pipeline import ControlPipeline
from tests.test_gcs_harness import AUTO, CUSTOM, HOLD, wpl_text

L = M.MAV_FRAME_LOCAL_NED
ITEMS = [(0, L, 16, 0, 0, 0, 0, 0, 0, 0),
         (1, L, 178, 1, 0.5, -1, 0, 0, 0, 0),
         (2, L, 16, 1.0, 0.5, 0, float("nan"), 10.0, -4.0, 0.5),
         (3, L, 16, 0.0, 1.0, 0, float("nan"), 7.5, -6.5, 1.0)]
GCS = M.MAVLink(None, srcSystem=255, srcComponent=190)


def _from_gcs(msg):
    rx = M.MAVLink(None)
    return rx.parse_buffer(msg.pack(GCS))[0]


def _engaged_component():
    sc = load_scenario("bluerov-helix")
    veh = load_vehicle(sc.vehicle)
    pipe = ControlPipeline(veh, sc, "mlnn", 1.0 / sc.rate_hz, actuators="thrusters", reference="scenario")
    comp = build_component({}, veh, pipe, None, None, (1, 191), via_gcs_link=True)
    t = 0.5
    p = np.array([10.0 * math.cos(0.02 * t), -10.0 * math.sin(0.02 * t), -0.02 * t])  # on the helix
    psi = -0.02 * t - math.pi / 2  # heading along it (west at t = 0)
    R = np.array([[math.cos(psi), -math.sin(psi), 0.0], [math.sin(psi), math.cos(psi), 0.0], [0.0, 0.0, 1.0]])
    pipe.step(t, p, R, np.array([0.2, 0.0, 0.0]), np.zeros(3))
    comp.after_step(t)
    return comp, t


def _kinds(msgs):
    return [(m.get_type(), getattr(m, "seq", None)) for m in msgs]


def test_auto_by_command_sends_mission_current_of_the_first_leg_at_once():
    comp, t = _engaged_component()
    comp.missions.load(parse_wpl(wpl_text(ITEMS)))
    h = comp.handle(_from_gcs(M.MAVLink_command_long_message(1, 191, M.MAV_CMD_DO_SET_MODE, 0, CUSTOM, AUTO,
                                                             0, 0, 0, 0, 0)), t, via_gcs=True)
    assert h.replies[0].result == M.MAV_RESULT_ACCEPTED
    out = comp.tick(t, t, LoopMode.ACTIVE)
    assert ("MISSION_CURRENT", 2) in _kinds(out), _kinds(out)
    assert comp.summary()["mission_seq"] == 2
    # and at 1 Hz from then on
    later = comp.tick(t + 1.01, t + 1.01, LoopMode.ACTIVE)
    assert ("MISSION_CURRENT", 2) in _kinds(later)


def test_auto_resumed_after_hold_sends_mission_current_again():
    comp, t = _engaged_component()
    comp.missions.load(parse_wpl(wpl_text(ITEMS)))
    for mode in (AUTO, HOLD):
        comp.handle(_from_gcs(M.MAVLink_command_long_message(1, 191, M.MAV_CMD_DO_SET_MODE, 0, CUSTOM, mode,
                                                             0, 0, 0, 0, 0)), t, via_gcs=True)
        comp.tick(t, t, LoopMode.ACTIVE)
        t += 0.01
        comp.after_step(t)
    h = comp.handle(_from_gcs(M.MAVLink_command_long_message(1, 191, M.MAV_CMD_DO_SET_MODE, 0, CUSTOM, AUTO,
                                                             0, 0, 0, 0, 0)), t, via_gcs=True)
    assert h.replies[0].result == M.MAV_RESULT_ACCEPTED and comp.custom_mode == AUTO
    assert ("MISSION_CURRENT", 2) in _kinds(comp.tick(t, t, LoopMode.ACTIVE))


def test_an_upload_in_auto_restarts_and_says_which_item_is_current():
    comp, t = _engaged_component()
    comp.missions.load(parse_wpl(wpl_text(ITEMS)))
    comp.handle(_from_gcs(M.MAVLink_command_long_message(1, 191, M.MAV_CMD_DO_SET_MODE, 0, CUSTOM, AUTO,
                                                         0, 0, 0, 0, 0)), t, via_gcs=True)
    comp.tick(t, t, LoopMode.ACTIVE)
    # a new mission of one waypoint, uploaded while in AUTO: flown from its first item, seq 1
    new = [ITEMS[0], (1, L, 16, 0.0, 1.0, 0, float("nan"), 12.0, -2.0, 1.0)]
    seen = []
    msgs = [M.MAVLink_mission_count_message(1, 191, len(new), 0)]
    from tests.test_gcs_harness import item_int
    for seq in range(len(new)):
        for m in msgs:
            seen += _kinds(comp.handle(_from_gcs(m), t, via_gcs=True).replies)
        msgs = [item_int(1, 191, new[seq])]
    for m in msgs:
        h = comp.handle(_from_gcs(m), t, via_gcs=True)
        seen += _kinds(h.replies)
    assert ("MISSION_ACK", None) in seen and comp.custom_mode == AUTO
    assert ("MISSION_CURRENT", 1) in _kinds(h.replies) + _kinds(comp.tick(t, t, LoopMode.ACTIVE))
