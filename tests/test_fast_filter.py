"""The compiled state filter (autopilot/core/kernels/filter.py, autopilot/core/fast_filter.py) against the
reference :class:`~autopilot.core.estimator.StateFilter` (filterpy for the Kalman filters), the oracle.

Inputs: what the filter is given in closed-loop runs of the offline simulator (paper-helix, paper-helix-noise,
bluerov-helix, bluerov2-heavy-helix, 10 s each, through the thrusters), recorded with the reference's outputs
and the pipeline's expected accelerations; the same sequences with position at DVL rates (10 and 4 Hz: the
propagation between fixes and the learnt bias); every filter kind and option on them; seeded random inputs
with non-finite entries. Every output is compared each step.

Bounds. The TD, ``none`` and the propagation are the same float operations as the reference: compared bit for
bit where they are (``none``, TD), else to ``TOL_REL``. The Kalman kernel writes filterpy's 6 × 6 products and
inverse as 2 × 2 blocks, so it differs by reassociation. The error of an output relative to ``max(1, |ref|)``
(metres, m/s, rad/s), measured: at most 2.2e-16 on the closed-loop sequences (the propagation at DVL rates: 4.7e-16),
7.1e-15 on the random ones (positions jumping by metres each step); ``TOL_REL = 1e-12`` is 140 times the largest.
"""
from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pytest

from auv.frames import rot_zyx
from autopilot.core.estimator import FilterConfig, StateFilter
from autopilot.core.fast_filter import FastStateFilter, unsupported
from autopilot.core.kernels.filter import FS_KR_X, FS_KT_X, accel_params, expected_accel_ned
from autopilot.sim.offline import simulate

DURATION_S = 10.0
SCENARIOS = ("paper-helix", "paper-helix-noise", "bluerov-helix", "bluerov2-heavy-helix")
TOL_REL = 1e-12
"""Output error relative to ``max(1, |reference|)`` (module docstring: measured ≤ 7.1e-15, margin 140)."""
KALMAN = dict(kind="kalman", r_eta1=0.02, r_v1=0.005, r_v2=0.002, q_v1=1.0e-3, q_v2=1.0e8)
"""The Kalman filter the bluerov scenarios ship."""
CONFIGS = {
    "td": FilterConfig(),
    "td-model": FilterConfig(velocity_between_fixes="model"),
    "none": FilterConfig(kind="none"),
    "none-model": FilterConfig(kind="none", velocity_between_fixes="model"),
    "kalman": FilterConfig(**KALMAN),
    "kalman-model": FilterConfig(**KALMAN, velocity_between_fixes="model"),
    "kalman-default": FilterConfig(kind="kalman"),
}


def _record(scenario: str) -> dict:
    """A closed-loop run's filter inputs and outputs, expected accelerations, and the constructed filter."""
    rec = {"filter": [], "accel": []}

    def hook(t, x, pipe):
        if "cfg" in rec:
            return
        sf = pipe.filter
        rec.update(cfg=sf.cfg, dt=sf.dt, pipe_model=(pipe._M.copy(), pipe._W, pipe._d_lin.copy(),
                                                      pipe._d_quad.copy()))
        step, accel = sf.step, pipe.expected_accel_ned

        def filter_step(eta1, R, v1, v2, accel_ned=None):
            inputs = tuple(np.array(a, float) for a in (eta1, R, v1, v2))
            est = step(eta1, R, v1, v2, accel_ned=accel_ned)
            rec["filter"].append((inputs, None if accel_ned is None else np.array(accel_ned, float), sf.eta1_time_s,
                                  (est.eta1.copy(), est.R.copy(), est.v1.copy(), est.v2.copy())))
            return est

        def expected(R, v1, v2):
            out = accel(R, v1, v2)
            rec["accel"].append((np.array(R, float), np.array(v1, float), np.array(v2, float),
                                 np.array(pipe._force_prev, float), out.copy()))
            return out

        sf.step, pipe.expected_accel_ned = filter_step, expected

    res = simulate(scenario, duration_s=DURATION_S, actuators="thrusters", record=False, hook=hook)
    assert res.diverged_at_s is None
    assert len(rec["filter"]) == round(DURATION_S * 100.0)
    return rec


