"""The cascaded PID's compiled step (autopilot/core/kernels/pid.py) against the reference
(:meth:`autopilot.core.pid.CascadedPID.step`, the definition), and the offline simulator's compiled engine with the
PID against the reference loop.

The kernel computes the reference's expressions in its order; the differences are numpy's 3 × 3 products (BLAS)
against loops in index order and libm's ``hypot`` against Python's: ulps per step. Measured (the bounds below state
their margins): on random inputs that reach every branch ≤ 4.5e-15 relative to each output's largest magnitude; on
the inputs the PID saw in 20 s closed loops ≤ 4.4e-14 (the rate integrators: what the kernels differ by per step,
summed); whole 10 s runs ≤ 1.9e-13 on every logged array, ≤ 7.6e-11 with the thrusters saturated in every period
(saturation switches amplify a last-bit difference, as for the NN laws in tests/test_fast_sim.py); 120 s of
bluerov-helix ≤ 5.2e-13 on the metrics.
"""
from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest

from auv.config import load_scenario, load_vehicle
from auv.frames import rot_zyx
from autopilot.core.kernels import pid as K
from autopilot.core.pid import CascadedPID, PIDConfig, sqrt_controller, wrench_authority
from autopilot.core.types import RefSample, StateEstimate
from autopilot.pipeline import model_of
from autopilot.sim.offline import simulate
from mixers.allocation import Allocator
from tests.test_fast_sim import _same_metrics, _worst

RTOL_RANDOM = 5e-14  # measured 4.5e-15 (i_rate; 11×)
RTOL_RECORDED = 5e-13  # measured 4.4e-14 (paper-mismatch, i_rate; 11×)
RTOL_TRACKING = 2e-12  # measured 1.9e-13 over 10 s (bluerov-helix at thrust scale 0.3, v2; 10×)
RTOL_SATURATED = 1e-9  # measured 7.6e-11 over 10 s (paper-helix at thrust scale 0.3, e1; 13×)
RTOL_LONG = 1e-11  # measured 5.2e-13 on the metrics of 120 s of bluerov-helix (19×)

FIELDS = (("e1", K.PD_E1, 3), ("e2", K.PD_E2, 3), ("e3", K.PD_E3, 3), ("rate_sp", K.PD_RATE_SP, 3),
          ("yaw_sp", K.PD_YAW_SP, 1), ("force_ned", K.PD_FORCE, 3), ("thrust_sign", K.PD_SIGMA, 1),
          ("i_vel", K.PD_IVEL, 3), ("i_rate", K.PD_IRATE, 3))
"""Every field of :class:`~autopilot.core.pid.PIDDiagnostics`: its offset in the kernel's diagnostics, its width."""


def _diag_rows(diag) -> dict[str, np.ndarray]:
    return {n: np.atleast_1d(np.asarray(getattr(diag, n), float)).copy() for n, _, _ in FIELDS}


def _compare(rows, P, S) -> tuple[dict[str, float], dict[str, np.ndarray]]:
    """Run the kernel from ``S`` over the recorded ``(est, ref, adapt, wrench, diag)`` rows; per output, the largest
    |kernel − reference| relative to the output's largest |reference| over the rows; and the reference's arrays."""
    w, d = np.zeros(5), np.zeros(K.PD_SIZE)
    got = {n: [] for n, _, _ in FIELDS}
    got["wrench"] = []
    for est, ref, adapt, _, _ in rows:
        K.pid_step(P, S, est.eta1, est.R, est.v1, est.v2, ref.eta_d, ref.deta_d, ref.ddeta_d, adapt, w, d)
        got["wrench"].append(w.copy())
        for n, o, m in FIELDS:
            got[n].append(d[o:o + m].copy())
    want = {n: np.array([r[4][n] for r in rows]) for n, _, _ in FIELDS}
    want["wrench"] = np.array([r[3] for r in rows])
    rel = {}
    for n, x in want.items():
        g = np.array(got[n])
        assert g.shape == x.shape, n
        rel[n] = float(np.max(np.abs(g - x)) / max(float(np.max(np.abs(x))), 1e-300))
    assert np.array_equal(np.array(got["thrust_sign"]), want["thrust_sign"])  # the nose's end: the same every step
    return rel, want


