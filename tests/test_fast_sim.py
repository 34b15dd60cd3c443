"""The offline simulator's compiled engine (``simulate(..., engine="fast")``, autopilot/sim/fast.py and
fast_loop.py) against the reference loop (autopilot/sim/offline.py), the definition.

The kernels differ from the reference by summation order only (numpy's BLAS against loops in index order, and
libm against numpy for tanh/exp in the law), ~1e-13 relative per step (tests/test_fast_law.py,
test_fast_filter.py, test_fast_allocation.py; the plant is bit for bit, test_fast_plant.py). A closed loop grows
those differences at its own rate, so the bounds here are what was measured on 10 s runs, with a margin: the
tracking runs agreed to ≤ 7.2e-13 relative on every logged array (bound 1e-11, 14×); two runs that saturate the
thrusters all the time (thrust scale 0.3 with freeze anti-windup; no lag compensation, no anti-windup) to
≤ 7.2e-10 (bound 1e-8, 14×): saturation switches amplify a last-bit difference before the loop settles.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from auv.config import load_scenario, load_vehicle
from autopilot.sim.offline import simulate

RTOL_TRACKING = 1e-11  # measured ≤ 7.2e-13 over 10 s (module docstring)
RTOL_SATURATED = 1e-8  # measured ≤ 7.2e-10 over 10 s
RTOL_LONG = 1e-12  # 120 s of paper-helix through the thrusters: measured 5.2e-14 on the metrics (19×)


def _worst(a, b) -> tuple[float, str]:
    """Largest |fast − reference| relative to the array's largest |reference|, over every logged array."""
    assert set(a.arrays) == set(b.arrays)
    worst, where = 0.0, ""
    for k, x in a.arrays.items():
        x, y = np.asarray(x, float), np.asarray(b.arrays[k], float)
        assert x.shape == y.shape, k
        if x.size == 0:
            continue
        r = float(np.max(np.abs(x - y)) / max(float(np.max(np.abs(x))), 1e-300))
        if r > worst:
            worst, where = r, k
    return worst, where


CASES = [  # scenario, actuators, controller, options, bound
    ("paper-helix", "ideal", "mlnn", {}, RTOL_TRACKING),  # the paper's setting: TD-free filter, ideal actuators
    ("paper-helix", "thrusters", "slnn-s", {}, RTOL_TRACKING),  # mixer, six thrusters, lag compensation
    ("paper-helix-noise", "ideal", "mlnn", {}, RTOL_TRACKING),  # sensor noise (the pre-drawn stream), Kalman
    ("paper-mismatch", "thrusters", "mlnn", {}, RTOL_TRACKING),  # heavier plant, a weak thruster
    ("bluerov-helix", "thrusters", "slnn-l", {}, RTOL_TRACKING),  # T200 curves, realistic plant, model velocity
    ("bluerov-helix-delay", "thrusters", "mlnn", {}, RTOL_TRACKING),  # 50 ms command delay and the predictor
    ("paper-helix-delay", "ideal", "mlnn", {}, RTOL_TRACKING),  # the predictor with ideal actuators
    ("bluerov2-heavy-helix", "thrusters", "mlnn", {}, RTOL_TRACKING),  # eight thrusters, passive pitch
    ("paper-far-1", "thrusters", "mlnn", {}, RTOL_TRACKING),  # a far start: the approach blend
    ("paper-helix", "thrusters", "mlnn", {"anti_windup": "freeze", "thrust_scale": 0.3}, RTOL_SATURATED),
    ("bluerov-helix", "thrusters", "mlnn", {"anti_windup": "none", "lag_compensation": False}, RTOL_SATURATED),
]


@pytest.mark.parametrize("scenario,actuators,controller,options,bound", CASES,
                         ids=[f"{c[0]}-{c[1]}-{c[2]}{'-' + '-'.join(c[3]) if c[3] else ''}" for c in CASES])
def test_fast_engine_logs_what_the_reference_logs(scenario, actuators, controller, options, bound):
    ref = simulate(scenario, controller, duration_s=10.0, record=True, actuators=actuators, engine="reference",
                   **options)
    fast = simulate(scenario, controller, duration_s=10.0, record=True, actuators=actuators, engine="fast",
                    **options)
    assert ref.engine == "reference" and fast.engine == "fast"
    worst, where = _worst(ref, fast)
    assert worst <= bound, f"{where}: {worst:.3g} relative (bound {bound:g})"
    assert fast.diverged_at_s == ref.diverged_at_s and fast.weights_within_bounds == ref.weights_within_bounds
    _same_metrics(ref.summary(), fast.summary(), bound)


