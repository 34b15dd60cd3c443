"""Closed loop through the mixer and the plant's thrusters (limits, lag, dead band)."""
import numpy as np
import pytest

from autopilot.sim.offline import simulate


def test_paper_helix_through_thrusters_within_10_percent_of_ideal_actuators():
    ideal = simulate("paper-helix", "mlnn", duration_s=60.0, record=False, actuators="ideal").summary()
    thr = simulate("paper-helix", "mlnn", duration_s=60.0, record=False, actuators="thrusters").summary()
    assert thr["diverged_at_s"] is None
    for key in ("ub", "rmse"):
        np.testing.assert_allclose(thr[key], ideal[key], rtol=0.10)
    # Limits enforced: no thruster beyond ±250 N; saturation is rare on this scenario.
    assert max(thr["max_abs_thrust_N"]) <= 250.0 + 1e-9
    assert thr["thruster_saturation_fraction"] < 0.01


def test_far_start_1_converges_with_limits_enforced():
    s = simulate("paper-far-1", "mlnn", duration_s=400.0, record=False, actuators="thrusters").summary()
    assert s["diverged_at_s"] is None and s["converged"]
    assert s["time_to_converge_s"] < 300.0
    assert s["weights_within_bounds"]
    assert max(s["max_abs_thrust_N"]) <= 250.0 + 1e-9


@pytest.mark.slow
@pytest.mark.parametrize("sc", ["paper-far-2", "paper-far-3"])
def test_far_starts_2_3_converge(sc):
    s = simulate(sc, "mlnn", record=False, actuators="thrusters").summary()
    assert s["diverged_at_s"] is None and s["converged"] and s["time_to_converge_s"] < 600.0
    assert s["max_pos_err_last_half_m"] < 0.2 and s["weights_within_bounds"]


def test_mismatch_plant_still_converges():
    """Plant 20 % heavier and a heave thruster 30 % weak: the NNs absorb it."""
    s = simulate("paper-mismatch", "mlnn", duration_s=60.0, record=False, actuators="thrusters").summary()
    assert s["diverged_at_s"] is None
    assert s["max_pos_err_last_half_m"] < 0.15


@pytest.mark.slow
def test_lag_compensation_is_what_makes_it_fly():
    """Without the lag inverse the paper's fast rate loop rings up through 50 ms thruster lag.

    Measured: with it, 600 s at the ideal-actuator numbers; without it, divergence at 385 s.
    """
    from auv.config import load_scenario, load_vehicle
    from hil_plant.physics.build import initial_state, plant_params_of
    from autopilot.pipeline import ControlPipeline
    from hil_plant.physics.dynamics import rk4_step
    from hil_plant.physics.disturbances import Table2Disturbance
    from hil_plant.physics.sensors import NoiseModel, measure
    from hil_plant.physics.thrusters import ThrusterBank

    sc, veh = load_scenario("paper-helix"), load_vehicle("paper")

    def run(lag_comp):
        pipe = ControlPipeline(veh, sc, "mlnn", 0.01, lag_compensation=lag_comp)
        x = initial_state(sc, pipe.ref)
        bank, pp = ThrusterBank(veh.thrusters), plant_params_of(veh, "paper")
        f0 = bank.trim(np.array([0, 0, -pp.net_weight_N, 0, 0, 0]))
        pipe.set_thrust_state(f0)
        rng, d, worst = np.random.default_rng(0), Table2Disturbance(), 0.0
        for k in range(60000):
            try:
                m = measure(x, NoiseModel(), rng)
            except ValueError:  # a zero quaternion: the state ran away
                return np.inf
            out = pipe.step(k * 0.01, m.eta1, m.R, m.v1, m.v2)
            if out.fault:
                return np.inf
            worst = max(worst, float(np.linalg.norm(x[0:3] - out.ref.eta_d)))
            bank.set_thrust(out.thrust_N)
            w = bank.step(0.01)
            try:
                x = rk4_step(x, w, k * 0.01, 0.01, pp, d)
            except (ValueError, ZeroDivisionError, OverflowError, FloatingPointError):
                return np.inf  # the state ran away far enough to break the integrator (a zero quaternion)
        return worst

    assert run(True) < 0.2
    assert run(False) > 10.0


def test_bluerov_helix_tracks_with_t200_limits_and_noise():
    """A BlueROV-sized vehicle with T200s at 16 V, sensor noise and a damped plant: within 0.25 m."""
    s = simulate("bluerov-helix", "mlnn", duration_s=60.0, record=False, actuators="thrusters").summary()
    assert s["diverged_at_s"] is None
    assert s["max_pos_err_last_half_m"] < 0.25
    assert max(s["max_abs_thrust_N"]) <= 51.44 + 1e-9  # the T200's forward limit at 16 V


def test_command_delay_is_applied():
    """The offline plant applies thruster commands `command_delay_s` late (whole periods)."""
    import dataclasses

    from auv.config import load_scenario

    sc = load_scenario("paper-helix")
    a = simulate(sc, "mlnn", duration_s=2.0, record=False, actuators="thrusters")
    b = simulate(dataclasses.replace(sc, plant_command_delay_s=0.03), "mlnn", duration_s=2.0, record=False,
                 actuators="thrusters")
    # The first three periods of the delayed run hold the trim thrust; afterwards the runs differ.
    np.testing.assert_array_equal(b.arrays["thrust"][1:4], np.repeat(b.arrays["thrust"][:1], 3, axis=0))
    assert not np.allclose(a.arrays["pos_err"], b.arrays["pos_err"])
