"""The parameter table and store: every parameter set, read back and flown; refused out of range; the stability
refusal; the idle and read-only rules; projection bounds; failsafe and external parameters."""
from __future__ import annotations

import math

import numpy as np
import pytest

from auv.config import load_scenario, load_vehicle
from autopilot.core.stability import LoopTiming, loop_radius
from autopilot.params.store import SetContext, context_of, store_for
from autopilot.params.table import ExternalParam
from autopilot.pipeline import ControlPipeline
from autopilot.safety.config import SafetyConfig
from autopilot.safety.monitor import SafetyMonitor

# The test's own map of every parameter to where the run flies it (independent of the table's paths): a
# parameter added to the table must be added here.
WHERE = {
    "NNB_LAM1": "law.cfg.lambda1", "NNB_LAM2": "law.cfg.lambda2", "NNB_LAM3": "law.cfg.lambda3",
    "NNB_RHO1": "law.cfg.rho[0]", "NNB_NUK": "law.cfg.nu_k", "NNB_ATT_KR": "law.cfg.attitude_gain[0]",
    "NNB_ATT_KP": "law.cfg.attitude_gain[1]", "NNB_V2D_P": "law.cfg.v2d_max[0]", "NNB_V2D_Q": "law.cfg.v2d_max[1]",
    "NNB_V2D_R": "law.cfg.v2d_max[2]", "NNB_V2DA_P": "law.cfg.v2d_rate_max[0]",
    "NNB_V2DA_Q": "law.cfg.v2d_rate_max[1]", "NNB_V2DA_R": "law.cfg.v2d_rate_max[2]",
    "NN1_GAM_W": "law.nn1._gamma_w", "NN1_GAM_V": "law.nn1._gamma_v", "NN1_LEAK": "law.nn1.cfg.leakage_gain",
    "NN1_W_MAX": "law.nn1.cfg.w_max", "NN1_V_MAX": "law.nn1.cfg.v_max", "NN1_HIDDEN": "law.cfg.nn1.n_hidden",
    "NN2_GAM_W": "law.nn2._gamma_w", "NN2_GAM_V": "law.nn2._gamma_v", "NN2_LEAK": "law.nn2.cfg.leakage_gain",
    "NN2_W_MAX": "law.nn2.cfg.w_max", "NN2_V_MAX": "law.nn2.cfg.v_max", "NN2_HIDDEN": "law.cfg.nn2.n_hidden",
    "NNB_CMDFILT": "law.cfg.command_filter", "NNB_TREF": "law.cfg.t_ref_N", "NNB_WREF": "law.cfg.w_ref_radps",
    "FS_HB_TMO": "mon.cfg.heartbeat_timeout_s", "FS_TRK_ERR": "mon.cfg.max_tracking_error_m",
    "FS_BATT_V": "mon.battery.min_v", "FS_BATT_PCT": "mon.battery.min_pct", "FS_BATT_TMR": "mon.battery.debounce_s",
    "FS_LEAK": "mon.leak.enabled", "FS_EKF": "mon.estimator.enabled", "FS_EKF_VAR": "mon.estimator.max_variance",
    "FS_EKF_TMR": "mon.estimator.debounce_s", "FS_TAKEOVER": "mon.takeover.enabled",
    "FS_FENCE_N": "mon.envelope.half_m[0]", "FS_FENCE_E": "mon.envelope.half_m[1]",
    "FS_FENCE_D": "mon.envelope.half_m[2]", "FS_DEPTH_MAX": "mon.envelope.max_depth_m",
    "CTL_RATE_HZ": None, "CTL_THR_SCALE": None,
}


def _read(expr: str, pipe, mon):
    v = eval(expr, {}, {"law": pipe.law, "mon": mon})  # noqa: S307 (the test's own expressions)
    return None if v is None else float(v)


def _pipe(scenario="paper-helix", controller="mlnn"):
    sc = load_scenario(scenario)
    return ControlPipeline(load_vehicle(sc.vehicle), sc, controller, 1 / sc.rate_hz, actuators="thrusters")


