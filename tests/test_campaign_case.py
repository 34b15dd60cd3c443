"""One campaign case: its perturbations reach the plant (and only the plant), its row, its verdict.

The objects :func:`autopilot.campaign.case.run_case` hands to the simulator are captured (the simulator itself
still runs) and the plant is built from them with :func:`hil_plant.physics.build.build_plant`, the simulator's
own constructor: the numbers it holds are checked against the vehicle file's, scaled by hand.
"""
import math

import numpy as np
import pytest

import autopilot.campaign.case as case_mod
from autopilot.campaign.case import METRIC_COLUMNS, run_case
from autopilot.campaign.spec import parse_spec
from autopilot.pipeline import ControlPipeline
from autopilot.sim.offline import simulate as real_simulate
from hil_plant.physics.build import build_plant, initial_state
from auv.path import reference_of
from mixers.geometry import effectiveness_matrix

# vehicles/bluerov.toml
MASS, BUOY, G = 11.0, 106.0, 9.81
ADDED = (-5.5, -12.7, -14.57)
INERTIA, ADDED_I = (0.16, 0.16, 0.16), (-0.12, -0.12, -0.12)
LIN = (4.03, 6.22, 5.18, 0.07, 0.07, 0.07)
COB = (0.0, 0.0, -0.02)


def one_case(axes: dict, duration_s=1.0, **campaign):
    d = {"campaign": {"name": "t", "scenario": "bluerov-helix", "duration_s": duration_s, "mode": "grid",
                      **campaign},
         "axes": {k: {"values": [v]} for k, v in axes.items()}}
    cases = parse_spec(d, "t.toml").cases()
    assert len(cases) == 1
    return cases[0].config


@pytest.fixture
def captured(monkeypatch):
    """What run_case passes to the simulator (it still runs)."""
    calls = []

    def spy(scenario, controller, **kw):
        calls.append({"scenario": scenario, "controller": controller, **kw})
        return real_simulate(scenario, controller, **kw)

    monkeypatch.setattr(case_mod, "simulate", spy)
    return calls


def plant_of(call):
    return build_plant(call["scenario"], call["vehicle"], thrusters=call["actuators"] == "thrusters",
                       plant_vehicle=call["plant_vehicle"])


def test_model_mismatch_reaches_the_plant_and_not_the_controller(captured):
    k = {"mass": 1.3, "inertia": 0.7, "added_mass": 1.2, "damping": 0.8, "cob": 1.25, "buoyancy": 0.9}
    row = run_case(one_case(k))
    assert row["error"] is None and not row["diverged"]
    (call,) = captured
    p = plant_of(call).params
    m = MASS * 1.3
    assert p.M == pytest.approx([m - 1.2 * a for a in ADDED], rel=1e-12)
    assert p.I == pytest.approx([0.7 * i - 1.2 * a for i, a in zip(INERTIA, ADDED_I)], rel=1e-12)
    assert p.weight_N == pytest.approx(m * G, rel=1e-12) and p.buoyancy_N == pytest.approx(0.9 * BUOY, rel=1e-12)
    assert p.linear_damping == pytest.approx([0.8 * c for c in LIN], rel=1e-12)
    assert p.cob_m == pytest.approx([1.25 * c for c in COB], rel=1e-12)
    # the controller's model is the nominal vehicle's
    sc, veh = call["scenario"], call["vehicle"]
    pipe = ControlPipeline(veh, sc, call["controller"], 1.0 / sc.rate_hz, actuators=call["actuators"])
    assert pipe.law.model.M == pytest.approx([MASS - a for a in ADDED], rel=1e-12)
    assert pipe.law.model.I == pytest.approx([i - a for i, a in zip(INERTIA, ADDED_I)], rel=1e-12)
    assert pipe.law.model.net_weight_N == pytest.approx(MASS * G - BUOY, rel=1e-12)


