"""The paper's helix as a waypoint mission, against the analytic helix of the paper scenarios (``auv.path.Helix``)."""
import math

import numpy as np
import pytest

from auv.path import Helix
from auv.wire.mavlink import mavlink2 as M
from autopilot.guidance.legs import ChangeSpeed, Waypoint
from autopilot.mission.convert import to_legs
from autopilot.mission.patterns import helix_mission, helix_mission_of

PAPER = Helix()  # r = 30 m, ω = π/300 rad/s, NED y = −30 sin, 0.02 m/s up: one turn in 600 s


def _chord_error(points, helix, t_end, n=20_000):
    """Largest distance from the analytic helix (dense in t) to the polyline through ``points``, m."""
    p = np.asarray(points)
    worst = 0.0
    for t in np.linspace(0.0, t_end, n):
        q = helix(float(t))[0]
        a, b = p[:-1], p[1:]
        ab = b - a
        s = np.clip(np.einsum("ij,ij->i", q - a, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
        worst = max(worst, float(np.min(np.linalg.norm(a + s[:, None] * ab - q, axis=1))))
    return worst


def test_the_waypoints_lie_on_the_paper_helix():
    items = helix_mission()
    legs = to_legs(items)
    assert isinstance(legs[0], ChangeSpeed) and legs[0].speed_mps == pytest.approx(PAPER.speed_mps(), rel=1e-7)
    wps = [leg for leg in legs if isinstance(leg, Waypoint)]
    assert len(wps) == 25  # 24 a turn, both ends of the one turn
    dt = 600.0 / 24
    for k, w in enumerate(wps):
        # x, y stored at 1e-4 m: each within half a step of the analytic point; z a float32 (6e-8 relative)
        assert np.allclose(w.pos_ned_m, PAPER(k * dt)[0], atol=0.5e-4 + 1e-6)
        assert w.hold_s == 0.0 and w.acceptance_m == 1.0 and w.yaw_rad is None
    assert wps[0].pos_ned_m == pytest.approx((30.0, 0.0, 0.0)) and wps[-1].pos_ned_m[2] == pytest.approx(-12.0)
    assert items[0].seq == 0 and items[0].frame == M.MAV_FRAME_LOCAL_NED  # home, not flown


@pytest.mark.parametrize("n, measured_m", [(24, 0.2567), (36, 0.1141), (72, 0.0285)])
def test_the_chords_stay_within_the_sagitta(n, measured_m):
    # the sagitta r (1 − cos(π/N)) is the hand-derived bound (the climb adds nothing: z is linear in t);
    # measured values in the parametrisation, margin 1 mm for the 1e-4 m storage and the sampling in t
    items = helix_mission(points_per_turn=n)
    pts = [leg.pos_ned_m for leg in to_legs(items) if isinstance(leg, Waypoint)]
    err = _chord_error(pts, PAPER, 600.0, n=4000)
    sagitta = 30.0 * (1 - math.cos(math.pi / n))
    assert err == pytest.approx(measured_m, abs=1e-3) and err <= sagitta + 1e-3


def test_a_helix_from_its_parameters():
    items = helix_mission(radius_m=10.0, climb_mps=-0.05, turns=2.0, points_per_turn=12, centre_ned_m=(5.0, -3.0),
                          start_depth_m=4.0, speed_mps=0.5, direction=1)
    wps = [leg for leg in to_legs(items) if isinstance(leg, Waypoint)]
    assert len(wps) == 25
    omega = math.sqrt(0.5 ** 2 - 0.05 ** 2) / 10.0  # the horizontal part of 0.5 m/s on a 10 m circle
    oracle = Helix(radius_m=10.0, omega_radps=omega, direction=1, climb_mps=-0.05, centre_ned_m=(5.0, -3.0, 4.0))
    period = 2 * math.pi / omega
    for k, w in enumerate(wps):
        assert np.allclose(w.pos_ned_m, oracle(k * period / 12)[0], atol=1e-4)
    assert wps[-1].pos_ned_m[2] == pytest.approx(4.0 + 0.05 * 2 * period, rel=1e-6)  # descending: deeper
    assert to_legs(items)[0] == ChangeSpeed(1, pytest.approx(0.5))


def test_a_duration_between_samples_ends_on_the_helix():
    items = helix_mission_of(PAPER, 40.0, points_per_turn=24)  # samples every 25 s: 0, 25, and the end at 40
    wps = [leg for leg in to_legs(items) if isinstance(leg, Waypoint)]
    assert len(wps) == 3 and np.allclose(wps[-1].pos_ned_m, PAPER(40.0)[0], atol=1e-4)


def test_bad_pattern_arguments_are_refused():
    with pytest.raises(ValueError):
        helix_mission(points_per_turn=2)
    with pytest.raises(ValueError):
        helix_mission(speed_mps=0.01, climb_mps=0.02)
