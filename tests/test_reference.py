"""Reference trajectories: the paper's helix in NED and the approach guidance."""
import math

import numpy as np
import pytest

from autopilot.guidance.approach import ApproachBlend
from auv.path import Helix


def _fd(f, t, h=1e-4):
    return (f(t + h) - f(t - h)) / (2 * h)


def test_paper_helix_in_ned():
    # Paper (z-up): [30 cos(πt/300), 30 sin(πt/300), 0.02 t] → NED [30 cos, −30 sin, −0.02 t]: it climbs.
    h = Helix()
    e, de, _ = h(150.0)
    np.testing.assert_allclose(e, [30 * math.cos(math.pi / 2), -30 * math.sin(math.pi / 2), -3.0], atol=1e-12)
    assert de[2] == pytest.approx(-0.02)  # going up is negative z in NED
    assert h.speed_mps() == pytest.approx(math.hypot(30 * math.pi / 300, 0.02))


@pytest.mark.parametrize("t", [3.0, 77.7, 290.0])
def test_helix_derivatives_match_finite_differences(t):
    h = Helix()
    np.testing.assert_allclose(h(t)[1], _fd(lambda s: h(s)[0], t), atol=1e-7)
    np.testing.assert_allclose(h(t)[2], _fd(lambda s: h(s)[1], t), atol=1e-7)


def test_approach_starts_at_rest_on_the_vehicle_and_ends_on_the_path():
    h = Helix()
    eta0 = np.array([50.0, 70.0, 35.0])
    g = ApproachBlend.engage(h, 2.0, eta0, speed_mps=0.5, min_distance_m=1.0)
    assert isinstance(g, ApproachBlend)
    r, dr, ddr = g(2.0)
    np.testing.assert_allclose(r, eta0, atol=1e-12)
    np.testing.assert_allclose(dr, 0.0, atol=1e-12)
    np.testing.assert_allclose(ddr, 0.0, atol=1e-9)
    t_end = 2.0 + g.duration_s
    for t in (t_end, t_end + 10.0):
        for a, b in zip(g(t), h(t)):
            np.testing.assert_allclose(a, b, atol=1e-12)
    for t in np.linspace(2.1, t_end - 0.1, 7):
        np.testing.assert_allclose(g(t)[1], _fd(lambda s: g(s)[0], t), atol=1e-6)
        np.testing.assert_allclose(g(t)[2], _fd(lambda s: g(s)[1], t), atol=1e-6)
    # The blend's own speed stays within the requested approach speed plus the path's speed.
    speeds = [np.linalg.norm(g(t)[1]) for t in np.linspace(2.0, t_end, 400)]
    assert max(speeds) <= 0.5 * 1.0001 + h.speed_mps()


def test_on_the_path_the_guidance_does_nothing():
    h = Helix()
    assert ApproachBlend.engage(h, 0.0, h(0.0)[0] + 0.3, speed_mps=0.5, min_distance_m=1.0) is h


def test_helix_samples_are_the_calls_at_every_time():
    """``Helix.samples`` (the whole run's reference at once, for the offline fast path) against ``Helix.__call__``
    at each time: the same numbers to the last bit (numpy's cos/sin against math's: equal on this machine;
    if a numpy build differs by an ulp this test says so, and the fast path's tolerance then owns it)."""
    import numpy as np

    from auv.path import Helix

    h = Helix(radius_m=10.0, omega_radps=0.02, direction=-1, climb_mps=0.02, centre_ned_m=(1.0, -2.0, 3.0),
              phase_rad=0.3)
    t = np.arange(60000) * 0.01
    E, D, A = h.samples(t)
    assert E.shape == D.shape == A.shape == (60000, 3)
    for k in range(0, 60000, 13):
        e, d, a = h(float(t[k]))
        assert np.array_equal(e, E[k]) and np.array_equal(d, D[k]) and np.array_equal(a, A[k]), k
