"""A request the component refuses changes nothing: AUTO without a mission, or a go-to at a speed out of range,
is answered DENIED before the law is handed over to the guidance (in process, the component as ``run`` builds it)."""
from __future__ import annotations

import numpy as np

from auv.wire.mavlink import mavlink2 as M
from autopilot.gcs.telemetry import CustomMode
from tests.test_gcs_vehicle_home import GCS, _as_from, _component


def test_a_refused_auto_leaves_the_scenario_path_flying():
    """AUTO without a mission is refused (DENIED) before anything changes: the law keeps the scenario's path
    (custom_mode PATH), the guidance is not switched in."""
    comp = _component({})
    pipe = comp.pipeline
    pipe.step(0.0, np.array([10.0, 0.0, 0.0]), np.eye(3), np.zeros(3), np.zeros(3))
    comp.after_step(0.0)
    h = comp.handle(_as_from(GCS, M.MAVLink_command_long_message(1, 191, M.MAV_CMD_DO_SET_MODE, 0,
                                                                 M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3,
                                                                 0, 0, 0, 0, 0)), 0.0, True)
    assert [r.result for r in h.replies if r.get_type() == "COMMAND_ACK"] == [M.MAV_RESULT_DENIED]
    assert pipe.guidance is None and comp.custom_mode is CustomMode.PATH


def test_a_go_to_at_a_speed_out_of_range_is_refused_before_anything_changes():
    comp = _component({})
    pipe = comp.pipeline
    pipe.step(0.0, np.array([10.0, 0.0, 0.0]), np.eye(3), np.zeros(3), np.zeros(3))
    comp.after_step(0.0)
    too_fast = 10.0 * comp.guidance.limits.max_speed_mps
    msg = M.MAVLink_command_int_message(1, 191, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_DO_REPOSITION, 0, 0, too_fast,
                                        M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, float("nan"),
                                        200000, 0, 2.0)  # 20 m north (x in m × 1e4), 2 m deep
    h = comp.handle(_as_from(GCS, msg), 0.0, True)
    assert [r.result for r in h.replies if r.get_type() == "COMMAND_ACK"] == [M.MAV_RESULT_DENIED], h
    assert pipe.guidance is None and comp.custom_mode is CustomMode.PATH