def test_the_diagnostics_layout_puts_the_errors_where_the_loop_reads_them():
    """The fused loop copies the PID's e1, e2, e3 (9 entries from PD_E1) onto the NN law's D_E1.. D_E3."""
    from autopilot.core.kernels.law import D_E1, D_E2, D_E3

    assert (K.PD_E1, K.PD_E2, K.PD_E3) == (D_E1, D_E2, D_E3) == (0, 3, 6)
    offs = sorted((o, m) for _, o, m in FIELDS)
    assert offs[0][0] == 0 and all(a + m == b for (a, m), (b, _) in zip(offs, offs[1:]))
    assert offs[-1][0] + offs[-1][1] == K.PD_SIZE


def test_the_scalar_kernels_are_the_references_bit_for_bit():
    """``sqrt_controller`` (both branches, a zero gain or acceleration) and ``wrap_pi`` (numba's float ``%``)."""
    from auv.frames import wrap_pi

    rng = np.random.default_rng(3)
    for _ in range(20000):
        e = float(rng.normal() * 10.0 ** rng.uniform(-4, 2))
        k = float(rng.choice([0.0, 0.25, 5.0, rng.uniform(0, 10)]))
        a = float(rng.choice([0.0, -1.0, 0.1, rng.uniform(0, 20)]))
        assert K.sqrt_controller(e, k, a) == sqrt_controller(e, k, a), (e, k, a)
        x = float(rng.normal() * 10.0 ** rng.uniform(-3, 2))
        assert K.wrap_pi(x) == wrap_pi(x), x
    for x in (-math.pi, math.pi, 0.0, 3 * math.pi, -3 * math.pi, 2 * math.pi):
        assert K.wrap_pi(x) == wrap_pi(x), x


def _authority(veh):
    a = Allocator(veh.thrusters)
    lower = np.array([-t.max_reverse_N for t in veh.thrusters])
    upper = np.array([t.max_forward_N for t in veh.thrusters])
    return wrench_authority(a.P, lower, upper, np.clip(a.P @ np.array([0.0, -veh.net_weight_N, 0, 0, 0]), lower, upper))


VARIANTS = [  # vehicle, authority from its thrusters, cfg changes
    ("paper", True, {}),
    ("paper", False, {"kd_rate": 0.05, "i_limit": 20.0}),  # the defaults' limits; a derivative; IMAX binding
    ("bluerov", True, {"min_steer_force_N": 5.0, "flip_hysteresis_rad": 0.0}),
    ("bluerov2", True, {"kd_rate": 0.02}),  # passive pitch (an inf authority on M: the default)
]


def test_the_kernel_computes_every_output_of_the_reference_on_random_inputs():
    """300 random periods per variant, drawn so that each branch is reached (asserted by count): the heading hold
    below F_b, a flip of the nose's end, the square-root and the linear parts of each position loop and of the
    speed bound, the gimbal lock of ``euler_from_rot``, the path's turn rate fed forward or not, periods with
    ``adapt`` False where the integrator is held. Every output, every period."""
    rng = np.random.default_rng(2024)
    hits = dict(hold=0, flip=0, sqrt_h=0, lin_h=0, bound_z=0, gimbal=0, r_ff=0, held=0, passive=0)
    worst = {}
    for vname, with_auth, over in VARIANTS:
        veh = load_vehicle(vname)
        pid = CascadedPID(model_of(veh), PIDConfig(**over), 0.01, lambda1=32.0, rho=(0.048, 0.0, 0.0))
        if with_auth:
            pid.set_authority(_authority(veh))
        P = K.pack_params(pid)
        S = K.pack_state(pid)
        hits["passive"] += int(np.sum(P[K.P_ACTIVE:K.P_ACTIVE + 3] == 0.0))
        rows = []
        for _ in range(300):
            mode = rng.choice(["any", "hold", "gimbal"], p=[0.7, 0.2, 0.1])
            pitch = rng.choice([-math.pi / 2, math.pi / 2]) if mode == "gimbal" else rng.uniform(-0.4, 0.4)
            R = rot_zyx(rng.uniform(-0.4, 0.4), pitch, rng.uniform(-math.pi, math.pi))
            est = StateEstimate(rng.normal(0, 3, 3), R, rng.normal(0, 0.5, 3), rng.normal(0, 0.3, 3))
            scale = 10.0 ** rng.uniform(-3, 2)
            if mode == "hold":  # on the reference, the acceleration cancelling the integrator: a small force
                ref = RefSample(est.eta1.copy(), R @ est.v1, -pid.i_vel + rng.normal(0, 1e-3, 3))
            else:
                ref = RefSample(est.eta1 + rng.normal(0, scale, 3), rng.normal(0, 0.5, 3) * rng.choice([0.0, 1.0]),
                                rng.normal(0, 0.3, 3))
            adapt = bool(rng.random() < 0.6)
            i_before = np.concatenate([pid.i_vel, pid.i_rate])
            sigma_before = pid._sigma
            wrench, diag = pid.step(est, ref, adapt)
            rows.append((est, ref, adapt, wrench.copy(), _diag_rows(diag)))
            f = diag.force_ned
            hits["hold"] += int(math.hypot(f[0], f[1]) <= pid._f_steer)
            hits["flip"] += int(pid._sigma != sigma_before)
            e_p = ref.eta_d - est.eta1
            eh = math.hypot(e_p[0], e_p[1])
            lin = pid._acc_use[0] / pid._kp[0] ** 2
            hits["sqrt_h"] += int(eh > lin)
            hits["lin_h"] += int(0.0 < eh <= lin)
            hits["bound_z"] += int(abs(sqrt_controller(e_p[2], pid._kp[2], pid._acc_use[2]))
                                   > pid.cfg.max_speed_correction_mps)
            hits["gimbal"] += int(mode == "gimbal")
            hits["r_ff"] += int(ref.deta_d[0] ** 2 + ref.deta_d[1] ** 2 > 1e-4)
            i_after = np.concatenate([pid.i_vel, pid.i_rate])
            hits["held"] += int(not adapt and np.any((i_after == i_before) & (i_before != 0.0)))
        rel, _ = _compare(rows, P, S.copy())
        for n, r in rel.items():
            worst[n] = max(worst.get(n, 0.0), r)
    assert min(hits.values()) > 0, hits
    assert max(worst.values()) <= RTOL_RANDOM, worst


