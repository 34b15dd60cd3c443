"""The compiled allocator (mixers/kernels.py, mixers/fast_allocation.py) and lag compensator
(autopilot/core/kernels/actuator.py) against the reference :class:`~mixers.allocation.Allocator` and
:class:`~autopilot.core.actuator.LagCompensator`, the oracles.

Inputs: the wrenches and desired thrusts of closed-loop runs of the offline simulator (paper-helix,
paper-helix-noise, bluerov-helix, bluerov2-heavy-helix, 10 s each, through the thrusters), recorded with the
reference's results; seeded random and hypothesis wrenches on every shipped layout and a tilted one, with limit
scales, passive rows, other weights and iteration caps, from well inside the limits to 30 times over them, and
with non-finite entries. Every field of every result is compared.

Bounds. The discrete outputs (``saturated``, ``feasible``, ``finite_input``, the lag's ``limited``) must be
equal. The allocation's matrix-vector products sum in index order where numpy's BLAS may not: thrust errors are
taken relative to ``max(1, largest limit)`` (N), ``achieved`` and ``unallocated`` relative to
``max(1, |w|, |achieved|)``; measured at most 1.4e-15 on the closed-loop wrenches and 1.5e-15 on the random ones
(saturated solves up to 30 times the limits). Where the box problem's optimum is not unique (a null space of B) the
two solves can stop at different optimal thrusts, ties to rounding (:func:`_compare`): never on the recorded
runs, none in 1500 random wrenches on any shipped layout, 4 to 9 on the tilted test layout, whose objectives and
achieved wrenches then agree to 2.1e-14. ``TOL_REL = 1e-12`` is 47 times the largest error measured, 660 times
the largest outside ties. The lag kernels are the same float operations as the reference: bit for bit.
"""
from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from auv.config import load_vehicle
from autopilot.core.actuator import LagCompensator
from autopilot.core.kernels.actuator import lag_dt, lag_mean_factors, lag_mean_thrust, lag_params, lag_step
from autopilot.sim.offline import simulate
from mixers.allocation import Allocator
from mixers.fast_allocation import FastAllocator
from mixers.geometry import PASSIVE_ROW, Thruster
from mixers.kernels import MAX_THRUSTERS, allocator_params
from tests.test_mixer_allocation import tilted_layout

DURATION_S = 10.0
RUNS = {sc: (sc, 1.0) for sc in ("paper-helix", "paper-helix-noise", "bluerov-helix", "bluerov2-heavy-helix")}
RUNS.update({"paper-helix-scaled": ("paper-helix", 0.5), "bluerov-helix-scaled": ("bluerov-helix", 0.3),
             "bluerov2-heavy-helix-scaled": ("bluerov2-heavy-helix", 0.3)})
"""Recorded runs: scenario, thrust_scale (the scaled ones, a first dive's limits, saturate the allocation)."""
TOL_REL = 1e-12
"""Relative error of the allocation's outputs (module docstring: measured ≤ 2.1e-14, margin 47)."""
HYPOTHESIS = settings(derandomize=True, deadline=None, database=None, max_examples=300)


def _allocator(vehicle: str, **kw) -> Allocator:
    veh = load_vehicle(vehicle)
    return Allocator(veh.thrusters, passive=[PASSIVE_ROW[d] for d in veh.passive_dofs], **kw)


LAYOUTS = {
    "paper": lambda: _allocator("paper"),
    "bluerov": lambda: _allocator("bluerov"),
    "bluerov2": lambda: _allocator("bluerov2"),  # vectored: the sway row, passive pitch
    "bluerov2-heavy": lambda: _allocator("bluerov2-heavy"),  # 8 thrusters, the sway row
    "paper-scaled": lambda: _allocator("paper", limit_scale=0.3),
    "bluerov-passive-K": lambda: Allocator(load_vehicle("bluerov").thrusters, passive=("K",)),
    "tilted": lambda: Allocator(tilted_layout()),  # surge and heave share every thruster
    "tilted-weights": lambda: Allocator(tilted_layout(), dof_weights=[2.0, 1.0, 0.5, 3.0, 1.5], primary=("Z",),
                                        priority_weight=50.0),
    "tilted-plain": lambda: Allocator(tilted_layout(), primary=()),
    "bluerov2-heavy-1-iteration": lambda: _allocator("bluerov2-heavy", max_iterations=1),
    "paper-2-iterations": lambda: _allocator("paper", max_iterations=2),
}

