"""Control allocation: exactness, limits, saturation reporting and priority.

Wrench order [X N, Z N, K N·m, M N·m, N N·m], body FRD. Limits are asymmetric:
``-max_reverse_N <= f <= max_forward_N`` (scaled by ``limit_scale``).
"""

from __future__ import annotations

import itertools
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mixers.allocation import SATURATION_RTOL, Allocator
from mixers.geometry import Thruster, parse_thrusters

REPO = Path(__file__).resolve().parents[1]
HYPOTHESIS = settings(derandomize=True, deadline=None, database=None, max_examples=150)


def vehicle(name: str) -> tuple[Thruster, ...]:
    path = REPO / f"auv/config/vehicles/{name}.toml"
    with open(path, "rb") as handle:
        return parse_thrusters(tomllib.load(handle)["thrusters"], source=str(path))


def tilted_layout() -> tuple[Thruster, ...]:
    """2 + 4 layout with every thruster tilted 30°, asymmetric limits.

    Surge thrusters point 30° down, heave thrusters 30° forward, so every thruster
    contributes to both X and Z: depth and surge compete for the same thrusters.
    """
    c, s = np.cos(np.pi / 6), np.sin(np.pi / 6)
    rows = [("sp", (0.0, -0.3, 0.0), (c, 0.0, s)), ("ss", (0.0, 0.3, 0.0), (c, 0.0, s)),
            ("hfp", (0.45, -0.25, 0.0), (s, 0.0, c)), ("hfs", (0.45, 0.25, 0.0), (s, 0.0, c)),
            ("hrp", (-0.45, -0.25, 0.0), (s, 0.0, c)), ("hrs", (-0.45, 0.25, 0.0), (s, 0.0, c))]
    return tuple(Thruster(name, np.array(p), np.array(a), 60.0, 35.0, i + 1, i, "linear", 0.0)
                 for i, (name, p, a) in enumerate(rows))


LAYOUTS = {"paper": vehicle("paper"), "bluerov": vehicle("bluerov"), "tilted": tilted_layout()}


def weighted_cost(allocator: Allocator, f: np.ndarray, w: np.ndarray) -> float:
    return float(np.sum((allocator.weights * (allocator.B @ f - w)) ** 2))


def reference_box_lsq(allocator: Allocator, w: np.ndarray) -> float:
    """Independent formulation: optimal cost of the box-constrained weighted LSQ.

    Enumerates every assignment of each thruster to {free, lower, upper} (3**n), solves
    the free thrusters by ``np.linalg.lstsq`` and keeps the best point inside the box.
    The optimum has a representative at a vertex of its solution set, where the free
    columns are independent and the least-squares solution is unique, so this is exact.
    """
    b, weights, lower, upper = allocator.B, allocator.weights, allocator.lower_N, allocator.upper_N
    best = np.inf
    for states in itertools.product((0, 1, 2), repeat=b.shape[1]):
        state = np.array(states)
        f = np.where(state == 1, lower, np.where(state == 2, upper, 0.0))
        free = state == 0
        if free.any():
            f[free] = np.linalg.lstsq(weights[:, None] * b[:, free], weights * (w - b @ f), rcond=None)[0]
            if (f < lower - 1e-9).any() or (f > upper + 1e-9).any():
                continue
        best = min(best, weighted_cost(allocator, f, w))
    return best


@pytest.mark.parametrize("name", ["paper", "bluerov"])
def test_unsaturated_solution_is_minimum_norm_pseudo_inverse(name):
    # With B of full row rank the weighted inverse equals B⁺, and inside the box the
    # allocator returns f = B⁺ w, the smallest-norm thrust vector that produces w.
    allocator = Allocator(LAYOUTS[name])
    np.testing.assert_allclose(allocator.P, np.linalg.pinv(allocator.B), atol=1e-12)
    w = np.array([10.0, 30.0, 1.0, -2.0, 0.5])
    result = allocator.allocate(w)
    np.testing.assert_allclose(result.thrust_N, np.linalg.lstsq(allocator.B, w, rcond=None)[0], atol=1e-12)
    assert result.feasible and not result.saturated.any()