def _record(scenario: str, duration_s: float, **options):
    """The PID's inputs and outputs in a reference closed loop (through the thrusters): its ``P``, ``S`` as the
    pipeline built it, and per period ``(est, ref, adapt, wrench, diag)``. The law's ``step`` is wrapped on the
    first period (a hook: the reference engine)."""
    box: dict = {}

    def hook(t, x, pipe):
        if "P" in box:
            return
        law = pipe.law
        box["P"], box["S"], box["rows"] = K.pack_params(law), K.pack_state(law), []
        step = law.step

        def recorded(est, ref, adapt=True, **kw):
            assert not kw, kw  # the pipeline gives the PID no wrench error
            wrench, diag = step(est, ref, adapt)
            copy = StateEstimate(est.eta1.copy(), est.R.copy(), est.v1.copy(), est.v2.copy())
            box["rows"].append((copy, RefSample(ref.eta_d.copy(), ref.deta_d.copy(), ref.ddeta_d.copy()), adapt,
                                wrench.copy(), _diag_rows(diag)))
            return wrench, diag

        law.step = recorded

    res = simulate(scenario, "pid", duration_s=duration_s, record=False, actuators="thrusters", hook=hook, **options)
    assert res.diverged_at_s is None
    return box


RECORDED = [  # scenario, options
    ("paper-helix", {}),
    ("paper-mismatch", {}),  # the plant 20 % heavier than the model, a weak thruster
    ("bluerov-helix", {}),  # T200 curves, the model-propagated velocity
    ("bluerov2-helix", {}),  # passive pitch
    ("bluerov-helix", {"thrust_scale": 0.3}),  # saturating: adapt False in 42 % of the periods
]


@pytest.mark.parametrize("scenario,options", RECORDED,
                         ids=[s + ("-" + "-".join(f"{k}{v}" for k, v in o.items()) if o else "") for s, o in RECORDED])
def test_the_kernel_computes_what_the_reference_computed_in_a_closed_loop(scenario, options):
    """20 s of the reference loop: the kernel, from the PID's state at the start, fed the estimates and references
    the reference PID saw, gives every output of every period (the integrators carry over)."""
    box = _record(scenario, 20.0, **options)
    rows = box["rows"]
    assert len(rows) == 2000
    assert sum(not r[2] for r in rows) > 0  # periods after a saturated one: the integrators may only shrink
    rel, want = _compare(rows, box["P"], box["S"].copy())
    assert max(rel.values()) <= RTOL_RECORDED, rel
    if options.get("thrust_scale"):
        assert sum(not r[2] for r in rows) > 0.2 * len(rows)
    if scenario == "bluerov2-helix":  # the passive pitch gets no rate set-point and no moment
        assert np.all(want["rate_sp"][:, 1] == 0.0) and np.all(want["wrench"][:, 3] == 0.0)