def _same_metrics(a: dict, b: dict, rtol: float) -> None:
    """The summary's tracking figures (the true error over the last half, UB and RMSE of ‖e1‖, ‖e2‖, ‖e3‖, the
    largest thrust and moment) within ``rtol``."""
    pairs = [("max_pos_err_last_half_m", a["max_pos_err_last_half_m"], b["max_pos_err_last_half_m"])]
    for table, n in (("ub", 3), ("rmse", 3), ("max_abs_T_N", 2), ("max_abs_tau_Nm", 3)):  # ub, rmse: ‖e1‖, ‖e2‖, ‖e3‖
        assert len(a[table]) == len(b[table]) == n
        pairs += [(f"{table}[{i}]", x, y) for i, (x, y) in enumerate(zip(a[table], b[table]))]
    for name, x, y in pairs:
        assert math.isclose(y, x, rel_tol=rtol, abs_tol=1e-15), (name, x, y)


def test_a_diverging_run_diverges_at_the_same_period():
    """Ideal actuators and a rate gain of 10^5 (shipped: 10): the state runs away within a second; both engines
    stop at the same period, with the same rows logged."""
    import dataclasses

    sc = load_scenario("bluerov-helix")
    sc = dataclasses.replace(sc, controller={"all": {**sc.controller.get("all", {}), "lambda3": 1e5}})
    ref = simulate(sc, "mlnn", duration_s=2.0, record=True, engine="reference")
    fast = simulate(sc, "mlnn", duration_s=2.0, record=True, engine="fast")
    assert ref.diverged_at_s is not None and ref.diverged_at_s < 1.0
    assert fast.diverged_at_s == ref.diverged_at_s
    assert len(fast.arrays["t"]) == len(ref.arrays["t"])


def test_longer_run_agrees_on_the_metrics():
    """120 s of paper-helix through the thrusters: the summary metrics agree to the tracking bound."""
    ref = simulate("paper-helix", "mlnn", duration_s=120.0, record=False, actuators="thrusters", engine="reference")
    fast = simulate("paper-helix", "mlnn", duration_s=120.0, record=False, actuators="thrusters", engine="fast")
    _same_metrics(ref.summary(), fast.summary(), RTOL_LONG)


def test_what_the_fast_engine_does_not_cover():
    """A guidance object or hook is the reference's: ``fast`` says why, ``auto`` runs the reference. (Every named
    controller is compiled: the PID in tests/test_fast_pid.py.)"""
    with pytest.raises(ValueError, match="hook"):
        simulate("paper-helix", "mlnn", duration_s=0.1, engine="fast", hook=lambda t, x, p: None)
    hooked = simulate("paper-helix", "pid", duration_s=0.1, engine="auto", hook=lambda t, x, p: None)
    assert hooked.engine == "reference"
    assert simulate("paper-helix", "mlnn", duration_s=0.1, engine="auto").engine == "fast"
    with pytest.raises(ValueError, match="engine must be"):
        simulate("paper-helix", "mlnn", duration_s=0.1, engine="numba")


def test_the_loops_saturation_tolerance_is_the_pipelines():
    from autopilot.pipeline import SATURATION_TOL
    from autopilot.sim.fast_loop import SATURATION_TOL as LOOP_TOL

    assert LOOP_TOL == SATURATION_TOL


def test_predictor_kernel_predicts_what_the_reference_predicts():
    """The delay predictor's kernel against ``StatePredictor.predict`` on random states and command queues, whole
    and fractional delays (measured ≤ 3e-15 relative; bound 1e-12)."""
    from auv.frames import rot_zyx
    from autopilot.core.kernels.predictor import predict, predictor_arrays, predictor_push
    from autopilot.core.predictor import StatePredictor
    from autopilot.core.types import StateEstimate
    from autopilot.pipeline import model_of

    model = model_of(load_vehicle("bluerov"))
    rng = np.random.default_rng(11)
    for delay in (0.01, 0.03, 0.045, 0.0725):
        pred = StatePredictor.for_delay(model, 0.01, delay)
        rb, steps, queue, head = predictor_arrays(pred)
        for _ in range(40):
            full, tail = rng.normal(0, 20, 5), rng.normal(0, 20, 5)
            pred.push(full, tail)
            predictor_push(queue, head, full, tail)
            R = rot_zyx(*rng.uniform(-0.5, 0.5, 3))
            est = StateEstimate(eta1=rng.normal(0, 10, 3), R=R, v1=rng.normal(0, 0.5, 3), v2=rng.normal(0, 0.3, 3))
            want = pred.predict(est)
            outs = [np.zeros(3), np.zeros((3, 3)), np.zeros(3), np.zeros(3)]
            ok = predict(rb, steps, queue, head, pred.partial_s > 0.0, est.eta1, est.R, est.v1, est.v2, np.zeros(13),
                         np.zeros(6), np.zeros(6), np.zeros((5, 13)), np.zeros(4), *outs)
            assert ok
            for got, ref in zip(outs, (want.eta1, want.R, want.v1, want.v2)):
                assert np.max(np.abs(got - ref)) <= 1e-12 * max(1.0, float(np.max(np.abs(ref)))), delay


