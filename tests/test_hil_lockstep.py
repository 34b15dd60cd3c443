"""Two real processes over UDP loopback: the HIL plant (child) and the autopilot loop (this process).

In lockstep the HIL path reproduces the offline simulator (same initial state,
noise sequence, sub-steps and thrust path); only float32 on the wire differs.
"""
import numpy as np
import pytest

from auv.config import builtin_scenarios, load_scenario, load_vehicle
from autopilot.sim.demo import Demo, DemoOptions
from autopilot.loop.thrust import hover_trim_N, initial_thrust_of
from autopilot.sim.offline import simulate
from autopilot.logs.cycle_log import load_cycles
from hil_plant import server
from hil_plant.truth_log import load_truth

REL_TOL = 0.05


@pytest.mark.parametrize("name", builtin_scenarios())
def test_autopilot_flying_start_matches_the_plant_trim(name):
    """The HIL plant and the offline simulator share hil_plant.physics.build.build_plant; the autopilot's own
    belief about the thrust at a flying start (from its vehicle model) must equal the plant's trim."""
    sc = load_scenario(name)
    veh = load_vehicle(sc.vehicle)
    pveh = load_vehicle(sc.plant_vehicle) if sc.plant_vehicle else veh
    p = server.build_plant(sc, veh)
    assert p.dt == 1.0 / sc.rate_hz
    f0 = initial_thrust_of(sc, veh)
    if f0 is None:
        assert not p.bank.thrust_N.any()
    elif pveh is veh and sc.plant_mass_scale == 1.0 and not sc.plant_thruster_gains:
        # The autopilot's flying-start thrust is the plant's trim, bit for bit.
        assert np.array_equal(f0, p.bank.thrust_N)
        assert np.array_equal(hover_trim_N(veh), p.bank.thrust_N)


def _close(a, b, rel=REL_TOL, floor=1e-6):
    return abs(a - b) <= rel * max(abs(a), abs(b)) + floor


def _demo(tmp_path, **kw):
    return Demo(DemoOptions(run_dir=str(tmp_path), **kw)).run()


@pytest.mark.parametrize("scenario, controller, duration", [
    ("paper-helix", "mlnn", 15.0), ("paper-helix", "pid", 10.0),
    ("bluerov-helix-delay", "mlnn", 10.0),  # the plant delays every command 50 ms; the pipeline predicts over it
])
def test_lockstep_reproduces_the_offline_simulator(tmp_path, scenario, controller, duration):
    hil = _demo(tmp_path, scenario=scenario, controller=controller, duration_s=duration)
    off = simulate(scenario, controller, duration_s=duration, actuators="thrusters").summary()
    assert hil["diverged_at_s"] == off["diverged_at_s"]
    for key in ("ub", "rmse"):
        for h, o in zip(hil[key], off[key]):
            assert _close(h, o), (key, hil[key], off[key])
    assert _close(hil["max_pos_err_last_half_m"], off["max_pos_err_last_half_m"])
    for h, o in zip(hil["max_abs_T_N"] + hil["max_abs_tau_Nm"], off["max_abs_T_N"] + off["max_abs_tau_Nm"]):
        assert _close(h, o, floor=1e-3)
    assert hil["weights_within_bounds"] == off["weights_within_bounds"]
    # One control period per frame, every frame answered, nothing lost on the way.
    cycles, _ = load_cycles(tmp_path / "autopilot.npz")
    truth, _ = load_truth(tmp_path / "truth.npz")
    n = int(round(duration * 100))
    assert cycles["stepped"].sum() == n and truth["t"].size == n
    assert hil["plant_returncode"] == 0 and hil["counters"].get("duplicate_frames", 0) == 0


def test_lockstep_is_deterministic(tmp_path):
    a = _demo(tmp_path / "a", scenario="paper-helix-noise", controller="mlnn", duration_s=3.0)
    b = _demo(tmp_path / "b", scenario="paper-helix-noise", controller="mlnn", duration_s=3.0)
    ta, _ = load_truth(tmp_path / "a" / "truth.npz")
    tb, _ = load_truth(tmp_path / "b" / "truth.npz")
    assert np.array_equal(ta["x"], tb["x"]) and np.array_equal(ta["command"], tb["command"])
    assert a["ub"] == b["ub"] and a["rmse"] == b["rmse"]


def test_noise_follows_the_offline_rng(tmp_path):
    """Same seed, one draw per period: the noise the autopilot sees is the offline noise, to float32.

    (The noise itself is compared, measurement minus truth, because a closed loop that
    saturates its thrusters amplifies float32 differences in the trajectory.)
    """
    dur = 2.0
    _demo(tmp_path, scenario="paper-helix-noise", controller="mlnn", duration_s=dur)
    off = simulate("paper-helix-noise", "mlnn", duration_s=dur, actuators="thrusters").arrays
    cyc, _ = load_cycles(tmp_path / "autopilot.npz")
    truth, _ = load_truth(tmp_path / "truth.npz")
    x = truth["x"]
    assert np.abs((cyc["eta1"] - x[:, 0:3]) - (off["eta1_meas"] - off["eta1"])).max() < 1e-5  # float32 of ~30 m
    assert np.abs((cyc["v1"] - x[:, 7:10]) - (off["v1_meas"] - off["v1"])).max() < 1e-6
    assert np.abs((cyc["v2"] - x[:, 10:13]) - (off["v2_meas"] - off["v2"])).max() < 1e-6  # rates reach ~3 rad/s
    assert np.abs(off["eta1_meas"] - off["eta1"]).max() > 0.01  # there is noise to compare


@pytest.mark.realtime
def test_short_realtime_run(tmp_path):
    s = _demo(tmp_path, scenario="paper-helix", controller="mlnn", duration_s=3.0, realtime=True)
    assert s["mode"] == "realtime" and s["diverged_at_s"] is None
    assert 0.5 < s["rtf"] < 1.5  # paced by the wall clock
    assert s["max_pos_err_last_half_m"] < 1.0  # generous: the offline run stays below 0.1 m
    assert s["messages_in"] > 3 * 100 * 3 * 0.8 and s["messages_out"] > 250
    lp = s["loop"]
    assert lp["rate_hz"] == 100.0 and lp["jitter_p99_us"] < 5000 and lp["overruns"] < 30
