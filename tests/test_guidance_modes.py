"""The guidance modes as a pure object: C² at every command, mission events, the end in HOLD, re-engage.

The "vehicle" here is kinematic (its measured position is given, e.g. the reference itself or a point off it),
so the events are checked against what the executor was told, independently of any plant."""
import math

import numpy as np
import pytest

from auv.config import GuidanceLimits, load_vehicle
from auv.config.validate import ConfigError
from autopilot.guidance.legs import ChangeSpeed, LoiterTime, Waypoint
from autopilot.guidance.modes import Guidance, Mode

LIM = load_vehicle("bluerov").guidance
DT = 0.01


def engaged(t=0.0, pos=(0.0, 0.0, 5.0), v=(0.2, 0.0, 0.0), yaw=0.0):
    g = Guidance(LIM)
    g.engage(t, np.array(pos), np.array(v), yaw)
    return g


def jump_at(g, ts, command):
    """(p, v, a) just before and at ``ts`` around a command issued at ``ts``: the step in each, and the central
    differences across ``ts`` against the returned derivatives."""
    before = [g(ts - DT), g(ts)]
    command()
    after = [g(ts), g(ts + DT)]
    step = [float(np.abs(x - y).max()) for x, y in zip(before[1], after[0])]
    fd_v = float(np.abs((after[1][0] - before[0][0]) / (2 * DT) - after[0][1]).max())
    fd_a = float(np.abs((after[1][1] - before[0][1]) / (2 * DT) - after[0][2]).max())
    return step, fd_v, fd_a


def test_every_command_is_c2_at_its_instant():
    g = engaged()
    legs = [Waypoint(1, (10.0, 5.0, 6.0)), Waypoint(2, (0.0, 10.0, 5.0), hold_s=5.0), Waypoint(3, (0.0, 0.0, 5.0))]
    commands = [
        (5.0, lambda: g.goto(5.0, (20.0, 0.0, 5.0))),
        (30.0, lambda: g.goto(30.0, (10.0, -15.0, 7.0))),  # a new target mid-way, off to port and deeper
        (45.0, lambda: g.hold(45.0)),
        (60.0, lambda: g.start_mission(60.0, legs)),
        (80.0, lambda: g.set_speed(0.45, 80.0)),
        (95.0, lambda: g.set_current(95.0, 3)),
        (110.0, lambda: g.set_mode(110.0, "GUIDED")),
    ]
    for ts, cmd in commands:
        step, fd_v, fd_a = jump_at(g, ts, cmd)
        # no step: the re-plan starts from the reference's own state at ts (measured ≤ 6e-17)
        assert max(step) < 1e-12, (ts, step)
        # the derivatives across the switch are those of the position: measured ≤ 6.1e-7 and ≤ 1.8e-4; the jerk
        # may step at the switch (C², not C³), which bounds the second by dt · 2 j_max / 4 = 5e-4
        assert fd_v < 1e-5 and fd_a < DT * 2.0 * LIM.max_jerk_mps3 / 4.0, (ts, fd_v, fd_a)
    assert g.mode is Mode.GUIDED


def test_the_first_engage_holds_at_the_engage_pose_from_the_vehicles_state():
    g = Guidance(LIM)
    assert np.isnan(g(0.0)[0]).all() and g.mode is Mode.HOLD  # not engaged: no reference
    g.engage(1.0, np.array([3.0, 4.0, 5.0]), np.array([0.1, -0.1, 0.0]), 0.5)
    p, v, _ = g(1.0)
    assert np.allclose(p, [3, 4, 5]) and np.allclose(v, [0.1, -0.1, 0.0])  # starts with the vehicle's state
    # then the loiter through the engage point: within its diameter of it, at the loiter speed
    ts = np.arange(60.0, 120.0, 0.5)
    d = [np.linalg.norm(g(t)[0] - [3, 4, 5]) for t in ts]
    assert max(d) <= 2 * LIM.loiter_radius_m + 1e-9
    lap = 2 * math.pi * LIM.loiter_radius_m / LIM.loiter_speed_mps
    assert all(np.allclose(g(1.0 + k * lap)[0], [3, 4, 5], atol=1e-9) for k in (2, 3))  # through it every lap
    assert all(abs(np.linalg.norm(g(t)[1]) - LIM.loiter_speed_mps) < 1e-9 for t in ts)


