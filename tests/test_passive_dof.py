"""Passive roll/pitch and the depth envelope: the vehicle file, the allocation, the law, the stability analysis.

A vehicle that cannot produce a controlled rotation (the BlueROV2's VECTORED frame has no pitch moment) declares it
passive; then the allocation spends no thrust on it, the law asks for no rate and no moment there and does not
adapt on it, and the stability analysis has no loop to close there. Oracles: geometry written out here (the
effectiveness rows from the TOML with numpy), numpy's pseudo-inverse for the law's weighted right inverse, and the
non-passive law/allocator on the same inputs (which do what the passive ones must not).
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from auv.config import load_vehicle
from auv.config.validate import ConfigError
from auv.frames import rot_zyx
from autopilot.core.controllers import default_law_config
from autopilot.core.estimator import FilterConfig
from autopilot.core.law import NNBacksteppingLaw, VehicleModel
from autopilot.core.stability import LOOPS, LoopGains, LoopTiming, analyse, loop_radius
from autopilot.core.types import RefSample, StateEstimate
from mixers.allocation import Allocator

ROOT = Path(__file__).resolve().parents[1]
VEHICLES = ROOT / "auv" / "config" / "vehicles"


def _vehicle_text(name: str) -> str:
    return (VEHICLES / f"{name}.toml").read_text(encoding="utf-8")


def _write(tmp_path, text: str, name: str = "v.toml") -> str:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return str(p)


def _E(name: str) -> np.ndarray:
    """Effectiveness [X, Y, Z, K, M, N] × n from the TOML, with numpy (not mixers.geometry)."""
    th = tomllib.loads(_vehicle_text(name))["thrusters"]
    return np.array([np.concatenate([t["axis"], np.cross(t["position_m"], t["axis"])]) for t in th]).T


# ------------------------------------------------------------------ vehicle file


def test_vehicle_file_passive_dofs_are_validated(tmp_path):
    text = _vehicle_text("bluerov2")
    line = 'passive_dofs = ["pitch"]'
    assert line in text
    cases = {
        'passive_dofs = ["yaw"]': r"vehicle\.passive_dofs: 'yaw' cannot be passive \(allowed: roll, pitch\)",
        'passive_dofs = ["pitch", "pitch"]': r"vehicle\.passive_dofs: .* names a DOF twice",
        'passive_dofs = "pitch"': r"vehicle\.passive_dofs: expected a list of names",
        # the VECTORED frame has no pitch moment: leaving pitch controlled is refused, naming the fix
        "": r"vehicle\.passive_dofs: the thrusters produce no pitch moment .* add 'pitch' to passive_dofs",
    }
    for repl, msg in cases.items():
        with pytest.raises(ConfigError, match=msg) as ei:
            load_vehicle(_write(tmp_path, text.replace(line, repl)))
        assert "v.toml" in str(ei.value)
    # a passive axis needs a restoring moment: the centre of buoyancy above the centre of gravity
    no_restoring = text.replace("cob_m = [0.0, 0.0, -0.02]", "cob_m = [0.0, 0.0, 0.0]")
    with pytest.raises(ConfigError, match=r"vehicle\.cob_m: .* no restoring moment for the passive pitch"):
        load_vehicle(_write(tmp_path, no_restoring))
    # a vehicle that can pitch may still leave it passive (here: the Heavy)
    heavy = _vehicle_text("bluerov2-heavy").replace("cob_m = [0.0, 0.0, -0.02]",
                                                    'cob_m = [0.0, 0.0, -0.02]\npassive_dofs = ["roll", "pitch"]')
    assert load_vehicle(_write(tmp_path, heavy)).passive_dofs == ("roll", "pitch")


def test_a_thruster_layout_that_cannot_make_surge_is_refused(tmp_path):
    """Beyond roll and pitch: a controlled row the thrusters cannot produce (all horizontal axes turned to sway)."""
    text = _vehicle_text("bluerov2")
    for a in ("[-0.7071067811865476, 0.7071067811865476, 0.0]", "[0.7071067811865476, 0.7071067811865476, 0.0]"):
        text = text.replace(f"axis = {a}", "axis = [0.0, 1.0, 0.0]")
    for a in ("[-0.7071067811865476, -0.7071067811865476, 0.0]", "[0.7071067811865476, -0.7071067811865476, 0.0]"):
        text = text.replace(f"axis = {a}", "axis = [0.0, -1.0, 0.0]")
    with pytest.raises(ConfigError, match=r"thrusters: the thrusters cannot produce X independently"):
        load_vehicle(_write(tmp_path, text))


def test_envelope_is_optional_validated_and_loaded(tmp_path):
    v = load_vehicle("bluerov2")
    assert (v.envelope.min_depth_m, v.envelope.max_depth_m) == (0.5, 100.0)
    assert v.envelope.contains(0.5) and v.envelope.contains(100.0) and not v.envelope.contains(0.4)
    assert not v.envelope.contains(math.nan)
    assert load_vehicle("bluerov").envelope is None  # the existing files are unchanged
    text = _vehicle_text("bluerov2")
    block = "[envelope]\nmin_depth_m = 0.5\nmax_depth_m = 100.0\n"
    assert block in text
    assert load_vehicle(_write(tmp_path, text.replace(block, "[envelope]\nmax_depth_m = 20.0\n"))).envelope \
        .min_depth_m == 0.0
    bad = {
        "[envelope]\nmin_depth_m = 1.0\n": r"envelope\.max_depth_m: missing \(required\)",
        "[envelope]\nmin_depth_m = 30.0\nmax_depth_m = 20.0\n": r"envelope\.max_depth_m: 20\.0 must be deeper",
        "[envelope]\nmin_depth_m = -1.0\nmax_depth_m = 20.0\n": r"envelope\.min_depth_m: -1\.0 out of range",
        "[envelope]\nmax_depth_m = 20000.0\n": r"envelope\.max_depth_m: 20000\.0 out of range",
        "[envelope]\nmax_depth_m = 20.0\nmax_dpeth_m = 3.0\n": r"envelope\.max_dpeth_m: unknown field",
    }
    for repl, msg in bad.items():
        with pytest.raises(ConfigError, match=msg):
            load_vehicle(_write(tmp_path, text.replace(block, repl)))


# ------------------------------------------------------------------ allocation


def test_allocation_spends_no_thrust_on_a_passive_axis():
    heavy = load_vehicle("bluerov2-heavy")
    passive = Allocator(heavy.thrusters, passive=["M"])
    active = Allocator(heavy.thrusters)
    pitch_only = [0.0, 0.0, 0.0, 3.0, 0.0]
    assert np.abs(active.allocate(pitch_only).thrust_N).max() > 1.0  # the Heavy can pitch ...
    r = passive.allocate(pitch_only)
    assert np.abs(r.thrust_N).max() == 0.0  # ... but not on a passive axis
    assert r.feasible and not r.unallocated.any()  # nothing asked there: not saturation
    assert not passive.P[:, 3].any()
    # the other rows are allocated as before
    w = [5.0, -8.0, 0.4, 0.0, 1.0]
    np.testing.assert_allclose(passive.allocate(w).thrust_N, active.allocate(w).thrust_N, atol=1e-12)
    with pytest.raises(ValueError, match="passive rows"):
        Allocator(heavy.thrusters, passive=["N"])


def test_vectored_allocation_makes_no_sway_when_saturated():
    """The law commands no sway; saturated, the allocation must not buy surge or yaw with a sway force (measured
    before the sway row: 8 N of sway for X = 100 N, N = 20 N·m on bluerov2)."""
    v2 = load_vehicle("bluerov2")
    alloc = Allocator(v2.thrusters, passive=["M"])
    E = _E("bluerov2")
    assert alloc.holds_sway and not Allocator(load_vehicle("bluerov").thrusters).holds_sway
    for w in ([100.0, 0.0, 0.0, 0.0, 20.0], [60.0, 0.0, 0.0, 0.0, -15.0], [-100.0, 5.0, 0.0, 0.0, 5.0],
              [200.0, -30.0, 2.0, 0.0, -10.0]):
        r = alloc.allocate(w)
        assert abs((E @ r.thrust_N)[1]) < 1e-9, w
        assert np.all(r.thrust_N <= alloc.upper_N) and np.all(r.thrust_N >= alloc.lower_N)
    # a request within reach is met exactly
    r = alloc.allocate([60.0, 0.0, 0.0, 0.0, -15.0])
    assert r.feasible and abs(r.achieved[0] - 60.0) < 1e-9


# ------------------------------------------------------------------ law


M = (16.5, 23.7, 25.57)
I = (0.28, 0.28, 0.28)


def _laws():
    cfg = dataclasses.replace(default_law_config("mlnn"), lambda1=50.0, lambda2=1300.0, lambda3=10.0,
                              rho=(0.2, 0.0, 0.0))
    model = VehicleModel(M=M, I=I, net_weight_N=-2.0)
    return (NNBacksteppingLaw(dataclasses.replace(model, passive_dofs=("pitch",)), cfg, 0.01),
            NNBacksteppingLaw(model, cfg, 0.01))


def _state(rng):
    R = rot_zyx(*rng.uniform(-0.3, 0.3, 2), rng.uniform(-math.pi, math.pi))
    eta_d = rng.normal(scale=5.0, size=3)
    ref = RefSample(eta_d, rng.normal(scale=0.2, size=3), rng.normal(scale=0.01, size=3))
    est = StateEstimate(eta_d + rng.normal(scale=0.2, size=3), R, rng.normal(scale=0.2, size=3),
                        rng.normal(scale=0.1, size=3))
    return est, ref


def test_passive_pitch_law_asks_for_no_pitch_rate_or_moment_and_solves_the_same_equations():
    """ω_d = [T_x, T_z, p_d, q_d, r_d] is the minimum-norm solution of Θ ω = −bracket with q's weight 0 (numpy's
    pinv of Θ D with D's q entry 0), q_d = 0, and no pitch moment; the attitude term is roll's only."""
    rng = np.random.default_rng(5)
    Mv = np.array(M)
    for _ in range(30):
        law, _ = _laws()
        cfg = law.cfg
        est, ref = _state(rng)
        wrench, d = law.step(est, ref, wrench_error=rng.normal(size=5))
        assert d.v2d[1] == 0.0 and d.v2d_c[1] == 0.0 and wrench[3] == 0.0 and d.e3[1] == 0.0 and d.xi3[1] == 0.0
        c = est.R.T @ ref.deta_d
        bracket = (law.model.net_weight_N * est.R.T[:, 2] - Mv * (est.R.T @ ref.ddeta_d)
                   + cfg.lambda1 * (est.v1 - c) + cfg.lambda2 * d.e2 / Mv + d.e1 / Mv + d.f1_hat)
        a = Mv * (np.array(cfg.rho) + c)
        S = lambda v: np.column_stack([np.cross(v, e) for e in np.eye(3)])  # noqa: E731
        Theta = np.column_stack([[1.0, 0, 0], [0, 0, 1.0], S(a) - np.diag(Mv) @ S(c)])
        D = np.diag([cfg.t_ref_N] * 2 + [cfg.w_ref_radps, 0.0, cfg.w_ref_radps])
        g = est.R.T @ np.array([0.0, 0.0, 1.0])
        att = np.array([0.0, 0.0, -cfg.attitude_gain[0] * g[1], 0.0, 0.0])  # no pitch attitude feedback
        omega = D @ np.linalg.pinv(Theta @ D) @ (-bracket - Theta @ att) + att
        got = np.concatenate([wrench[:2], d.v2d])
        np.testing.assert_allclose(got, omega, rtol=1e-8, atol=1e-9 * np.abs(omega).max())
        np.testing.assert_allclose(Theta @ got, -bracket, rtol=0, atol=1e-8 * np.abs(bracket).max())


def test_passive_pitch_law_does_not_adapt_on_pitch():
    """Under a steady pitch rate the law cannot act on, NN2's pitch output stays untouched (its Ŵ column is
    exactly its initial 0) while the controlled law learns there (the windup the passive DOF prevents)."""
    passive, active = _laws()
    rng = np.random.default_rng(2)
    for _ in range(300):
        est, ref = _state(rng)
        est = dataclasses.replace(est, v2=np.array([0.0, 0.3, 0.0]) + 0.01 * rng.normal(size=3))
        passive.step(est, ref, wrench_error=np.zeros(5))
        active.step(est, ref, wrench_error=np.zeros(5))
    assert not passive.nn2.W[:, 1].any()
    assert np.abs(passive.nn2.W[:, [0, 2]]).max() > 0.0
    assert np.abs(active.nn2.W[:, 1]).max() > 1e-3
    with pytest.raises(ValueError, match="passive_dofs"):
        NNBacksteppingLaw(VehicleModel(M=M, I=I, net_weight_N=0.0, passive_dofs=("yaw",)),
                          default_law_config("mlnn"), 0.01)


def test_no_passive_dofs_is_the_law_bit_for_bit():
    """``passive_dofs = ()`` takes the original expressions: same outputs as a model built without the field."""
    rng = np.random.default_rng(9)
    cfg = default_law_config("mlnn")
    a = NNBacksteppingLaw(VehicleModel(M=M, I=I, net_weight_N=1.0), cfg, 0.01)
    b = NNBacksteppingLaw(VehicleModel(M=M, I=I, net_weight_N=1.0, passive_dofs=()), cfg, 0.01)
    assert a.passive_rates == () and a._rate_w is None
    for _ in range(20):
        est, ref = _state(rng)
        wa, da = a.step(est, ref, wrench_error=np.zeros(5))
        wb, db = b.step(est, ref, wrench_error=np.zeros(5))
        assert np.array_equal(wa, wb) and np.array_equal(da.v2d, db.v2d)


# ------------------------------------------------------------------ stability


def test_stability_skips_the_passive_rate_loop():
    g = LoopGains(M=M, I=I, lambda1=50.0, lambda2=1300.0, lambda3=10.0, rho1=0.2, nu_k=100.0, speed_mps=0.2,
                  attitude_gain=(1.0, 1.0))
    gp = dataclasses.replace(g, passive_dofs=("pitch",))
    timing = LoopTiming(dt=0.01, lag_s=0.1)
    flt = FilterConfig("none")
    assert [r.loop for r in analyse(gp, timing, flt)] == [lp for lp in LOOPS if lp != "rate q"]
    assert loop_radius("rate q", gp, timing, flt) == 0.0 < loop_radius("rate q", g, timing, flt)
    for loop in ("rate p", "rate r", "surge", "heave", "sway"):
        assert loop_radius(loop, gp, timing, flt) == loop_radius(loop, g, timing, flt)


# ------------------------------------------------------------------ closed loop


def test_bluerov2_flies_its_helix_with_passive_pitch():
    """bluerov2-helix, 30 s offline with thrusters: the pipeline wires the passive pitch into the law and the
    allocation, and the true position error stays at the design floor (measured over the last 15 s: 0.066 m, bound
    0.10 m; thrusters saturated 0.17 % of the periods, at the start, bound 1 %)."""
    from auv.config import load_scenario
    from autopilot.pipeline import ControlPipeline
    from autopilot.sim.offline import simulate

    sc = load_scenario("bluerov2-helix")
    pipe = ControlPipeline(load_vehicle(sc.vehicle), sc, "mlnn", 0.01, actuators="thrusters")
    assert pipe.law.passive_rates == (1,) and pipe.allocator.passive == ("M",)
    assert "rate q" not in [r.loop for r in analyse(pipe.loop_gains(), LoopTiming(dt=0.01), pipe.filter.cfg)]
    s = simulate("bluerov2-helix", "mlnn", duration_s=30.0, actuators="thrusters").summary()
    assert s["diverged_at_s"] is None
    assert s["max_pos_err_last_half_m"] < 0.10
    assert s["thruster_saturation_fraction"] < 0.01