@pytest.mark.parametrize("name", list(LAYOUTS))
def test_feasible_wrench_is_reproduced(name):
    # Any wrench made by thrusts inside the box is producible, so B·f must equal it even
    # when the minimum-norm solution leaves the box (the box solve must find another f).
    allocator = Allocator(LAYOUTS[name])
    rng = np.random.default_rng(20240607)
    for _ in range(300):
        f_true = rng.uniform(allocator.lower_N, allocator.upper_N)
        w = allocator.B @ f_true
        result = allocator.allocate(w)
        np.testing.assert_allclose(result.achieved, w, atol=1e-9 * (1 + np.abs(w).max()))
        np.testing.assert_allclose(allocator.B @ result.thrust_N, result.achieved, atol=1e-12)
        assert result.feasible
        assert np.all(result.thrust_N <= allocator.upper_N) and np.all(result.thrust_N >= allocator.lower_N)


magnitudes = st.sampled_from([1e-3, 1.0, 30.0, 300.0, 3e3, 1e6, 1e12])
unit_wrench = st.lists(st.floats(-1.0, 1.0, allow_nan=False), min_size=5, max_size=5)


@HYPOTHESIS
@given(layout=st.sampled_from(sorted(LAYOUTS)), direction=unit_wrench, magnitude=magnitudes,
       scale=st.sampled_from([1.0, 0.5, 0.1]), iterations=st.sampled_from([None, 1, 2]))
def test_limits_never_exceeded_and_reports_are_consistent(layout, direction, magnitude, scale, iterations):
    # Whatever is asked (including 1e12 N and a single active-set iteration), thrust stays
    # within the asymmetric, scaled limits; the saturated mask is exactly the thrusters at
    # a limit; unallocated is what was asked minus what B·f produces.
    allocator = Allocator(LAYOUTS[layout], limit_scale=scale, max_iterations=iterations)
    w = np.array(direction) * magnitude
    result = allocator.allocate(w)
    f = result.thrust_N
    assert np.all(f <= allocator.upper_N) and np.all(f >= allocator.lower_N)
    np.testing.assert_allclose(allocator.upper_N, scale * np.array([t.max_forward_N for t in LAYOUTS[layout]]))
    tol = SATURATION_RTOL * np.maximum(allocator.upper_N, -allocator.lower_N)
    at_limit = (np.abs(f - allocator.upper_N) <= tol) | (np.abs(f - allocator.lower_N) <= tol)
    np.testing.assert_array_equal(result.saturated, at_limit)
    np.testing.assert_array_equal(result.achieved, allocator.B @ f)
    np.testing.assert_array_equal(result.unallocated, w - result.achieved)
    if result.feasible:
        assert np.abs(result.unallocated).max() <= 1e-9 * (1 + np.abs(w).max())


@settings(derandomize=True, deadline=None, database=None, max_examples=40)
@given(layout=st.sampled_from(sorted(LAYOUTS)), direction=unit_wrench,
       magnitude=st.sampled_from([30.0, 300.0, 3e3]), priority=st.sampled_from([1.0, 1e3]))
def test_saturated_solution_is_optimal(layout, direction, magnitude, priority):
    # The active-set solve must reach the optimum of the box-constrained weighted
    # least-squares problem, checked against brute-force enumeration of active sets.
    allocator = Allocator(LAYOUTS[layout], priority_weight=priority)
    w = np.array(direction) * magnitude
    best = reference_box_lsq(allocator, w)
    cost = weighted_cost(allocator, allocator.allocate(w).thrust_N, w)
    # Tolerance: relative float round-off of the cost, plus an absolute floor of
    # (1e-7 · weighted request)², i.e. a residual below 1e-7 of the request.
    assert cost <= best * (1 + 1e-9) + 1e-14 * (1 + magnitude) ** 2 * priority ** 2