def test_names_are_mavlink_names_and_the_test_knows_every_one():
    pipe = _pipe()
    st = store_for(pipe, SafetyConfig())
    names = [d.name for d in st.table]
    assert set(names) == set(WHERE)
    assert all(len(n) <= 16 and n == n.upper() for n in names)
    # defaults are the loaded configuration's: bluerov-helix overrides λ1, λ2, λ3, ρ1 (auv/config/scenarios)
    b = store_for(_pipe("bluerov-helix"), SafetyConfig(battery_min_v=None))
    assert (b.get("NNB_LAM1"), b.get("NNB_LAM2"), b.get("NNB_LAM3"), b.get("NNB_RHO1")) == (50.0, 1300.0, 10.0, 0.2)
    assert b.get("FS_BATT_V") == 0.0  # None: off


def _new_value(d):
    if d.kind == "bool":
        return 1.0 - d.default
    if d.off is not None and d.default == d.off:
        return d.min + 0.25 * (d.max - d.min)
    v = d.default * (0.9 if d.stability else 1.1)  # lowering a loop gain keeps (or raises) its margin
    return v if d.min <= v <= d.max else 0.5 * (d.min + d.default)


def test_every_parameter_set_read_back_and_flown_or_refused_out_of_range():
    pipe = _pipe()
    mon = SafetyMonitor(SafetyConfig())
    st = store_for(pipe, mon.cfg)
    ctx = context_of(pipe, engaged=False)
    flown = 0
    for d in st.table:
        before = st.get(d.name)
        if WHERE[d.name] is not None:
            assert _read(WHERE[d.name], pipe, mon) == pytest.approx(d.default if d.default != d.off else 0.0) or \
                _read(WHERE[d.name], pipe, mon) is None
        if d.change == "readonly":
            r = st.set(d.name, _new_value(d), ctx)
            assert not r.accepted and "read-only" in r.reason and r.value == before
            continue
        # out of range, both sides (the off value is allowed), not finite, not a switch value: refused, unchanged
        span = d.max - d.min
        for bad in (d.max + 0.1 * span + 1.0, d.min - 0.1 * span - 1.0, math.nan, math.inf):
            if bad == d.off:
                continue
            r = st.set(d.name, bad, ctx)
            assert not r.accepted and r.value == before and st.get(d.name) == before, (d.name, bad, r)
        if d.kind == "bool":
            assert not st.set(d.name, 0.5, ctx).accepted
        v = _new_value(d)
        r = st.set(d.name, v, ctx)
        assert r.accepted, (d.name, v, r.reason)
        assert st.get(d.name) == v
        st.apply(pipe, mon, 0.0, ramp=False)
        got = _read(WHERE[d.name], pipe, mon)
        assert got == pytest.approx(v, rel=1e-12), (d.name, got, v)
        flown += 1
    assert flown == sum(1 for d in st.table if d.change != "readonly")
    assert flown >= 30


def test_off_value_turns_a_failsafe_off_and_back():
    mon = SafetyMonitor(SafetyConfig())
    st = store_for(_pipe(), mon.cfg)
    ctx = SetContext(engaged=True)
    assert st.set("FS_TRK_ERR", 0.0, ctx).accepted
    st.apply(None, mon, 1.0)
    assert mon.cfg.max_tracking_error_m is None and mon.tracking(50.0) is None  # off: never trips
    assert st.set("FS_TRK_ERR", 0.5, ctx).accepted
    st.apply(None, mon, 2.0)
    assert mon.tracking(0.4) is None and mon.tracking(0.6) is not None  # the new bound, behaviourally


def test_cross_field_validation_comes_from_the_safety_config():
    mon = SafetyMonitor(SafetyConfig(min_depth_m=5.0, max_depth_m=50.0))
    st = store_for(_pipe(), mon.cfg)
    r = st.set("FS_DEPTH_MAX", 2.0, SetContext(engaged=True))  # below the minimum depth of the vehicle file
    assert not r.accepted and "min_depth_m" in r.reason and st.get("FS_DEPTH_MAX") == 50.0


def test_idle_parameter_only_while_not_engaged():
    st = store_for(_pipe(), SafetyConfig())
    r = st.set("FS_TAKEOVER", 0.0, SetContext(engaged=True))
    assert not r.accepted and "not active" in r.reason
    assert st.set("FS_TAKEOVER", 0.0, SetContext(engaged=False)).accepted