@pytest.fixture(scope="module")
def runs():
    return {sc: _record(sc) for sc in SCENARIOS}


def _rel_err(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b))))


def _replay(cfg, dt, inputs, ref=None, fast=None, stats=None) -> float:
    """Feed ``inputs`` (((eta1, R, v1, v2), accel, t_eta1), …) to a reference and a compiled filter; the
    largest relative output error, after checking R, the bias and the finite masks each step (``stats``, a
    dict: counts the non-finite output entries)."""
    ref = StateFilter(cfg, dt) if ref is None else ref
    fast = FastStateFilter(cfg, dt) if fast is None else fast
    worst = 0.0
    for (eta1, R, v1, v2), accel, t_eta1 in inputs:
        ref.eta1_time_s = fast.eta1_time_s = t_eta1
        a = ref.step(eta1, R, v1, v2, accel_ned=accel)
        b = fast.step(eta1, R, v1, v2, accel_ned=accel)
        assert np.array_equal(a.R, b.R, equal_nan=True) and b.R is not R
        for x, y in ((a.eta1, b.eta1), (a.v1, b.v1), (a.v2, b.v2), (ref.accel_bias_body, fast.accel_bias_body)):
            fin = np.isfinite(x)
            assert np.array_equal(fin, np.isfinite(y))
            if stats is not None:
                stats["nonfinite"] = stats.get("nonfinite", 0) + int((~fin).sum())
            if fin.any():
                worst = max(worst, _rel_err(y[fin], x[fin]))
    return worst


def _at_rate(recorded, hz: float):
    """The recorded inputs with position (and the body velocity with it) from a sensor at ``hz``: held between
    samples, each with its vehicle time, as the loop gives them (autopilot.loop.runner)."""
    every = round(100.0 / hz)
    out = []
    for k, ((eta1, R, v1, v2), accel, _, _) in enumerate(recorded):
        if k % every == 0:
            held = (eta1, v1, k * 0.01)
        out.append(((held[0], R, held[1], v2), accel, held[2]))
    return out


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_closed_loop_filter_outputs(runs, scenario):
    """The scenario's own filter on its closed-loop inputs: every output of every step as the reference's."""
    rec = runs[scenario]
    fast = FastStateFilter(rec["cfg"], rec["dt"])
    worst = 0.0
    for (eta1, R, v1, v2), accel, t_eta1, (e_ref, R_ref, v1_ref, v2_ref) in rec["filter"]:
        fast.eta1_time_s = t_eta1
        est = fast.step(eta1, R, v1, v2, accel_ned=accel)
        assert np.array_equal(est.R, R_ref)
        worst = max(worst, _rel_err(est.eta1, e_ref), _rel_err(est.v1, v1_ref), _rel_err(est.v2, v2_ref))
    assert worst <= TOL_REL
    if rec["cfg"].kind == "none":  # the same operations: bit for bit
        assert worst == 0.0


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_expected_accel_ned_kernel(runs, scenario):
    """The kernel of ControlPipeline.expected_accel_ned on the run's inputs (recorded only where the scenario
    propagates the velocity: the bluerov ones), and on the paper vehicle's model with random states."""
    rec = runs[scenario]
    ap = accel_params(*rec["pipe_model"])
    out = np.empty(3)
    calls = rec["accel"]
    if rec["cfg"].velocity_between_fixes == "model":
        assert len(calls) == len(rec["filter"])
    rng = np.random.default_rng(7)
    for _ in range(200):  # random states through the reference formula (a pipeline-independent copy)
        R = rot_zyx(*rng.uniform(-3.0, 3.0, 3))
        v1, v2, fp = rng.normal(0, 1.0, 3), rng.normal(0, 1.0, 3), rng.normal(0, 50.0, 2)
        calls = calls + [(R, v1, v2, fp, _expected_reference(rec["pipe_model"], fp, R, v1, v2))]
    worst = 0.0
    for R, v1, v2, force_prev, ref in calls:
        expected_accel_ned(ap, force_prev, R, v1, v2, out)
        worst = max(worst, _rel_err(out, ref))
    assert worst <= TOL_REL