MAX_TIES = {layout: 30 if layout.startswith("tilted") else 0 for layout in LAYOUTS}
"""Ties (:func:`_compare`) allowed in test_random_wrenches_on_every_layout's 1500 wrenches: measured 0 on the
shipped layouts, 4 to 9 on the tilted ones (their symmetric thrusters share every row); 30 is 2 %."""


def _record(scenario: str, thrust_scale: float) -> dict:
    """A closed-loop run's allocations and lag steps with the reference's results, and the objects as built."""
    rec = {"alloc": [], "lag": []}

    def hook(t, x, pipe):
        if "allocator" in rec:
            return
        alloc, lag = pipe.allocator, pipe.lag
        rec.update(allocator=alloc, lag_initial=copy.deepcopy(lag), dt=pipe.dt)
        allocate, step = alloc.allocate, lag.step

        def recorded_allocate(w):
            res = allocate(w)
            rec["alloc"].append((np.array(w, float), res))
            return res

        def recorded_step(f_desired):
            u, limited = step(f_desired)
            rec["lag"].append((np.array(f_desired, float), u.copy(), limited.copy(), lag.f_hat.copy()))
            return u, limited

        alloc.allocate, lag.step = recorded_allocate, recorded_step

    res = simulate(scenario, duration_s=DURATION_S, actuators="thrusters", record=False, hook=hook,
                   thrust_scale=thrust_scale)
    assert res.diverged_at_s is None
    assert len(rec["alloc"]) == len(rec["lag"]) == round(DURATION_S * 100.0)
    return rec


@pytest.fixture(scope="module")
def runs():
    return {name: _record(*run) for name, run in RUNS.items()}


def _cost(alloc: Allocator, f: np.ndarray, w: np.ndarray) -> float:
    """The saturated solve's objective ‖W (B f − w)‖² (the controlled rows; the sway row's request is 0)."""
    B, ws = alloc._Bs, alloc._ws
    wf = np.append(w, 0.0) if alloc.holds_sway else w
    return float(np.sum((ws * (B @ f - wf)) ** 2))


def _compare(alloc: Allocator, w, a, b) -> tuple[float, bool]:
    """Two AllocationResults of ``w``: (largest relative error, tie).

    Either every field agrees (the discrete ones equal, the others to the returned error), or the reference's
    box problem has several optimal thrust vectors (a layout with more thrusters than rows: a null space) and the
    two solves, whose ratio and KKT tests tie to rounding between symmetric thrusters, stopped at different
    ones. A tie must have the same objective (to ``TOL_REL``), the same achieved and unallocated wrench and the
    same ``feasible``; only ``thrust_N`` and ``saturated`` differ.
    """
    assert (a.feasible, a.finite_input) == (b.feasible, b.finite_input)
    assert b.saturated.dtype == np.bool_ and b.thrust_N.shape == a.thrust_N.shape
    assert not any(x.flags.writeable for x in (b.thrust_N, b.achieved, b.unallocated, b.saturated))
    assert np.isfinite(b.thrust_N).all() and np.isfinite(b.achieved).all() and np.isfinite(b.unallocated).all()
    assert np.all((b.thrust_N >= alloc.lower_N) & (b.thrust_N <= alloc.upper_N))
    f_scale = max(1.0, float(np.max(np.maximum(alloc.upper_N, -alloc.lower_N))))
    w_scale = max(1.0, float(np.max(np.abs(a.achieved))), float(np.max(np.abs(a.unallocated + a.achieved))))
    err_w = max(float(np.max(np.abs(a.achieved - b.achieved))), float(np.max(np.abs(a.unallocated - b.unallocated))))
    err_f = float(np.max(np.abs(a.thrust_N - b.thrust_N))) / f_scale
    if np.array_equal(a.saturated, b.saturated) and err_f <= TOL_REL:
        return max(err_f, err_w / w_scale), False
    w = np.asarray(w, float)
    c_a, c_b = _cost(alloc, a.thrust_N, w), _cost(alloc, b.thrust_N, w)
    assert abs(c_b - c_a) <= TOL_REL * max(1.0, c_a), (w, a, b)
    return max(err_w / w_scale, abs(c_b - c_a) / max(1.0, c_a)), True