def test_quaternion_kernels_are_the_frames_functions():
    from auv.frames import quat_from_rot, rot_from_quat, rot_zyx
    from autopilot.core.kernels import predictor as K

    rng = np.random.default_rng(5)
    q, R = np.zeros(4), np.zeros((3, 3))
    for _ in range(500):  # every branch of the trace test: large rotations included
        Rr = rot_zyx(*rng.uniform(-math.pi, math.pi, 3))
        K.quat_from_rot(Rr, q)
        assert np.max(np.abs(q - quat_from_rot(Rr))) <= 4e-16 * 4
        qq = rng.normal(size=4)
        assert K.rot_from_quat(qq, R)
        assert np.max(np.abs(R - rot_from_quat(qq))) <= 4e-16 * 4
    assert not K.rot_from_quat(np.zeros(4), R)


def test_the_pipelines_cross_product_is_numpys_bit_for_bit():
    """``autopilot.pipeline._cross`` (the model-propagated velocity's, on floats) against ``np.cross``: equal to the
    last bit over magnitudes 1e-5..1e5 (the reference runs and their replays depend on it)."""
    from autopilot.pipeline import _cross

    rng = np.random.default_rng(0)
    for _ in range(20000):
        a = rng.normal(size=3) * 10.0 ** rng.uniform(-5, 5)
        b = rng.normal(size=3) * 10.0 ** rng.uniform(-5, 5)
        assert np.array_equal(np.cross(a, b), _cross(a, b))


def test_a_pipeline_on_the_compiled_parts_commands_what_the_reference_commands():
    """``ControlPipeline(engine="fast")`` (the live loop's option: law, filter and allocation compiled) against the
    reference pipeline on the same measurements from a bluerov-helix run: thrust within 1e-10 N (measured
    6.3e-12 N over 10 s), the same saturation flags; a re-engage rebuilds the compiled filter."""
    from auv.config import load_scenario, load_vehicle
    from autopilot.pipeline import ControlPipeline
    from hil_plant.physics.build import initial_state
    from hil_plant.physics.dynamics import unpack

    sc = load_scenario("bluerov-helix")
    veh = load_vehicle(sc.vehicle)
    a = simulate(sc, "mlnn", duration_s=10.0, record=True, actuators="thrusters").arrays
    pipes = [ControlPipeline(veh, sc, "mlnn", 0.01, actuators="thrusters", engine=e) for e in ("reference", "fast")]
    assert pipes[1].compiled == ["law", "filter", "allocation"] and pipes[1].law.name == "mlnn"
    _, R0, _, _ = unpack(initial_state(sc, pipes[0].ref))
    for k in range(len(a["t"])):
        if k == 500:
            for p in pipes:
                p.reengage()
            assert type(pipes[1].filter).__name__ == "FastStateFilter"
        outs = [p.step(float(a["t"][k]), a["eta1_meas"][k], R0, a["v1_meas"][k], a["v2_meas"][k]) for p in pipes]
        assert np.max(np.abs(outs[0].thrust_N - outs[1].thrust_N)) <= 1e-10, k
        assert np.array_equal(outs[0].saturated, outs[1].saturated), k


def test_a_demo_on_the_compiled_pipeline_records_it_and_replays_bit_for_bit(tmp_path):
    """``autopilot demo --engine fast``: config.json says so, and replay (which builds the pipeline from it) gives
    the same commands bit for bit; the run tracks as the reference demo does (the same metric to 1e-9)."""
    import json

    from autopilot.replay.run import replay_run
    from autopilot.sim.demo import Demo, DemoOptions

    s = {}
    for engine in ("reference", "fast"):
        d = tmp_path / engine
        s[engine] = Demo(DemoOptions(scenario="paper-helix", duration_s=5.0, run_dir=str(d), engine=engine)).run()
        assert json.loads((d / "config.json").read_text())["pipeline"]["engine"] == engine
    r = replay_run(tmp_path / "fast").result
    assert r["first_divergence"] is None and r["identical"] == r["compared"] >= 490, r
    a, b = s["reference"]["max_pos_err_last_half_m"], s["fast"]["max_pos_err_last_half_m"]
    assert math.isclose(a, b, rel_tol=1e-9), (a, b)