def test_a_dead_thruster_gives_no_thrust_in_the_plant(captured):
    run_case(one_case({"thruster": "heave_front_port", "thruster_gain": 0.0}))
    (call,) = captured
    bank = plant_of(call).bank
    names = [t.name for t in bank.thrusters]
    dead = names.index("heave_front_port")
    assert bank.gains.tolist() == [0.0 if i == dead else 1.0 for i in range(len(names))]
    bank.thrust_N = np.full(len(names), 10.0)  # every thruster asked for 10 N
    alive = [t for t in bank.thrusters if t.name != "heave_front_port"]
    expected = effectiveness_matrix(alive) @ np.full(len(alive), 10.0)  # the frame without that thruster
    assert bank.wrench() == pytest.approx(expected, abs=1e-12)
    # the controller still believes in all six (its allocator spends thrust on the dead one)
    assert len(call["vehicle"].thrusters) == 6


def test_the_water_the_sensors_the_delay_the_start_and_the_seed_reach_the_plant(captured):
    k = {"disturbance": 2.0, "current_mps": 0.1, "current_dir_deg": 90.0, "noise": 3.0, "delay_s": 0.03,
         "start_offset_m": 2.0, "start_bearing_deg": 180.0, "start_depth_m": 0.5, "start_yaw_deg": 30.0, "seed": 99}
    run_case(one_case(k))
    (call,) = captured
    sc = call["scenario"]
    plant = plant_of(call)
    assert plant.params.current_ned_mps == pytest.approx((0.0, 0.1, 0.0), abs=1e-15)  # towards the east
    assert plant.dist.scale == pytest.approx(0.4, rel=1e-12)  # bluerov-helix: Table 2 × 0.2, here × 2
    # bluerov-helix's noise: 0.02 m, 0.005 m/s, 0.002 rad/s, 0 rad; × 3
    assert (sc.noise.position_m, sc.noise.velocity_mps, sc.noise.rate_radps, sc.noise.attitude_rad) == \
        pytest.approx((0.06, 0.015, 0.006, 0.0), rel=1e-12)
    assert sc.plant_command_delay_s == pytest.approx(0.03, rel=1e-12) and sc.seed == 99
    eta_d, deta_d, _ = reference_of(sc)(0.0)
    x0 = initial_state(sc, reference_of(sc))
    assert x0[0:3] == pytest.approx(eta_d + np.array([-2.0, 0.0, 0.5]), abs=1e-12)  # 2 m south, 0.5 m down
    yaw = math.atan2(2 * (x0[3] * x0[6] + x0[4] * x0[5]), 1 - 2 * (x0[5] ** 2 + x0[6] ** 2))
    assert yaw == pytest.approx(math.atan2(deta_d[1], deta_d[0]) + math.radians(30.0), abs=1e-12)


def test_the_row_and_the_success_rule():
    row = run_case(one_case({"mass": 1.0}, duration_s=2.0))
    assert list(row)[:1] == ["key"] and list(row)[-len(METRIC_COLUMNS):] == list(METRIC_COLUMNS)
    assert (row["controller"], row["mass"], row["duration_s"]) == ("mlnn", 1.0, 2.0)
    # bluerov-helix's floor: M_x ρ1 / λ1 = 16.5 kg × 0.2 m/s / 50 kg/s; the threshold max(1 m, 10 × floor)
    assert row["floor_m"] == pytest.approx(16.5 * 0.2 / 50.0, rel=1e-12) and row["threshold_m"] == 1.0
    assert row["verdict"] == "on_path" and row["success"] and not row["diverged"]
    assert 0 < row["max_pos_err_last_half_m"] < 1.0 and 0 <= row["saturated_fraction"] <= 1
    strict = run_case(one_case({"mass": 1.0}, duration_s=2.0) | {"success_threshold_m": 0.001})
    assert strict["threshold_m"] == 0.001 and strict["verdict"] == "left_path" and not strict["success"]
    same = {k: v for k, v in row.items() if k not in ("wall_s", "key", "success_threshold_m", "threshold_m",
                                                    "verdict", "success")}
    assert {k: strict[k] for k in same} == same  # the threshold judges the run, it does not change it