@pytest.mark.parametrize("run", sorted(RUNS))
def test_closed_loop_allocations(runs, run):
    """The run's allocator on its closed-loop wrenches: every field of every result as the reference's (no tie
    on these, measured); the scaled runs saturate (the box solve runs)."""
    rec = runs[run]
    fast = FastAllocator.from_allocator(rec["allocator"])
    worst, saturated, ties = 0.0, 0, 0
    for w, ref in rec["alloc"]:
        err, tie = _compare(rec["allocator"], w, ref, fast.allocate(w))
        worst, ties = max(worst, err), ties + tie
        saturated += not ref.feasible
    assert worst <= TOL_REL and ties == 0
    if run.endswith("scaled"):
        assert saturated >= 5  # measured 7 (bluerov2-heavy) to 899 (paper) of the 1000 periods


@pytest.mark.parametrize("run", sorted(RUNS))
def test_closed_loop_lag_compensation(runs, run):
    """The lag kernel from the run's initial thrust model on its desired thrusts: u, limited and f̂ bit for bit."""
    rec = runs[run]
    lag = rec["lag_initial"]
    lp = lag_params(lag)
    f_hat = lag.f_hat.copy()
    n = f_hat.size
    u, limited = np.empty(n), np.empty(n, np.bool_)
    clipped = 0
    for f_desired, u_ref, limited_ref, f_hat_ref in rec["lag"]:
        lag_step(lp, f_hat, f_desired, u, limited)
        assert np.array_equal(u, u_ref) and np.array_equal(limited, limited_ref)
        assert np.array_equal(f_hat, f_hat_ref)
        clipped += bool(limited.any())
    assert clipped > 0  # the clipping flags are exercised


@pytest.mark.parametrize("scenario", ["paper-helix", "bluerov-helix"])
def test_lag_mean_factors_and_mean_thrust(runs, scenario):
    """mean_factors over a whole period, parts of it, nothing; the mean thrust of a command: bit for bit."""
    lag = runs[scenario]["lag_initial"]
    lp, dt = lag_params(lag), lag_dt(lag)
    out = np.empty(lag.tau.size)
    for h in (dt, 0.5 * dt, 0.013 * dt, 1e-9, 0.0, -1.0, 1.7 * dt):
        lag_mean_factors(lp, dt, h, out)
        assert np.array_equal(out, lag.mean_factors(h))
    rng = np.random.default_rng(3)
    m = lag.mean_factors(dt)
    for _ in range(50):
        f0, f1 = rng.normal(0, 40.0, out.size), rng.normal(0, 40.0, out.size)
        lag_mean_thrust(f0, f1, m, out)
        assert np.array_equal(out, f0 + (f1 - f0) * m)


@pytest.mark.parametrize("kappa", [1.0, 0.3])
def test_lag_kernel_on_random_and_non_finite_desired_thrust(kappa):
    """Random desired thrusts far over the limits, no lag on some thrusters, NaN and ±inf entries; the deadbeat
    inverse and a softer one (κ = 0.3, ``[controller] lag_inverse``)."""
    rng = np.random.default_rng(9)
    tau = np.array([0.05, 0.0, 0.1, 0.02, 0.0, 0.3])
    ref = LagCompensator(tau, 0.01, -np.array([30.0, 40, 10, 5, 60, 1]), np.array([50.0, 40, 20, 5, 70, 2]),
                         kappa=kappa)
    lp = lag_params(ref)
    f_hat = ref.f_hat.copy()
    u, limited = np.empty(6), np.empty(6, np.bool_)
    for k in range(2000):
        fd = rng.normal(0.0, 1.0, 6) * rng.choice([1.0, 20.0, 200.0])
        if k % 97 == 0:
            fd[rng.integers(0, 6)] = rng.choice([np.nan, np.inf, -np.inf])
        if k % 101 == 0:
            ref.reset()
            f_hat[:] = 0.0
        u_ref, limited_ref = ref.step(fd)
        lag_step(lp, f_hat, fd, u, limited)
        assert np.array_equal(u, u_ref, equal_nan=True) and np.array_equal(limited, limited_ref)
        assert np.array_equal(f_hat, ref.f_hat, equal_nan=True)