RUNS = [  # scenario, actuators, options, bound
    ("paper-helix", "thrusters", {}, RTOL_TRACKING),
    ("paper-mismatch", "thrusters", {}, RTOL_TRACKING),
    ("bluerov-helix", "thrusters", {}, RTOL_TRACKING),
    ("bluerov2-helix", "thrusters", {}, RTOL_TRACKING),  # passive pitch
    ("paper-helix-noise", "ideal", {}, RTOL_TRACKING),  # ideal actuators, sensor noise, Kalman
    ("bluerov-helix-delay", "thrusters", {}, RTOL_TRACKING),  # the predictor
    ("bluerov-helix", "thrusters", {"thrust_scale": 0.3}, RTOL_TRACKING),  # saturated in 14 % of the periods
    ("bluerov-helix", "thrusters", {"anti_windup": "none", "lag_compensation": False}, RTOL_TRACKING),
    ("paper-helix", "thrusters", {"thrust_scale": 0.3}, RTOL_SATURATED),  # saturated in every period
]


@pytest.mark.parametrize("scenario,actuators,options,bound", RUNS,
                         ids=[f"{c[0]}-{c[1]}{'-' + '-'.join(c[2]) if c[2] else ''}" for c in RUNS])
def test_the_fast_engine_flies_the_pid_as_the_reference_does(scenario, actuators, options, bound):
    """10 s, ``record=True``: every logged array (the NN fields f1_hat, f2_hat, norms are 0 in both), the
    divergence, ``weights_within_bounds`` and the summary's metrics."""
    ref = simulate(scenario, "pid", duration_s=10.0, record=True, actuators=actuators, engine="reference", **options)
    fast = simulate(scenario, "pid", duration_s=10.0, record=True, actuators=actuators, engine="fast", **options)
    assert ref.engine == "reference" and fast.engine == "fast"
    for name in ("f1_hat", "f2_hat", "norms"):
        assert not np.any(fast.arrays[name]) and not np.any(ref.arrays[name]), name
    worst, where = _worst(ref, fast)
    assert worst <= bound, f"{where}: {worst:.3g} relative (bound {bound:g})"
    assert fast.diverged_at_s == ref.diverged_at_s is None
    assert fast.weights_within_bounds is ref.weights_within_bounds is True
    _same_metrics(ref.summary(), fast.summary(), bound)


def test_a_longer_pid_run_agrees_on_the_metrics():
    """120 s of bluerov-helix through the thrusters (the campaign's PID case): the summary metrics."""
    ref = simulate("bluerov-helix", "pid", duration_s=120.0, record=False, actuators="thrusters", engine="reference")
    fast = simulate("bluerov-helix", "pid", duration_s=120.0, record=False, actuators="thrusters", engine="fast")
    assert ref.diverged_at_s is None and fast.diverged_at_s is None
    _same_metrics(ref.summary(), fast.summary(), RTOL_LONG)


def test_a_diverging_pid_run_diverges_at_the_same_period():
    """Ideal actuators and a rate gain of 400 /s (shipped: 20; ``kp_rate dt = 4``, beyond the sampled loop's
    bound of 1): both engines stop at the same period with the same rows logged (measured: 0.15 s)."""
    sc = load_scenario("bluerov-helix")
    sc = dataclasses.replace(sc, controller={**sc.controller, "pid": {**sc.controller.get("pid", {}), "kp_rate": 400.0}})
    with warnings.catch_warnings():  # the reference's numpy overflows on the runaway state
        warnings.simplefilter("ignore", RuntimeWarning)
        ref = simulate(sc, "pid", duration_s=2.0, record=True, engine="reference")
    fast = simulate(sc, "pid", duration_s=2.0, record=True, engine="fast")
    assert ref.diverged_at_s is not None and ref.diverged_at_s < 1.0
    assert fast.diverged_at_s == ref.diverged_at_s
    assert len(fast.arrays["t"]) == len(ref.arrays["t"])


def test_auto_runs_the_pid_on_the_fast_engine():
    assert simulate("paper-helix", "pid", duration_s=0.1, actuators="thrusters").engine == "fast"