def test_depth_and_attitude_before_surge_on_shared_thrusters():
    # Tilted layout: X and Z come from the same thrusters. Ask for 80 % of the largest
    # pure Z plus a surge far beyond reach: depth holding (Z, with K = M = 0) must be
    # met and the surge demand absorbs the shortfall.
    allocator = Allocator(tilted_layout())
    z_alone = max(s for s in np.linspace(0, 500, 5001) if allocator.allocate([0, s, 0, 0, 0]).feasible)
    w = np.array([400.0, 0.8 * z_alone, 0.0, 0.0, 0.0])
    result = allocator.allocate(w)
    assert not result.feasible and result.saturated.any()
    z_error, x_error = abs(result.unallocated[1]), abs(result.unallocated[0])
    assert x_error > 50.0  # the surge request really was out of reach
    assert z_error / abs(w[1]) <= 1e-4 * x_error / abs(w[0])
    np.testing.assert_allclose(result.unallocated[1:4], 0.0, atol=1e-2)  # Z, K, M held
    # Without priority the same request trades depth for surge.
    flat = Allocator(tilted_layout(), primary=()).allocate(w)
    assert abs(flat.unallocated[1]) > 100 * max(z_error, 1e-6)


def test_paper_saturated_surge_keeps_depth():
    # On the 2 + 4 layout surge and heave use disjoint thrusters: a surge request of
    # 2000 N (reach 500 N) saturates both surge thrusters at +250 N while the 700 N
    # depth-holding demand (reach 1000 N) and a pitch moment are met exactly.
    allocator = Allocator(LAYOUTS["paper"])
    result = allocator.allocate([2000.0, 700.0, 0.0, 20.0, 0.0])
    np.testing.assert_allclose(result.thrust_N[:2], 250.0)
    np.testing.assert_allclose(result.achieved, [500.0, 700.0, 0.0, 20.0, 0.0], atol=1e-9)
    np.testing.assert_array_equal(result.saturated, [True, True, False, False, False, False])
    np.testing.assert_allclose(result.unallocated, [1500.0, 0, 0, 0, 0], atol=1e-9)


def test_bluerov_asymmetric_reverse_limit():
    # BlueROV T200s push 51.4 N forward but only 39.9 N in reverse: a full-reverse surge
    # request saturates at −2·39.9 N, a full-forward one at +2·51.4 N.
    allocator = Allocator(LAYOUTS["bluerov"])
    assert allocator.allocate([-500.0, 0, 0, 0, 0]).achieved[0] == pytest.approx(-79.8)
    assert allocator.allocate([500.0, 0, 0, 0, 0]).achieved[0] == pytest.approx(102.8)


def test_limit_scale_for_first_dive():
    # With limits scaled to 30 % the vehicle can push at most 0.3·2·250 N forward.
    allocator = Allocator(LAYOUTS["paper"], limit_scale=0.3)
    result = allocator.allocate([1000.0, 0, 0, 0, 0])
    assert result.achieved[0] == pytest.approx(150.0)
    assert np.all(np.abs(result.thrust_N) <= 75.0)
    for bad in (0.0, 1.5, -1.0):
        with pytest.raises(ValueError, match="limit_scale"):
            Allocator(LAYOUTS["paper"], limit_scale=bad)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_request_gives_zero_thrust_and_fault(bad):
    # A NaN or infinite request must never reach the thrusters: zero thrust, flagged,
    # and no NaN in the report (the bad entry reads 0, the rest is the request).
    allocator = Allocator(LAYOUTS["paper"])
    result = allocator.allocate([10.0, bad, 1.0, 0.0, 0.0])
    np.testing.assert_array_equal(result.thrust_N, np.zeros(6))
    assert not result.feasible and not result.finite_input
    np.testing.assert_array_equal(result.unallocated, [10.0, 0.0, 1.0, 0.0, 0.0])
    assert not result.saturated.any()


def test_result_is_read_only_and_shape_checked():
    allocator = Allocator(LAYOUTS["paper"])
    result = allocator.allocate(np.zeros(5))
    with pytest.raises(ValueError):
        result.thrust_N[0] = 1.0  # a later call cannot alias or be altered through a result
    np.testing.assert_array_equal(result.thrust_N, np.zeros(6))  # zero request, zero thrust
    with pytest.raises(ValueError, match="shape"):
        allocator.allocate(np.zeros(6))
    with pytest.raises(ValueError, match="primary"):
        Allocator(LAYOUTS["paper"], primary=("Y",))