def _random_wrenches(alloc: Allocator, rng, n: int) -> np.ndarray:
    """Wrenches along random directions, from 1 % to 30 times what the layout can make along each axis."""
    reach = np.abs(alloc.B) @ np.maximum(alloc.upper_N, -alloc.lower_N)  # the most each row can get
    reach = np.where(reach > 0.0, reach, 1.0)
    d = rng.normal(size=(n, 5))
    d[rng.random((n, 5)) < 0.3] = 0.0  # some axes not asked
    return d * reach * rng.choice([0.01, 0.1, 0.5, 1.0, 3.0, 30.0], size=(n, 1))


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_random_wrenches_on_every_layout(layout):
    alloc = LAYOUTS[layout]()
    fast = FastAllocator.from_allocator(alloc)
    worst, saturated, ties = 0.0, 0, 0
    for w in _random_wrenches(alloc, np.random.default_rng(21), 1500):
        ref = alloc.allocate(w)
        err, tie = _compare(alloc, w, ref, fast.allocate(w))
        worst, ties = max(worst, err), ties + tie
        saturated += not ref.feasible
    assert worst <= TOL_REL
    assert 300 < saturated < 1500  # both paths exercised
    assert ties <= MAX_TIES[layout]


_ENTRY = st.one_of(st.floats(-1e4, 1e4), st.floats(), st.sampled_from([0.0, np.nan, np.inf, -np.inf]))


@HYPOTHESIS
@given(layout=st.sampled_from(sorted(LAYOUTS)), w=st.lists(_ENTRY, min_size=5, max_size=5))
def test_hypothesis_wrenches(layout, w):
    """Any wrench: entries within ±1e4 (N, N·m: up to a hundred times the shipped limits), any float (up to
    ±1.8e308, subnormals), non-finite."""
    alloc = _built(layout)
    w = np.array(w, float)
    assert _compare(alloc, w, alloc.allocate(w), _built_fast(layout).allocate(w))[0] <= TOL_REL


_CACHE: dict = {}


def _built(layout: str) -> Allocator:
    if layout not in _CACHE:
        _CACHE[layout] = LAYOUTS[layout]()
    return _CACHE[layout]


def _built_fast(layout: str) -> FastAllocator:
    key = ("fast", layout)
    if key not in _CACHE:
        _CACHE[key] = FastAllocator.from_allocator(_built(layout))
    return _CACHE[key]


def test_non_finite_request_is_the_reference_fault():
    alloc = _built("bluerov2")
    fast = _built_fast("bluerov2")
    for w in ([np.nan, 1.0, 2.0, 3.0, 4.0], [0.0, np.inf, 0.0, 0.0, 0.0], [-np.inf, np.nan, 5.0, 0.0, 1.0]):
        ref, res = alloc.allocate(w), fast.allocate(w)
        assert not res.finite_input and not res.feasible
        assert np.array_equal(res.unallocated, ref.unallocated) and not res.thrust_N.any()


def test_the_drop_in_interface():
    """Constructed as Allocator is (the same arguments), the same attributes; shape errors as the reference's."""
    veh = load_vehicle("paper")
    ref = Allocator(veh.thrusters, limit_scale=0.5)
    fast = FastAllocator(veh.thrusters, limit_scale=0.5)
    for name in ("B", "P", "weights", "lower_N", "upper_N"):
        assert np.array_equal(getattr(fast, name), getattr(ref, name))
    assert (fast.names, fast.limit_scale, fast.max_iterations, fast.holds_sway, fast.passive) == \
           (ref.names, ref.limit_scale, ref.max_iterations, ref.holds_sway, ref.passive)
    w = [10.0, -80.0, 1.0, 2.0, 3.0]
    for w_in in (w, np.repeat(w, 2)[::2]):  # a list, as the reference takes; a strided view
        err, tie = _compare(ref, w, ref.allocate(w), fast.allocate(w_in))
        assert err <= TOL_REL and not tie
    for bad in ([1.0, 2.0], np.zeros((5, 1))):
        with pytest.raises(ValueError):
            fast.allocate(bad)
    p = allocator_params(ref)
    assert p.dtype == np.float64 and p.ndim == 1


def test_more_thrusters_than_the_kernel_holds_is_refused():
    """Above MAX_THRUSTERS the reference computes each subset inverse per call: the drop-in refuses."""
    n = MAX_THRUSTERS + 1
    ang = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    ths = tuple(Thruster(f"t{i}", np.array([0.3 * np.cos(a), 0.3 * np.sin(a), 0.05 * (i % 3 - 1)]),
                         np.array([np.cos(a + 1.0), np.sin(a + 1.0), 0.3 * (i % 2) - 0.15]) /
                         np.linalg.norm([np.cos(a + 1.0), np.sin(a + 1.0), 0.3 * (i % 2) - 0.15]),
                         40.0, 30.0, i + 1, i, "linear", 0.0) for i, a in enumerate(ang))
    with pytest.raises(NotImplementedError, match="thrusters"):
        FastAllocator(ths)