def _expected_reference(model, force_prev, R, v1, v2):
    """ControlPipeline.expected_accel_ned's formula, with its attributes given."""
    M, W, d_lin, d_quad = model
    F = np.array([force_prev[0], 0.0, force_prev[1]]) + W * R[2]
    F -= (d_lin + d_quad * np.abs(v1)) * v1
    v1dot = (F - np.cross(v2, M * v1)) / M
    return R @ (v1dot + np.cross(v2, v1))


@pytest.mark.parametrize("name", sorted(CONFIGS))
@pytest.mark.parametrize("hz", [100.0, 10.0, 4.0])
def test_every_kind_on_recorded_inputs_at_sensor_rates(runs, name, hz):
    """Each filter kind and option on bluerov-helix's and paper-helix-noise's inputs (with the expected
    accelerations of bluerov-helix), position at the loop rate or held between DVL fixes."""
    cfg = CONFIGS[name]
    worst = 0.0
    for scenario in ("bluerov-helix", "paper-helix-noise"):
        rec = runs[scenario]
        inputs = _at_rate(rec["filter"], hz)
        if scenario == "paper-helix-noise":  # no accelerations recorded there: bluerov-helix's, as inputs
            accels = [a for _, a, _ in _at_rate(runs["bluerov-helix"]["filter"], hz)]
            inputs = [(x, a, t) for (x, _, t), a in zip(inputs, accels)]
        if hz == 100.0:
            inputs = [(x, a, None) for x, a, _ in inputs]  # the offline simulator's: no timestamps
        worst = max(worst, _replay(cfg, rec["dt"], inputs))
    assert worst <= TOL_REL
    if cfg.kind != "kalman" and hz == 100.0:
        assert worst == 0.0  # the same operations, and nothing propagated


def test_the_bias_is_learnt_as_the_reference_learns_it(runs):
    """With ``model`` and a DVL at 4 Hz the bias moves (it is not trivially zero) and matches."""
    cfg = CONFIGS["kalman-model"]
    rec = runs["bluerov-helix"]
    ref, fast = StateFilter(cfg, rec["dt"]), FastStateFilter(cfg, rec["dt"])
    _replay(cfg, rec["dt"], _at_rate(rec["filter"], 4.0), ref, fast)
    assert np.abs(ref.accel_bias_body).max() > 1e-3
    assert _rel_err(fast.accel_bias_body, ref.accel_bias_body) <= TOL_REL


@pytest.mark.parametrize("name", ["td-model", "kalman-model", "none-model"])
def test_a_filter_taken_over_mid_run_continues_as_the_reference(runs, name):
    """FastStateFilter.from_reference of a filter 300 periods into a run (4 Hz fixes), then both on: the state
    arrays carry everything (position, velocity, bias, TD and Kalman states, the fix bookkeeping)."""
    cfg = CONFIGS[name]
    rec = runs["bluerov-helix"]
    inputs = _at_rate(rec["filter"], 4.0)
    ref = StateFilter(cfg, rec["dt"])
    _replay(cfg, rec["dt"], inputs[:301], ref, FastStateFilter(cfg, rec["dt"]))
    twin = copy.deepcopy(ref)
    fast = FastStateFilter.from_reference(ref)
    assert _replay(cfg, rec["dt"], inputs[301:], ref, fast) <= TOL_REL
    _replay(cfg, rec["dt"], inputs[301:], twin, FastStateFilter(cfg, rec["dt"]))  # from_reference changed nothing
    assert np.array_equal(twin.accel_bias_body, ref.accel_bias_body)


def _random_inputs(rng, n: int, nonfinite: float):
    out = []
    t_eta1 = 0.0
    for k in range(n):
        eta1 = rng.normal(0.0, 5.0, 3)
        R = rot_zyx(*rng.uniform(-3.0, 3.0, 3))
        v1, v2, accel = rng.normal(0.0, 1.0, 3), rng.normal(0.0, 1.0, 3), rng.normal(0.0, 1.0, 3)
        for a in (eta1, R.reshape(-1), v1, v2, accel):
            bad = rng.random(a.size) < nonfinite
            a[bad] = rng.choice([math.nan, math.inf, -math.inf], int(bad.sum()))
        if rng.random() < 0.3:
            t_eta1 += 0.01 * rng.integers(1, 4)
        out.append(((eta1, R, v1, v2), accel if rng.random() < 0.8 else None, t_eta1 if rng.random() < 0.9 else None))
    return out


