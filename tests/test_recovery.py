"""Recovery that starts clean: after a FAILSAFE the loop re-engages from the current pose and velocity.

A closed loop in one process (the pipeline against the HIL plant's physics, bluerov-helix with its
thrusters, disturbances and noise): 20 s on the path, then a dropout (neutral thrust, the law not
stepped: what the runner does in FAILSAFE) while the vehicle drifts, then the loop resumes. The oracle
is the plant's true position against the path, independent of the law's own errors.

Measured (this harness, `python -m pytest tests/test_recovery.py`), 20 s after the resume:

=========  =============================  ================================
dropout    resumed as before (stale)      re-engaged (:meth:`reengage`)
=========  =============================  ================================
0.05 s     saturated 0.35 %, 0.065 m      0.7 %, 0.065 m
1 s        7 %, 0.066 m                   2 %, 0.065 m (converged in 2.6 s)
3 s        99.95 %, 1.19 m (never back)   6.4 %, 0.065 m (converged in 2.7 s)
10 s       100 %, 1.16 m                  0.8 %, 0.065 m (converged in 7.2 s)
=========  =============================  ================================
"""
import numpy as np
import pytest

from auv.config import load_scenario, load_vehicle
from autopilot.guidance.approach import ApproachBlend
from autopilot.pipeline import ControlPipeline
from hil_plant.physics.build import build_plant
from hil_plant.physics.dynamics import rk4_step
from hil_plant.physics.sensors import measure


def fly_with_dropout(reengage: bool, drop_s: float, drop_at_s: float = 20.0, after_s: float = 15.0):
    """Saturated flags and true position errors (m) after the resume, and the pipeline."""
    sc = load_scenario("bluerov-helix")
    veh = load_vehicle(sc.vehicle)
    dt = 1.0 / sc.rate_hz
    pipe = ControlPipeline(veh, sc, "mlnn", dt, actuators="thrusters")
    plant = build_plant(sc, veh, sc.rate_hz, thrusters=True)
    pp, bank, dist, noise, rng, x = plant.params, plant.bank, plant.dist, plant.noise, plant.rng, plant.x
    pipe.set_thrust_state(bank.thrust_N)
    hdt = dt / sc.plant_substeps
    zero = np.zeros(len(bank.thrusters))
    resume_k = round((drop_at_s + drop_s) * sc.rate_hz)
    sat, err = [], []
    for k in range(round((drop_at_s + drop_s + after_s) * sc.rate_hz)):
        t = k * dt
        if round(drop_at_s * sc.rate_hz) <= k < resume_k:  # FAILSAFE: neutral, the law not stepped
            bank.set_thrust(zero)
        else:
            if k == resume_k:  # what the runner does on FAILSAFE → ACTIVE
                if reengage:
                    pipe.reengage()
                pipe.set_thrust_state(zero)
            m = measure(x, noise, rng)
            out = pipe.step(t, m.eta1, m.R, m.v1, m.v2)
            assert out.fault is None
            bank.set_thrust(out.thrust_N)
            if k >= resume_k:
                sat.append(bool(out.saturated.any()))
        for j in range(sc.plant_substeps):
            x = rk4_step(x, bank.step(hdt), t + j * hdt, hdt, pp, dist)
        if k >= resume_k:
            err.append(float(np.linalg.norm(x[0:3] - pipe.path(t)[0])))
    return np.array(sat), np.array(err), pipe


def test_a_3_s_dropout_recovers_only_with_the_clean_re_engage():
    """Measured: stale resume saturated 99.95 % and stayed 1.19 m off; re-engaged 6.4 %, back on the
    path (< 0.2 m) 2.7 s after the resume, 0.065 m (the law's floor) at the end. Bounds: the stale
    resume saturated more than half the time (it must fail for the test to mean anything), the
    re-engage saturated for at most 3 s in all (measured 1.3 s in 20 s) and ends within 0.1 m."""
    sat_old, err_old, _ = fly_with_dropout(False, 3.0)
    assert sat_old.mean() > 0.5 and err_old[-500:].max() > 0.5
    sat, err, pipe = fly_with_dropout(True, 3.0)
    dt = pipe.dt
    assert sat.sum() * dt <= 3.0, sat.sum() * dt
    assert err[-500:].max() < 0.1, err[-500:].max()
    assert np.nonzero(err > 0.2)[0].max() * dt < 6.0  # back on the path within 6 s (measured 2.7 s)
    assert pipe.reengagements == 1 and pipe.law.weights_within_bounds()


def test_a_short_dropout_costs_little():
    """A 50 ms dropout (the issue's FAILSAFEs: inputs stale for a period and a half): measured 0.7 %
    saturated after the re-engage against 0.35 % resuming stale; both end at the floor."""
    sat, err, _ = fly_with_dropout(True, 0.05, after_s=10.0)
    assert sat.mean() < 0.05 and err.max() < 0.2 and err[-300:].max() < 0.1


def test_reengage_resets_the_state_and_keeps_the_weights():
    sc = load_scenario("bluerov-helix")
    pipe = ControlPipeline(load_vehicle(sc.vehicle), sc, "mlnn", 0.01, actuators="thrusters")
    eta, deta, _ = pipe.path(0.0)
    R = np.eye(3)
    for k in range(50):
        pipe.step(k * 0.01, eta + deta * k * 0.01 + 0.01, R, np.array([0.2, 0.0, 0.0]), np.zeros(3))
    W = pipe.law.nn1.W.copy()
    old_filter = pipe.filter
    pipe.reengage()
    assert pipe.filter is not old_filter and not pipe._sent
    assert np.array_equal(pipe.law.xi2, np.zeros(3)) and np.array_equal(pipe.law.nn1.W, W)
    here = np.array([1.0, 2.0, 3.0])
    v = np.array([0.1, -0.2, 0.05])
    out = pipe.step(1.0, here, R, v, np.zeros(3))
    assert isinstance(pipe.ref, ApproachBlend)  # re-engaged through the blend, from where the vehicle is
    ref, dref, _ = pipe.ref(1.0)
    assert np.allclose(ref, here) and np.allclose(dref, v)  # ... with its velocity
    assert out.fault is None


@pytest.mark.parametrize("v0", [(0.0, 0.0, 0.0), (0.2, -0.1, 0.05)])
def test_the_moving_blend_starts_with_the_state_and_ends_on_the_path(v0):
    """Independent oracle: finite differences of the blend's position give its velocity and acceleration."""
    sc = load_scenario("bluerov-helix")
    pipe = ControlPipeline(load_vehicle(sc.vehicle), sc, "mlnn", 0.01)
    base = pipe.path
    b = ApproachBlend.engage_moving(base, 5.0, (3.0, -2.0, 1.0), v0, 0.35, 0.1)
    r, dr, ddr = b(5.0)
    assert np.allclose(r, (3.0, -2.0, 1.0)) and np.allclose(dr, v0)
    h = 1e-4
    for t in np.linspace(5.0, 5.0 + b.duration_s, 7)[1:-1]:
        p0, d0, a0 = b(t)
        pm, pp_ = b(t - h)[0], b(t + h)[0]
        assert np.allclose((pp_ - pm) / (2 * h), d0, atol=1e-6)
        assert np.allclose((b(t + h)[1] - b(t - h)[1]) / (2 * h), a0, atol=1e-5)
    end = 5.0 + b.duration_s + 0.5
    assert all(np.allclose(u, w) for u, w in zip(b(end), base(end)))
