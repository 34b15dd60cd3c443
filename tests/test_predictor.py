"""Delay compensation: the state predictor (autopilot/core/predictor.py) and its hook in the pipeline."""
import dataclasses

import numpy as np
import pytest

from auv.config.validate import ConfigError
from auv.config import load_scenario, load_vehicle
from autopilot.core.predictor import StatePredictor
from autopilot.core.types import StateEstimate
from auv.frames import rot_zyx
from autopilot.sim.offline import simulate
from autopilot.pipeline import ControlPipeline, model_of
from hil_plant.physics.build import plant_params_of
from hil_plant.physics.dynamics import make_state, rk4_step, unpack

VEH = load_vehicle("paper")
DT = 0.01


def _est(x: np.ndarray) -> StateEstimate:
    eta1, R, v1, v2 = unpack(x)
    return StateEstimate(eta1=eta1.copy(), R=R, v1=v1.copy(), v2=v2.copy())


def _x0() -> np.ndarray:
    return make_state([3.0, -2.0, 5.0], rot_zyx(0.1, -0.05, 1.2), [0.4, -0.05, 0.03], [0.05, -0.08, 0.3])


def test_zero_delay_is_the_identity():
    p = StatePredictor(model_of(VEH), DT, 0)
    est = _est(_x0())
    p.push(np.array([100.0, -400.0, 1.0, 2.0, 3.0]))
    assert p.predict(est) is est
    assert len(p.queue) == 0


def test_fifo_keeps_the_last_n_wrenches():
    p = StatePredictor(model_of(VEH), DT, 3)
    z = (0.0,) * 5
    assert list(p.queue) == [(z, z)] * 3  # (mean over a period, mean over its tail) per command in flight
    for k in range(5):
        p.push(np.full(5, float(k)), np.full(5, 10.0 + k))
    assert [full[0] for full, _ in p.queue] == [2.0, 3.0, 4.0]  # oldest (applied next) first
    assert [tail[0] for _, tail in p.queue] == [12.0, 13.0, 14.0]
    p.push(np.full(5, 7.0))  # no tail given: the same wrench all period
    assert p.queue[-1][0] == p.queue[-1][1] == (7.0,) * 5
    p.reset(np.arange(5.0))
    assert list(p.queue) == [(tuple(np.arange(5.0)),) * 2] * 3
    with pytest.raises(ValueError):
        p.push(np.zeros(6))


@pytest.mark.parametrize("n", [1, 5, 10])
def test_exact_model_predicts_the_plant_n_steps_ahead(n):
    """Paper plant without disturbances = the law's nominal model: the prediction is the plant's future state."""
    pp = plant_params_of(VEH, "paper")
    x = _x0()
    rng = np.random.default_rng(3)
    p = StatePredictor(model_of(VEH), DT, n)
    wrenches = [np.array([50.0, -481.0, 0.0, 0.0, 0.0]) + rng.normal(0.0, [40.0, 40.0, 5.0, 5.0, 5.0])
                for _ in range(n)]
    for w in wrenches:
        p.push(w)
    pred = p.predict(_est(x))
    for w in wrenches:
        x = rk4_step(x, np.array([w[0], 0.0, w[1], w[2], w[3], w[4]]), 0.0, DT, pp, None)
    true = _est(x)
    start = _est(_x0())
    for a, b, c in ((pred.eta1, true.eta1, start.eta1), (pred.v1, true.v1, start.v1), (pred.v2, true.v2, start.v2),
                    (pred.R, true.R, start.R)):
        np.testing.assert_allclose(a, b, rtol=0.0, atol=1e-9)
        assert np.max(np.abs(c - b)) > 1e-3  # the state did move: the check is not the identity's
    np.testing.assert_allclose(pred.R @ pred.R.T, np.eye(3), atol=1e-12)


@pytest.mark.parametrize("n", [1, 10, 30])
def test_nominal_model_equal_to_the_plant_predicts_it_to_the_last_bit(n):
    """The predictor runs the plant's equations (auv/rigid_body.py) with the law's parameters: when those are
    the plant's (paper profile, no disturbances) and both start from the same quaternion (the predictor sees
    R, and R → q does not return the plant's q to the bit), the prediction is the plant's state exactly."""
    pp = plant_params_of(VEH, "paper")
    est = _est(_x0())
    x = make_state(est.eta1, est.R, est.v1, est.v2)  # q = quat_from_rot(R), as the predictor takes it
    rng = np.random.default_rng(4)
    p = StatePredictor(model_of(VEH), DT, n)
    wrenches = [np.array([50.0, -481.0, 0.0, 0.0, 0.0]) + rng.normal(0.0, [40.0, 40.0, 5.0, 5.0, 5.0])
                for _ in range(n)]
    for w in wrenches:
        p.push(w)
    pred = p.predict(est)
    for w in wrenches:
        x = rk4_step(x, np.array([w[0], 0.0, w[1], w[2], w[3], w[4]]), 0.0, DT, pp, None)
    true = _est(x)
    for a, b in ((pred.eta1, true.eta1), (pred.R, true.R), (pred.v1, true.v1), (pred.v2, true.v2)):
        np.testing.assert_array_equal(a, b)
    assert np.max(np.abs(true.v2 - est.v2)) > 1e-3  # the state did move


