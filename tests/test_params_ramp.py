"""A gain changed mid-run takes effect without a jump in the command, and a run with no change is bit-identical.

Offline closed loop (paper-helix, thrusters, 100 Hz, 16 s): λ1 32 → 64 at t = 10 s through the store, applied
in one step or ramped over RAMP_S. The measure: the largest period-to-period change of the wrench over
[9.95, 13) s, against the same window of the run without the change (the helix's own: T_x 0.176 N,
τ_z 2.33 N·m). Measured: in one step T_x 24.3 N and τ_z 565 N·m (138× and 242× the run's own); ramped over
2 s 0.183 N and 2.46 N·m (1.04× and 1.06×).
"""
from __future__ import annotations

import numpy as np

from autopilot.params.store import RAMP_S, context_of, store_for
from autopilot.safety.config import SafetyConfig
from autopilot.sim.offline import simulate

T_CHANGE = 10.0


def _run(change: bool, ramp: bool = True, name="NNB_LAM1", value=64.0):
    state = {}

    def hook(t, x, pipe):
        if "store" not in state:
            state["store"] = store_for(pipe, SafetyConfig())
        st = state["store"]
        if change and abs(t - T_CHANGE) < 1e-9:
            r = st.set(name, value, context_of(pipe, engaged=True))
            assert r.accepted, r.reason
        state.setdefault("records", []).extend(st.apply(pipe, None, t, ramp=ramp))

    res = simulate("paper-helix", actuators="thrusters", duration_s=16.0, hook=hook, record=False)
    return res.arrays["t"], res.arrays["wrench"], state.get("records", [])


def _largest_step(t, w):
    dw = np.abs(np.diff(w, axis=0))
    win = (t[1:] >= T_CHANGE - 0.05) & (t[1:] < T_CHANGE + 3.0)
    return dw[win].max(axis=0)


def test_ramped_gain_change_has_no_jump_and_a_step_would():
    t, w0, recs0 = _run(change=False)
    base = _largest_step(t, w0)
    _, w_step, _ = _run(change=True, ramp=False)
    _, w_ramp, recs = _run(change=True, ramp=True)
    step, ramp = _largest_step(t, w_step), _largest_step(t, w_ramp)
    assert recs0 == []
    # the measure sees a step: measured 138× (T_x) and 242× (τ_z) the run's own; bound 20×
    assert step[0] > 20 * base[0] and step[4] > 20 * base[4]
    # the ramp keeps the command as smooth as the run's own: measured 1.04× and 1.06×, bound 1.25× (a 20 % margin)
    assert ramp[0] <= 1.25 * base[0] and ramp[4] <= 1.25 * base[4]
    # one record when it starts, one when its ramp ends (the first period at or after RAMP_S)
    assert [r.event for r in recs] == ["apply", "done"] and recs[0].t == T_CHANGE
    assert 0.0 <= recs[1].t - (T_CHANGE + RAMP_S) < 0.0101 and (recs[1].old, recs[1].new) == (32.0, 64.0)


def test_no_change_is_bit_identical_and_a_change_replays_bit_for_bit():
    # The reference loop both times (a hook runs there; the compiled engine differs from it in the last bits)
    plain = simulate("paper-helix", actuators="thrusters", duration_s=3.0, record=False, engine="reference")
    state = {}

    def hook(t, x, pipe):  # the store applied every period, nothing set: the run must not move by one bit
        state.setdefault("store", store_for(pipe, SafetyConfig())).apply(pipe, None, t)

    hooked = simulate("paper-helix", actuators="thrusters", duration_s=3.0, hook=hook, record=False)
    assert np.array_equal(plain.arrays["wrench"], hooked.arrays["wrench"])
    _, a, _ = _run(change=True, name="NNB_RHO1", value=0.1)
    _, b, _ = _run(change=True, name="NNB_RHO1", value=0.1)
    assert np.array_equal(a, b)