def test_stability_refusal_names_the_gain_and_a_value_that_passes():
    pipe = _pipe()  # paper-helix, lockstep: the rate loops hold a gain margin of 2.00 (measured 1.9989)
    st = store_for(pipe, SafetyConfig())
    ctx = context_of(pipe, engaged=True, delay_s=0.0, spread_s=0.0)
    timing = LoopTiming(dt=pipe.dt, lag_s=max(t.time_constant_s for t in pipe.vehicle.thrusters))
    from dataclasses import replace
    k2, k3 = pipe.gain_target  # the gain schedule flies λ3 × 0.706 here (a margin of 2 at 0 ms)
    g0 = pipe.loop_gains()
    g = replace(g0, lambda3=g0.lambda3 * k3)
    assert k2 == 1.0
    # independent oracle: the sampled sway loop at λ2 = 3e5 is unstable (autopilot.core.stability directly)
    assert loop_radius("sway", replace(g, lambda2=3e5), timing, pipe.filter.cfg) >= 1.0
    r = st.set("NNB_LAM2", 3e5, ctx)
    assert not r.accepted and "sway loop unstable" in r.reason and r.value == 3.0e4
    assert "lower NNB_LAM2 to <=" in r.reason
    suggested = float(r.reason.rsplit("<=", 1)[1])
    # it keeps the margin of 2 on λ2 in the loops λ2 enters (each stable at twice it) and is the boundary: one
    # of them is unstable at 5 % more than twice it (the bisection's resolution is 2⁻¹⁰ of [3e4, 3e5], 264,
    # 0.2 % of it)
    loops = ("surge", "heave", "sway")
    assert all(loop_radius(lp, replace(g, lambda2=2.0 * suggested), timing, pipe.filter.cfg) < 1.0 for lp in loops)
    assert any(loop_radius(lp, replace(g, lambda2=2.1 * suggested), timing, pipe.filter.cfg) >= 1.0 for lp in loops)
    assert st.set("NNB_LAM2", suggested, ctx).accepted
    # λ3: already at the margin; a rise is refused, a fall accepted
    st = store_for(pipe, SafetyConfig())
    r = st.set("NNB_LAM3", 2500.0, ctx)
    assert not r.accepted and "gain margin" in r.reason
    assert st.set("NNB_LAM3", 1500.0, ctx).accepted


def test_projection_bound_keeps_room_above_the_weights():
    pipe = _pipe()
    st = store_for(pipe, SafetyConfig())
    nn = pipe.law.nn2
    now = float(np.vdot(nn.V, nn.V))  # the seeded V̂2: 25 × 10 entries of σ 0.5
    ctx = context_of(pipe, engaged=True)
    r = st.set("NN2_V_MAX", 1.1 * now, ctx)
    assert not r.accepted and "set at least" in r.reason
    assert st.set("NN2_V_MAX", 1.3 * now, ctx).accepted


def test_external_parameter_through_its_callbacks():
    box = {"v": 0.5}

    def put(v):
        if v > 1.5:
            raise ValueError("faster than the vehicle file's limit")
        box["v"] = v

    ext = ExternalParam("GUID_SPEED", "m/s", 0.05, 3.0, "guidance speed limit", lambda: box["v"], put)
    pipe = _pipe()
    st = store_for(pipe, SafetyConfig(), external=[ext])
    assert st.get("GUID_SPEED") == 0.5
    ctx = SetContext(engaged=True)
    assert st.set("GUID_SPEED", 1.0, ctx).accepted
    recs = st.apply(pipe, None, 0.0)
    assert box["v"] == 1.0 and [r.event for r in recs] == ["apply"]
    assert st.set("GUID_SPEED", 2.0, ctx).accepted  # in range; the owner refuses at apply: the value is put back
    recs = st.apply(pipe, None, 0.01)
    assert box["v"] == 1.0 and st.get("GUID_SPEED") == 1.0 and recs[-1].event == "refused"


def test_pid_gains_ramp():
    pipe = _pipe(controller="pid")
    st = store_for(pipe, SafetyConfig())
    assert "NNB_LAM1" not in st.table and "PID_POS_P" in st.table
    assert st.set("PID_POS_P", 0.5, SetContext(engaged=True)).accepted
    seen = []
    for k in range(301):
        st.apply(pipe, None, 10.0 + 0.01 * k)
        seen.append(pipe.law.cfg.kp_pos)
    # smoothstep from 0.25 to 0.5 over 2 s: monotone, at 1 s half-way, 0.5 from 2 s on
    assert all(b >= a for a, b in zip(seen, seen[1:]))
    assert seen[100] == pytest.approx(0.375, abs=1e-12) and seen[200] == 0.5 and seen[-1] == 0.5
    assert max(np.diff(seen)) <= 1.5 * 0.25 / 2.0 * 0.01 + 1e-12  # the smoothstep's steepest step