def test_a_command_acts_once_it_reaches_the_front_of_the_queue():
    """Pushed at period k, a command acts over [k + n, k + n + 1]: in the last period of the next prediction."""
    trim = np.array([0.0, -VEH.net_weight_N, 0.0, 0.0, 0.0])
    kick = np.array([200.0, -VEH.net_weight_N, 0.0, 0.0, 10.0])
    est = _est(make_state([0.0, 0.0, 0.0], np.eye(3), [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]))
    p = StatePredictor(model_of(VEH), DT, 4)
    p.reset(trim)
    hover = p.predict(est)
    np.testing.assert_allclose(np.concatenate((hover.eta1, hover.v1, hover.v2)), 0.0, atol=1e-12)
    p.push(kick)  # queue: trim, trim, trim, kick
    one = p.predict(est)
    assert one.v1[0] == pytest.approx(200.0 / VEH.M[0] * DT, rel=1e-9)
    assert one.v2[2] == pytest.approx(10.0 / VEH.I[2] * DT, rel=1e-9)
    assert one.eta1[0] == pytest.approx(0.5 * 200.0 / VEH.M[0] * DT**2, rel=1e-6)
    for _ in range(3):
        p.push(trim)  # queue: kick, trim, trim, trim
    early = p.predict(est)
    assert early.v1[0] == pytest.approx(200.0 / VEH.M[0] * DT, rel=1e-6)  # same Δv, reached earlier
    assert early.eta1[0] > 6.0 * one.eta1[0]  # coasting for three more periods
    p.push(trim)
    np.testing.assert_allclose(p.predict(est).v1, 0.0, atol=1e-12)  # applied already: out of the horizon


def _scenario_with(tmp_path, controller_lines: str):
    text = (
        '[scenario]\nname = "t"\nvehicle = "paper"\nduration_s = 1.0\n'
        '[plant]\ncommand_delay_s = 0.05\n'
        f"[controller]\n{controller_lines}\n"
    )
    f = tmp_path / "s.toml"
    f.write_text(text)
    return load_scenario(str(f))


def test_config_reads_and_validates_delay_compensation(tmp_path):
    sc = _scenario_with(tmp_path, "delay_compensation_s = 0.05\n[controller.all]\nlambda3 = 500.0")
    assert sc.delay_compensation_s == 0.05
    assert sc.controller == {"all": {"lambda3": 500.0}}
    assert load_scenario("paper-helix").delay_compensation_s == 0.0
    with pytest.raises(ConfigError, match="delay_compensation_s"):
        _scenario_with(tmp_path, "delay_compensation_s = -0.01")
    with pytest.raises(ConfigError, match="delay_compensation_s"):
        _scenario_with(tmp_path, "delay_compensation_s = 3.0")
    with pytest.raises(ConfigError, match="delay_compensaton_s"):
        _scenario_with(tmp_path, "delay_compensaton_s = 0.05")  # typo: rejected, not ignored


def test_pipeline_predictor_only_when_asked():
    sc = load_scenario("paper-helix")
    assert ControlPipeline(VEH, sc, "mlnn", DT, actuators="thrusters").predictor is None
    part = ControlPipeline(VEH, sc.with_delay_compensation(0.004), "mlnn", DT, actuators="thrusters")
    assert part.predictor.n == 1 and part.predictor.partial_s == pytest.approx(0.004)  # 4 ms: less than a period
    assert part._lead == pytest.approx(0.004)
    on = ControlPipeline(VEH, sc.with_delay_compensation(0.05), "mlnn", DT, actuators="thrusters")
    assert on.predictor is not None and on.predictor.n == 5
    f0 = np.linalg.pinv(on.allocator.B) @ np.array([0.0, -VEH.net_weight_N, 0.0, 0.0, 0.0])
    on.set_thrust_state(f0)
    np.testing.assert_allclose(on.predictor.queue[0][0], [0.0, -VEH.net_weight_N, 0.0, 0.0, 0.0], atol=1e-9)


def test_compensation_holds_a_delay_that_diverges_without_it():
    """paper-helix (paper gains) with a 20 ms command delay: diverges within 10 s, stays on the path with the predictor."""
    sc = dataclasses.replace(load_scenario("paper-helix").with_paper_law(), plant_command_delay_s=0.02)
    raw = simulate(sc.with_delay_compensation(0.0), actuators="thrusters", duration_s=10.0, record=False).summary()
    assert raw["diverged_at_s"] is not None and raw["diverged_at_s"] < 10.0
    comp = simulate(sc.with_delay_compensation(0.02), actuators="thrusters", duration_s=10.0,
                    record=False).summary()
    assert comp["diverged_at_s"] is None
    assert comp["max_pos_err_last_half_m"] < 0.1
    assert comp["thruster_saturation_fraction"] < 0.05


def test_fractional_delay_is_a_partial_step_with_the_older_command():
    """d = 2.5 periods: over the first half period the command sent three periods ago still acts."""
    model = model_of(VEH)
    p = StatePredictor.for_delay(model, DT, 0.025)
    assert p.n == 3 and p.partial_s == pytest.approx(0.005) and p.delay_s == pytest.approx(0.025)
    w_old, w1, w2 = (np.array([40.0, -10.0, 1.0, -2.0, 5.0]), np.array([-30.0, 20.0, -1.0, 3.0, -4.0]),
                     np.array([10.0, 5.0, 2.0, 1.0, 2.0]))
    for w in (w_old, w1, w2):
        p.push(w)
    est = _est(_x0())
    got = p.predict(est)
    # the same as: half a period with w_old, then a whole one with w1, then one with w2
    whole = StatePredictor(model, DT, 2)
    for w in (w1, w2):
        whole.push(w)
    half_step = StatePredictor(model, 0.005, 1)  # one RK4 step of 5 ms
    half_step.push(w_old)
    mid = half_step.predict(est)
    ref = whole.predict(mid)
    assert np.allclose(got.eta1, ref.eta1, atol=1e-12) and np.allclose(got.v2, ref.v2, atol=1e-12)
    assert np.allclose(got.R, ref.R, atol=1e-12)
    assert StatePredictor.for_delay(model, DT, 0.05).n == 5 and StatePredictor.for_delay(model, DT, 0.05).partial_s == 0