@pytest.mark.filterwarnings("ignore:invalid value:RuntimeWarning")  # the reference's numpy on NaN and inf
@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_random_inputs_and_non_finite_entries(name):
    """Seeded random inputs: jumps, irregular fixes, accelerations given or not; then the same with non-finite
    entries (0.3 % of them: NaN, ±inf). The same entries are non-finite as the reference's, the others agree."""
    rng = np.random.default_rng(11)
    cfg = CONFIGS[name]
    assert _replay(cfg, 0.01, _random_inputs(rng, 400, 0.0)) <= TOL_REL
    stats = {}
    for seed in range(4):
        assert _replay(cfg, 0.01, _random_inputs(np.random.default_rng(100 + seed), 150, 0.003), stats=stats) <= TOL_REL
    assert stats["nonfinite"] > 20  # the comparison of non-finite outputs ran


def test_the_kalman_kernel_state_is_filterpys():
    """After a run the kernel's state vectors are the filterpy filters' (the layout is the one documented)."""
    cfg = CONFIGS["kalman-model"]
    rng = np.random.default_rng(5)
    ref, fast = StateFilter(cfg, 0.01), FastStateFilter(cfg, 0.01)
    _replay(cfg, 0.01, _random_inputs(rng, 200, 0.0), ref, fast)
    assert _rel_err(fast.state[FS_KT_X:FS_KT_X + 6], ref._kt.kf.x[:, 0]) <= TOL_REL
    assert _rel_err(fast.state[FS_KR_X:FS_KR_X + 6], ref._kr.kf.x[:, 0]) <= TOL_REL


def test_what_the_kernel_does_not_implement_is_refused():
    """A configuration the kernel cannot reproduce raises NotImplementedError (the caller falls back)."""
    assert all(unsupported(cfg) is None for cfg in CONFIGS.values())
    for bad in (dict(r_v1=0.0), dict(r_eta1=-1.0), dict(r_v2=math.inf), dict(q_v1=math.nan)):
        cfg = FilterConfig(**{**KALMAN, **bad})
        assert unsupported(cfg) is not None
        with pytest.raises(NotImplementedError):
            FastStateFilter(cfg, 0.01)

    @dataclasses.dataclass(frozen=True)
    class Extended(FilterConfig):
        outlier_gate: float = 3.0  # an option the kernel does not know

    with pytest.raises(NotImplementedError, match="outlier_gate"):
        FastStateFilter(Extended(), 0.01)


def test_the_drop_in_interface():
    """Lists as the reference takes them, a transposed R, the estimate's R a copy; the bias attribute; shapes."""
    cfg = CONFIGS["kalman-model"]
    ref, fast = StateFilter(cfg, 0.01), FastStateFilter(cfg, 0.01)
    R = np.asfortranarray(rot_zyx(0.1, -0.2, 0.3))
    for k in range(5):
        args = ([1.0, 2.0, 3.0 + 0.01 * k], R, (0.1, 0.0, 0.0), np.array([0, 0, 1]))  # lists, tuples, int arrays
        a, b = ref.step(*args, accel_ned=[0.0, 0.0, 0.1]), fast.step(*args, accel_ned=[0.0, 0.0, 0.1])
        for x, y in ((a.eta1, b.eta1), (a.R, b.R), (a.v1, b.v1), (a.v2, b.v2)):
            assert y.dtype == np.float64 and _rel_err(y, x) <= TOL_REL
        assert b.R is not R and b.R.flags.c_contiguous
    fast.accel_bias_body = [0.1, 0.2, 0.3]
    assert np.array_equal(fast.accel_bias_body, [0.1, 0.2, 0.3])
    state = fast.state.copy()
    for bad in ((np.zeros(4), R, np.zeros(3), np.zeros(3)), (np.zeros(3), np.eye(3), np.zeros(2), np.zeros(3))):
        with pytest.raises(ValueError):
            fast.step(*bad)
    assert np.array_equal(fast.state, state, equal_nan=True)  # a refused step changes nothing (NaN: no fix time)