def fly(g, t0, t1, offset=None, vehicle=None):
    """Feed ``update`` from t0 to t1: the measured position is the reference's (plus ``offset``), or
    ``vehicle(t)``. Returns [(t, event, eta1)]."""
    out = []
    for k in range(int(round((t1 - t0) / 0.1))):
        t = t0 + k * 0.1
        eta1 = vehicle(t) if vehicle is not None else g(t)[0] + (0 if offset is None else np.asarray(offset))
        for ev in g.update(t, eta1):
            out.append((t, ev, eta1))
    return out


def test_a_mission_reports_current_and_reached_in_order_within_the_acceptance_radius_then_holds():
    g = engaged()
    legs = [Waypoint(1, (12.0, 0.0, 5.0), acceptance_m=0.5), ChangeSpeed(2, 0.4),
            Waypoint(3, (12.0, 10.0, 6.0), hold_s=5.0), Waypoint(4, (0.0, 4.0, 5.0)),
            LoiterTime(5, (0.0, 0.0, 5.0), time_s=20.0, radius_m=2.0)]
    ev = [(0.0, e, None) for e in g.start_mission(0.0, legs)]
    # the vehicle 0.3 m beside the reference (within the 0.5 m of seq 1 and the default 1 m of the others)
    ev += fly(g, 0.0, 400.0, offset=(0.0, 0.3, 0.0))
    names = [e[1] for e in ev]
    assert names[:6] == [("current", 1), ("reached", 1), ("current", 3), ("reached", 3), ("current", 4),
                         ("reached", 4)]
    assert names[6:] == [("current", 5), ("reached", 5), ("done", 5), ("mode", "HOLD")]
    acc = {1: 0.5, 3: LIM.acceptance_m, 4: LIM.acceptance_m}
    for t, e, eta1 in ev:
        if e[0] == "reached" and e[1] in acc:
            wp = next(leg for leg in legs if leg.seq == e[1])
            assert np.linalg.norm(eta1 - np.array(wp.pos_ned_m)) <= acc[e[1]]
    t3 = next(t for t, e, _ in ev if e == ("reached", 3))
    t4 = next(t for t, e, _ in ev if e == ("current", 4))
    assert t4 >= t3 + 5.0 - 1e-9  # the hold time
    t5 = next(t for t, e, _ in ev if e == ("reached", 5))
    tdone = next(t for t, e, _ in ev if e[0] == "done")
    assert tdone >= t5 + 20.0 - 1e-9
    assert g.mode is Mode.HOLD and g.mission.done
    # the loiter about (0, 0, 5) with its 2 m radius
    r = [np.linalg.norm(g(t)[0][:2]) for t in np.arange(tdone, tdone + 60.0, 1.0)]
    assert max(r) < 2.0 + 0.1 and min(r) > 2.0 - 0.1  # measured 1.944–2.056 m (0.39 m off before the entry shift)


def test_the_reference_waits_at_a_waypoint_the_vehicle_has_not_reached():
    g = engaged()
    legs = [Waypoint(1, (10.0, 0.0, 5.0)), Waypoint(2, (10.0, 10.0, 5.0))]
    g.start_mission(0.0, legs)
    # a vehicle 3 m off the reference never comes within the 1 m: no reached, the reference loiters at seq 1
    ev = fly(g, 0.0, 150.0, offset=(0.0, 0.0, 3.0))
    assert [e for _, e, _ in ev] == []
    d = [np.linalg.norm(g(t)[0] - [10, 0, 5]) for t in np.arange(100.0, 150.0, 1.0)]
    assert max(d) <= 2 * LIM.loiter_radius_m + 0.3  # the wait is a loiter through the waypoint
    # now it arrives: reached, and the next leg starts
    ev = fly(g, 150.0, 160.0, vehicle=lambda t: np.array([10.0, 0.0, 5.0]))
    assert [e for _, e, _ in ev][:2] == [("reached", 1), ("current", 2)]