def test_energy_pays_at_least_for_a_heavy_plants_weight():
    """Held at depth for 2 s, the heave thrusters of a plant 30 % heavier than its model (net weight
    1.3 × 11 × 9.81 − 106 = 34.3 N instead of 1.9 N) carry that weight on average: Σ|T_i| ≥ net weight.
    Measured: 169 N·s (nominal: 38 N·s); the bound allows 20 % for what the vertical momentum and the
    disturbance take."""
    heavy = run_case(one_case({"mass": 1.3}, duration_s=2.0))
    nominal = run_case(one_case({"mass": 1.0}, duration_s=2.0))
    net = 1.3 * MASS * G - BUOY
    assert heavy["energy_Ns"] >= 0.8 * net * 2.0
    assert heavy["energy_Ns"] > nominal["energy_Ns"] + 0.8 * (net - (MASS * G - BUOY)) * 2.0
    ideal = run_case(one_case({"mass": 1.0}, duration_s=2.0, actuators="ideal"))
    assert ideal["saturated_fraction"] is None and ideal["energy_Ns"] > 0


def test_a_diverging_case_is_a_row_not_an_exception():
    """Ideal actuators and a rate gain of 10^5 (shipped: 10): the plant's state runs away in a few periods."""
    d = {"campaign": {"name": "t", "scenario": "bluerov-helix", "duration_s": 2.0, "actuators": "ideal"},
         "controller": {"all": {"lambda3": 1e5}}}
    row = run_case(parse_spec(d, "t.toml").cases()[0].config)
    assert row["diverged"] and row["verdict"] == "diverged" and not row["success"]
    assert row["diverged_at_s"] is not None and row["diverged_at_s"] < 1.0 and row["error"] is None


def test_an_exception_in_the_run_is_kept_in_the_row(monkeypatch):
    def boom(*a, **kw):
        raise FloatingPointError("overflow in the integrator")

    monkeypatch.setattr(case_mod, "simulate", boom)
    row = run_case(one_case({"mass": 1.0}))
    assert row["diverged"] and not row["success"] and row["error"] == "FloatingPointError: overflow in the integrator"


def test_a_trimmed_mass_keeps_the_net_weight_in_the_plant(captured):
    row = run_case(one_case({"mass_trimmed": 1.3}))
    assert row["error"] is None and not row["diverged"]
    (call,) = captured
    p = plant_of(call).params
    assert p.weight_N == pytest.approx(1.3 * MASS * G, rel=1e-12)
    assert p.buoyancy_N == pytest.approx(BUOY + 0.3 * MASS * G, rel=1e-12)  # 106 + 33.4 N of trim
    assert p.weight_N - p.buoyancy_N == pytest.approx(MASS * G - BUOY, rel=1e-9)  # 1.91 N, the vehicle's


def test_a_trimmed_mass_does_not_combine_with_mass_or_buoyancy():
    from auv.config.validate import ConfigError

    for other in ("mass", "buoyancy"):
        with pytest.raises(ConfigError, match=f"mass_trimmed.*cannot be combined with \\[axes.{other}\\]"):
            one_case({"mass_trimmed": 1.2, other: 1.1})


def test_a_trimmed_heavy_plant_costs_the_thrust_of_the_nominal_one():
    """A 30 % heavier plant re-trimmed needs the nominal hover thrust: held for 2 s its energy is the nominal's
    (measured 38.0 against 38.2 N·s; 10 % allowed), where the untrimmed one pays for 32 N more (169 N·s)."""
    trimmed = run_case(one_case({"mass_trimmed": 1.3}, duration_s=2.0))
    nominal = run_case(one_case({"mass": 1.0}, duration_s=2.0))
    assert trimmed["energy_Ns"] == pytest.approx(nominal["energy_Ns"], rel=0.10)
