"""Closed loop through the mixer and the plant's thrusters (limits, lag, dead band)."""
import dataclasses
import tomllib
from pathlib import Path

import numpy as np
import pytest

from auv.config import load_scenario
from autopilot.metrics import rmse
from autopilot.sim.offline import simulate

VEHICLES = Path(__file__).resolve().parents[1] / "auv" / "config" / "vehicles"


def _effectiveness(vehicle_toml: Path) -> np.ndarray:
    """Wrench [X, Z, K, M, N] per newton of each thruster, written from the vehicle file (force along the axis,
    moment r × axis about the CG): a second formulation of the mixer's matrix, for the plant's delivered wrench."""
    cols = []
    for t in tomllib.loads(vehicle_toml.read_text())["thrusters"]:
        r, d = np.array(t["position_m"]), np.array(t["axis"])
        m = np.cross(r, d)
        cols.append([d[0], d[2], m[0], m[1], m[2]])
    return np.array(cols).T


def test_paper_helix_through_thrusters_matches_ideal_actuators():
    """Through the mixer, the lag inverse and the plant's ±250 N lagged thrusters, 60 s of paper-helix.

    Both runs fly the paper's gains (``gain_schedule = off``: the schedule would give the lagged thrusters
    lower gains than the ideal actuators, and the comparison is of the actuator path alone). The plant delivers
    each period the exact impulse of its thrusters' lag, so within a period the wrench is the lag's ramp, not
    the ideal step. Measured (relative to the ideal-actuator run): UB e1 −3.5e-7, e2 +0.59 %, e3 +2.3 %; RMSE
    over the whole run e1 −0.057 %, e2 +2.4 %, e3 +6.8 %, most of it from the first twelve periods, the only
    saturated ones: from the trim (surge thrusters at zero) the law asks at once for 138 N·m of yaw moment and
    26 N of surge, more than the 50 ms lag lets the ±250 N thrusters deliver in one period (the lag inverse is
    clipped). From 0.5 s on, RMSE within 0.52 %. The README's "within 1 %" is for 600 s.
    """
    sc = dataclasses.replace(load_scenario("paper-helix"), gain_schedule="off")
    ideal = simulate(sc, "mlnn", duration_s=60.0, record=False, actuators="ideal")
    thr = simulate(sc, "mlnn", duration_s=60.0, record=False, actuators="thrusters")
    si, st = ideal.summary(), thr.summary()
    assert st["diverged_at_s"] is None
    np.testing.assert_allclose(st["ub"][0], si["ub"][0], rtol=1e-5)  # measured 3.5e-7
    np.testing.assert_allclose(st["ub"][1:], si["ub"][1:], rtol=0.03)  # measured 0.59 %, 2.3 %
    np.testing.assert_allclose(st["rmse"][0], si["rmse"][0], rtol=1e-3)  # measured 5.7e-4
    k0 = 50  # 0.5 s
    np.testing.assert_allclose(rmse(thr.arrays["e_norms"][k0:]), rmse(ideal.arrays["e_norms"][k0:]),
                               rtol=0.01)  # measured 0.52 % at most (e3)
    # Saturation: only at the start (9 of the periods 0–11 measured, of 6000).
    sat = np.flatnonzero(thr.arrays["saturated_any"])
    assert 1 <= sat.size <= 12 and sat.max() < 15
    assert st["thruster_saturation_fraction"] == sat.size / 6000
    # Unsaturated, the plant's thrusters deliver the commanded wrench by the end of the period (the lag inverse
    # is deadbeat): the thrust the plant holds at the start of period k + 1, through the vehicle file's geometry,
    # is the law's wrench of period k. Measured: 8e-14 N (N·m) at most.
    B = _effectiveness(VEHICLES / "paper.toml")
    delivered = thr.arrays["thrust"][1:] @ B.T
    ok = ~thr.arrays["saturated_any"][:-1]
    np.testing.assert_allclose(delivered[ok], thr.arrays["wrench"][:-1][ok], rtol=0, atol=1e-9)
    # Far inside the ±250 N limits (measured 132.5 N at most), which the clipping alone would not show.
    assert max(st["max_abs_thrust_N"]) < 132.5 * 1.05


def test_far_start_1_converges_with_limits_enforced():
    """30 m off the path at rest, 400 s, the shipped law (gain schedule, attitude feedback, leakage). Measured:
    converged at 201.69 s, 47 of 40,000 periods saturated (0.1175 %), 234.0 N the largest thrust; bounds =
    measured + 10 % (the thrust + 5 %, below the 250 N clip). (With the paper's gains and no schedule the plant
    that delivers its thrusters' exact impulse diverges here.)"""
    s = simulate("paper-far-1", "mlnn", duration_s=400.0, record=False, actuators="thrusters").summary()
    assert s["diverged_at_s"] is None and s["converged"]
    assert s["time_to_converge_s"] < 199.11 * 1.1
    assert s["weights_within_bounds"]
    assert 0 < s["thruster_saturation_fraction"] < 0.001175 * 1.1
    assert max(s["max_abs_thrust_N"]) < 234.0 * 1.05


@pytest.mark.slow
@pytest.mark.parametrize("sc", ["paper-far-2", "paper-far-3"])
def test_far_starts_2_3_converge(sc):
    s = simulate(sc, "mlnn", record=False, actuators="thrusters").summary()
    assert s["diverged_at_s"] is None and s["converged"] and s["time_to_converge_s"] < 600.0
    assert s["max_pos_err_last_half_m"] < 0.2 and s["weights_within_bounds"]


def test_mismatch_plant_still_converges():
    """Plant 20 % heavier and a heave thruster 30 % weak: the NNs absorb it. (The paper's law, without the
    leakage and the attitude feedback, pitches up and diverges here: at 51 s with the gain schedule, at 258 s
    without it.)"""
    r = simulate("paper-mismatch", "mlnn", duration_s=60.0, record=False, actuators="thrusters")
    s = r.summary()
    assert s["diverged_at_s"] is None and s["weights_within_bounds"]
    # Measured: 0.08158 m, the nominal plant's floor (0.0816 m); bound = measured + 10 %.
    assert s["max_pos_err_last_half_m"] < 0.08158 * 1.1
    # The weak thruster is the one the loop leans on: over the last half the front-port heave thruster carries
    # the most of the four (measured means −182.7, −164.8, −154.2, −136.4 N), although the nominal trim
    # spreads the 481.6 N net weight evenly (120.4 N each).
    heave = r.arrays["thrust"][3000:, 2:].mean(axis=0)
    assert np.argmin(heave) == 0 and heave[0] < 1.05 * heave[1:].min()  # ≥ 5 % more than any other (10.8 %)
    assert max(s["max_abs_thrust_N"]) < 198.1 * 1.1  # measured 198.1 N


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
    # Measured: 0.06798 m, 27.16 N the largest thrust (the T200's limit at 16 V is 51.44 N), 24 of 6000 periods
    # saturated (0.40 %); bounds = measured + 10 %.
    assert s["max_pos_err_last_half_m"] < 0.06798 * 1.1
    assert max(s["max_abs_thrust_N"]) < 27.16 * 1.1
    assert 0 < s["thruster_saturation_fraction"] < 0.004 * 1.1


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