def test_reengage_continues_the_mission_from_the_vehicles_state():
    g = engaged()
    legs = [Waypoint(1, (15.0, 0.0, 5.0)), Waypoint(2, (15.0, 15.0, 5.0))]
    g.start_mission(0.0, legs)
    fly(g, 0.0, 20.0)
    plan = g.mission.plan
    # FAILSAFE for 10 s, then the vehicle is 1.5 m off, at rest
    eta1 = plan(30.0)[0] + np.array([0.0, 1.5, 0.0])
    g.engage(30.0, eta1, np.zeros(3), 0.0)
    assert g.mode is Mode.AUTO and g.mission.index == 0 and not g.mission.done
    p, v, _ = g(30.0)
    assert np.allclose(p, eta1) and np.allclose(v, 0.0)
    # after the blend the reference is the mission's plan again
    t_after = 30.0 + 60.0
    assert np.allclose(g(t_after)[0], plan(t_after)[0])
    ev = fly(g, 30.0, 200.0)
    assert ("reached", 1) in [e for _, e, _ in ev] and ("current", 2) in [e for _, e, _ in ev]


def test_guided_arrives_and_loiters_there():
    g = engaged()
    g.goto(0.0, (8.0, 6.0, 7.0), yaw=1.0)
    assert g.target_yaw_rad == 1.0 and g.mode is Mode.GUIDED
    ev = fly(g, 0.0, 120.0)
    assert [e[0] for _, e, _ in ev] == ["arrived"]
    d = [np.linalg.norm(g(t)[0] - [8, 6, 7]) for t in np.arange(80.0, 120.0, 1.0)]
    assert max(d) <= 2 * LIM.loiter_radius_m + 0.3  # measured 2.1 m: the loiter through the target


def test_bad_commands_are_refused_with_a_reason():
    g = Guidance(LIM)
    assert "not engaged" in g.set_mode(0.0, "HOLD")
    with pytest.raises(RuntimeError):
        g.goto(0.0, (1, 2, 3))
    g = engaged()
    assert "no mission" in g.set_mode(1.0, "AUTO")
    assert "unknown mode" in g.set_mode(1.0, "ACRO")
    with pytest.raises(ValueError, match="finite"):
        g.goto(1.0, (math.nan, 0.0, 0.0))
    with pytest.raises(ValueError, match="out of range"):
        g.goto(1.0, (1.0, 0.0, 0.0), speed=LIM.max_speed_mps * 1.01)
    with pytest.raises(ValueError, match="at least one Waypoint"):
        g.start_mission(1.0, [ChangeSpeed(0, 0.3)])
    with pytest.raises(ValueError, match="no mission leg"):
        g.start_mission(1.0, [Waypoint(1, (1.0, 0.0, 5.0))], start=2)
    assert g.mode is Mode.HOLD  # nothing changed


def test_the_guidance_table_is_validated_naming_the_file_and_field(tmp_path):
    src = (load_vehicle("bluerov").source)
    text = open(src).read().split("[guidance]")[0]  # the vehicle without its table
    bad = tmp_path / "v.toml"
    bad.write_text(text + "\n[guidance]\nspeed_mps = 0.9\nmax_speed_mps = 0.5\n")
    with pytest.raises(ConfigError, match=r"v\.toml: guidance\.speed_mps: 0\.9 is above max_speed_mps"):
        load_vehicle(str(bad))
    bad.write_text(text + "\n[guidance]\nspeeed_mps = 0.3\n")
    with pytest.raises(ConfigError, match="guidance.speeed_mps: unknown field"):
        load_vehicle(str(bad))
    bad.write_text(text + "\n[guidance]\nloiter_radius_m = 0.1\n")
    with pytest.raises(ConfigError, match="centripetal"):
        load_vehicle(str(bad))
    bad.write_text(text)
    assert load_vehicle(str(bad)).guidance == GuidanceLimits()  # no table: the documented defaults
