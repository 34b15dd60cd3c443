"""The compiled law (``FastNNLaw``, autopilot/core/kernels/law.py) against the reference ``NNBacksteppingLaw``.

Oracle: the reference law. The law's inputs are recorded from reference closed-loop runs (the offline simulator,
its pipeline's ``law.step`` wrapped by a hook before the first period), then the same input sequence goes to a
copy of the reference law as it was before the run and to a fast law built from it; every output is compared at
every step: the wrench and each field of the diagnostics.

Error measure: per output field, ``max_k |fast_k − ref_k|_∞ / max_k |ref_k|_∞`` over the run (the difference
relative to the field's magnitude in that run, so a field passing near zero, e3 or ν, is not divided by its own
zero crossings). The two compute the same expressions in the same order except the summation order of the
reference's BLAS products (``V̂ᵀx``, ``vdot``, ``A Aᵀ``) and numpy's ``tanh``/``exp`` against libm: float
reassociation. Measured over every case below (this machine, numba 0.68, numpy 2.4): at most 1.6e-12 (V̂1 on the
saturated far start; ‖V̂1‖ 1.0e-12 there), every other output and state ≤ 1.4e-13. Bound: ``RTOL = 2e-11``, 12×
the largest measured value; an error in any expression shows far above it (a wrong index into NN2's input measured
9e-2, and on the rbf variant fed random wrench errors, an adaptation that was itself unstable in open loop,
doubling per step, took 1e-16 to 1e-6 within 30 steps: hence closed-loop inputs throughout).

A closed-loop run flying the fast law against the reference run (:func:`test_closed_loop_runs_agree`): measured
≤ 1.9e-13 relative on every summary number and logged array over 30 s; bound ``CLOSED_LOOP_RTOL = 1e-11`` (50×).
"""
from __future__ import annotations

import copy
import dataclasses
import functools
import pickle

import numpy as np
import pytest

from autopilot.core.controllers import default_law_config, make_controller
from autopilot.core.fast_law import FastLawDiagnostics, FastNNLaw
from autopilot.core.kernels import law as K
from autopilot.core.law import LawDiagnostics, NNBacksteppingLaw, VehicleModel
from autopilot.core.pid import CascadedPID
from autopilot.pipeline import model_of
from autopilot.sim.offline import simulate
from auv.config import load_scenario, load_vehicle

RTOL = 2e-11
"""Largest relative difference allowed on a replay (module docstring: measured ≤ 1.6e-12, margin 12×)."""
CLOSED_LOOP_RTOL = 1e-11
"""Closed-loop runs (module docstring: measured ≤ 1.9e-13, margin 50×; the loop is stable, the differences stay
at the reassociation level)."""

FIELDS = ("e1", "e2", "e3", "f1_hat", "f2_hat", "theta1", "theta2", "w1_norm", "v1_norm", "w2_norm", "v2_norm",
          "v2d", "nu", "v2d_c", "xi2", "xi3")
"""Every field of :class:`LawDiagnostics`."""

PAPER_MODEL = VehicleModel(M=(54.5476, 54.595, 54.78), I=(13.581, 20.397, 13.5904), net_weight_N=54.54 * 9.81 - 53.4)


# ------------------------------------------------------------------------------------------------ recording
def record(scenario, controller: str, seconds: float, **kw):
    """``(law before the run, events)`` of a reference closed-loop run (:func:`simulate` with ``kw``); an event
    is ``("step", est, ref, adapt, wrench_error)`` or ``("scale", k2, k3)`` (a gain-schedule change the pipeline
    made during the run; the one at construction is in the law's state)."""
    events, init = [], {}

    def hook(t, x, pipe):
        if init:
            return
        law = pipe.law
        assert isinstance(law, NNBacksteppingLaw)
        init["law"] = copy.deepcopy(law)
        step, scale = law.step, law.set_gain_scale

        def rec_step(est, ref, adapt=True, wrench_error=None):
            events.append(("step", copy.deepcopy(est), copy.deepcopy(ref), adapt,
                           None if wrench_error is None else np.array(wrench_error, float)))
            return step(est, ref, adapt, wrench_error)

        def rec_scale(k2, k3):
            events.append(("scale", k2, k3))
            return scale(k2, k3)

        law.step, law.set_gain_scale = rec_step, rec_scale

    simulate(scenario, controller, duration_s=seconds, hook=hook, **kw)
    return init["law"], tuple(events)


@functools.lru_cache(maxsize=None)
def recording(scenario: str, controller: str, seconds: float, **kw):
    """:func:`record`, once per argument set in the session."""
    return record(scenario, controller, seconds, **kw)


def steps_of(events):
    return [e for e in events if e[0] == "step"]


# ------------------------------------------------------------------------------------------------ comparison
class Worst:
    """Per field: the largest |fast − ref| and the largest |ref| seen (the error measure of the module docstring)."""

    def __init__(self):
        self.diff: dict[str, float] = {}
        self.mag: dict[str, float] = {}

    def add(self, key: str, ref, fast) -> None:
        a = np.asarray(ref, float)
        b = np.asarray(fast, float)
        assert a.shape == b.shape, key
        assert np.array_equal(np.isfinite(a), np.isfinite(b)), key
        fin = np.isfinite(a)
        d = float(np.max(np.abs(a[fin] - b[fin]), initial=0.0))
        m = float(np.max(np.abs(a[fin]), initial=0.0))
        self.diff[key] = max(self.diff.get(key, 0.0), d)
        self.mag[key] = max(self.mag.get(key, 0.0), m)

    def relative(self) -> dict[str, float]:
        return {k: (self.diff[k] / self.mag[k] if self.mag[k] > 0.0 else self.diff[k]) for k in self.diff}

    def check(self, rtol: float = RTOL) -> None:
        rel = self.relative()
        bad = {k: v for k, v in rel.items() if not v <= rtol}
        assert not bad, f"relative differences above {rtol}: {bad}"


def compare_step(worst: Worst, ref_law, fast_law, est, ref, adapt, we) -> tuple:
    w_r, d_r = ref_law.step(est, ref, adapt, we)
    w_f, d_f = fast_law.step(est, ref, adapt, we)
    worst.add("wrench", w_r, w_f)
    for f in FIELDS:
        worst.add(f, getattr(d_r, f), getattr(d_f, f))
    return d_r, d_f


def compare_state(worst: Worst, ref_law, fast_law) -> None:
    for k in ("nn1", "nn2"):
        a, b = getattr(ref_law, k), getattr(fast_law, k)
        worst.add(f"{k}.W", a.W, b.W)
        worst.add(f"{k}.V", a.V, b.V)
        assert (a.V0 is None) == (b.V0 is None)
        if a.V0 is not None:
            worst.add(f"{k}.V0", a.V0, b.V0)
    worst.add("xi2 state", ref_law.xi2, fast_law.xi2)
    worst.add("xi3 state", ref_law.xi3, fast_law.xi3)
    worst.add("td", np.concatenate((ref_law.td_nu.xf, ref_law.td_nu.xm)),
              fast_law.state[K.S_XF:K.S_XF + 6])
    assert ref_law.td_nu.initialised == bool(fast_law.state[K.S_TD_INIT])
    assert ref_law.gain_scale == fast_law.gain_scale


def replay(law0, events, actions=None) -> tuple[Worst, list]:
    """Feed ``events`` to a copy of ``law0`` and to a fast law built from another copy; ``actions[k]`` (a
    function of a law) is applied to both before step ``k``. Returns the comparison and the reference diags."""
    ref_law = copy.deepcopy(law0)
    fast_law = FastNNLaw.from_reference(copy.deepcopy(law0))
    worst, diags = Worst(), []
    compare_state(worst, ref_law, fast_law)
    k = 0
    for ev in events:
        if ev[0] == "scale":
            ref_law.set_gain_scale(*ev[1:])
            fast_law.set_gain_scale(*ev[1:])
            continue
        if actions and k in actions:
            actions[k](ref_law)
            actions[k](fast_law)
            compare_state(worst, ref_law, fast_law)
        _, est, ref, adapt, we = ev
        d_r, _ = compare_step(worst, ref_law, fast_law, est, ref, adapt, we)
        diags.append(d_r)
        k += 1
    compare_state(worst, ref_law, fast_law)
    return worst, diags


# ------------------------------------------------------------------------------------------------ closed-loop inputs
CASES = [
    ("paper-helix", {}),
    ("bluerov-helix", {"actuators": "thrusters"}),
    ("bluerov2-helix", {"actuators": "thrusters"}),  # passive pitch
]


@pytest.mark.parametrize("controller", ["mlnn", "slnn-s", "slnn-l"])
@pytest.mark.parametrize("scenario,kw", CASES, ids=[c[0] for c in CASES])
def test_fast_law_follows_the_reference_on_closed_loop_inputs(scenario, kw, controller):
    law0, events = recording(scenario, controller, 10.0, **kw)
    assert len(steps_of(events)) == 1000
    worst, _ = replay(law0, events)
    worst.check()


def test_saturating_wrench_error_and_the_command_filter_limits():
    """A far start through thrusters limited to 30 %: the mixer's wrench error is large and the command filter's
    limits engage (both checked to happen), and the fast law follows."""
    law0, events = recording("paper-far-1", "mlnn", 15.0, actuators="thrusters", thrust_scale=0.3)
    steps = steps_of(events)
    we = np.array([e[4] for e in steps])
    assert len(steps) == 1500
    assert (np.abs(we).max(axis=1) > 10.0).mean() > 0.5  # measured: 99.9 % of the periods miss > 10 N (N·m)
    worst, diags = replay(law0, events)
    worst.check()
    filtered = [np.abs(d.v2d_c - d.v2d).max() > 1e-6 for d in diags]
    assert np.mean(filtered) > 0.01  # the limits moved v2d_c off v2d (measured 43 % of the periods)


def test_adapt_false_periods_of_the_freeze_anti_windup():
    """anti_windup = freeze: no wrench error, adaptation frozen in saturated periods (checked to happen)."""
    law0, events = recording("paper-far-1", "mlnn", 15.0, actuators="thrusters", anti_windup="freeze")
    steps = steps_of(events)
    adapt = np.array([e[3] for e in steps])
    assert len(steps) == 1500 and all(e[4] is None for e in steps)
    assert 0.01 < (~adapt).mean() < 0.99  # measured: 2.3 % frozen (at any thrust limit below 1, 99.9 %)
    worst, _ = replay(law0, events)
    worst.check()


# ------------------------------------------------------------------------------------------------ every option
def _initial_v_norms2(sc, veh) -> tuple[float, float]:
    """``tr(V̂ᵀV̂)`` of the seeded initial V̂1, V̂2 the scenario's law starts with (the seed alone sets them)."""
    law = make_controller("mlnn", model_of(veh), 1.0 / sc.rate_hz, sc.controller, seed=sc.seed)
    return float(np.vdot(law.nn1.V, law.nn1.V)), float(np.vdot(law.nn2.V, law.nn2.V))


VARIANTS = {
    # name: (scenario, vehicle change, the mlnn's [controller.mlnn] overrides); all through thrusters
    "paper-form": ("paper-helix", None, {"command_filter": False}),  # and the pipeline's freeze: adapt off, no ξ
    "no-attitude-feedback": ("paper-helix", None, {"attitude_gain": [0.0, 0.0]}),
    "tanh": ("paper-helix", None, {"nn1": {"activation": "tanh"}, "nn2": {"activation": "tanh"}}),
    "rbf": ("paper-helix", None, {"nn1": {"activation": "rbf"}, "nn2": {"activation": "rbf"}}),
    "e-modification": ("paper-helix", None, {"nn1": {"leakage": "e", "leakage_gain": 0.05},
                                             "nn2": {"leakage": "e", "leakage_gain": 0.5}}),
    "no-leakage": ("paper-helix", None, {"nn1": {"leakage": "none"}, "nn2": {"leakage_gain": 0.0}}),
    # ‖x1‖ = 1.045–1.067 and ‖x2‖ = 1.2–6.7 (median 6.65) on this run: ϑ strictly between 0 and 1 most of the
    # time; small ζ keep the robust terms from shaking the loop
    "switching": ("paper-helix", None, {"nn1": {"a1": 1.0, "a2": 1.1, "zeta": [5.0, 5.0, 5.0]},
                                        "nn2": {"a1": 6.0, "a2": 7.0, "zeta": [2.0, 2.0, 2.0]}}),
    # bounds the weights reach within the run (W: measured ‖Ŵ1‖ 0.35 → 6.6, ‖Ŵ2‖ → 0.44 without them; V̂1: 5 %
    # above its seeded tr(V̂ᵀV̂), V̂2: 10⁻⁵ below it (projected at construction), filled in by _variant_recording)
    "projection": ("paper-helix", None, {"nn1": {"w_max": 1.0}, "nn2": {"w_max": 0.01}}),
    "passive-roll": ("bluerov-helix", {"passive_dofs": ("roll",)}, {}),
}


@functools.lru_cache(maxsize=None)
def _variant_recording(name: str, seconds: float = 10.0):
    scenario, veh_change, over = VARIANTS[name]
    sc = load_scenario(scenario)
    veh = load_vehicle(sc.vehicle)
    if veh_change:
        veh = dataclasses.replace(veh, **veh_change)
    over = copy.deepcopy(over)
    if name == "projection":
        v1, v2 = _initial_v_norms2(sc, veh)
        over["nn1"]["v_max"] = v1 * 1.05
        over["nn2"]["v_max"] = v2 * 0.99999
    controller = {k: dict(v) for k, v in sc.controller.items()}
    controller["mlnn"] = over
    sc = dataclasses.replace(sc, controller=controller)
    return record(sc, "mlnn", seconds, vehicle=veh, actuators="thrusters")


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_every_option_of_the_law(variant):
    """Each option on the inputs of a closed-loop run flying it, with the recorded wrench error dropped (None)
    and adaptation off in alternate blocks of 150 steps."""
    law0, events = _variant_recording(variant)
    steps = steps_of(events)
    assert len(steps) == 1000
    evs = []
    for k, (_, est, ref, adapt, we) in enumerate(steps):
        phase = (k // 150) % 4
        evs.append(("step", est, ref, adapt and phase != 3, None if phase == 1 else we))
    worst, diags = replay(law0, evs)
    worst.check()
    th = np.array([(d.theta1, d.theta2) for d in diags])
    if variant == "switching":  # the smooth switch and the robust term in use, both networks
        assert ((th > 0.0) & (th < 1.0)).mean(axis=0).min() > 0.1  # measured: 30 % (ϑ1), 22 % (ϑ2)
    else:
        assert (th == 1.0).all()
    if variant == "projection":  # each weight at its bound for a part of the run
        c = law0.cfg
        w = np.array([(d.w1_norm**2 / c.nn1.w_max, d.v1_norm**2 / c.nn1.v_max, d.w2_norm**2 / c.nn2.w_max,
                       d.v2_norm**2 / c.nn2.v_max) for d in diags])
        at_bound = (w > 1.0 - 1e-9).mean(axis=0)
        assert at_bound[:3].min() > 0.1 and at_bound[3] > 0.0  # measured: 50 %, 54 %, 38 %, 0.4 % (V̂2 shrinks)


def test_gain_scale_set_gains_and_reset_signals_mid_run():
    """The live changes on both laws at the same steps: the gain schedule's factors, a live set of every
    LIVE_FIELDS and LIVE_NN_FIELDS entry, a re-engage's reset, back to (1, 1)."""
    law0, events = recording("bluerov-helix", "mlnn", 10.0, actuators="thrusters")
    c = law0.cfg
    new = dataclasses.replace(
        c, lambda1=c.lambda1 * 1.1, lambda2=c.lambda2 * 0.8, lambda3=c.lambda3 * 1.2,
        rho=(c.rho[0] * 1.3, 0.01, -0.01), nu_k=60.0, v2d_max=(0.5, 0.6, 3.0), v2d_rate_max=(1.0, 2.0, 4.0),
        attitude_gain=(0.5, 2.0),
        nn1=dataclasses.replace(c.nn1, gamma_w=c.nn1.gamma_w * 2, gamma_v=c.nn1.gamma_v * 0.5, leakage_gain=0.01,
                                w_max=5e4, v_max=900.0),
        nn2=dataclasses.replace(c.nn2, gamma_w=c.nn2.gamma_w * 0.5, gamma_v=0.0, leakage_gain=0.0),
    )
    actions = {
        200: lambda law: law.set_gain_scale(0.7, 0.5),
        400: lambda law: law.set_gains(new),
        600: lambda law: law.set_gain_scale(0.9, 0.8),
        800: lambda law: law.reset_signals(),
        900: lambda law: law.set_gain_scale(1.0, 1.0),
    }
    worst, _ = replay(law0, events, actions)
    worst.check()


def test_refused_live_changes_leave_the_fast_law_as_it_was():
    law = FastNNLaw(PAPER_MODEL, default_law_config("mlnn"), 0.01)
    P = law.params.copy()
    with pytest.raises(ValueError):
        law.set_gains(dataclasses.replace(law.cfg, seed=3))
    with pytest.raises(ValueError):
        law.set_gain_scale(1.5, 1.0)
    assert np.array_equal(law.params, P) and law.gain_scale == (1.0, 1.0)


def test_non_finite_inputs_give_the_same_non_finite_outputs():
    """A NaN in the estimate: the same entries non-finite in both (no exception: the pipeline's fault path)."""
    _, events = recording("paper-helix", "mlnn", 10.0)
    law0 = make_controller("mlnn", PAPER_MODEL, 0.01)
    steps = steps_of(events)[:20]
    evs = list(steps)
    _, est, ref, _, we = steps[10]
    est = copy.deepcopy(est)
    est.v1[1] = np.nan
    evs[10] = ("step", est, ref, True, we)
    ref_law, fast_law = copy.deepcopy(law0), FastNNLaw.from_reference(copy.deepcopy(law0))
    worst = Worst()
    finite = []
    with np.errstate(all="ignore"):
        for _, e, r, a, w in evs:
            d_r, _ = compare_step(worst, ref_law, fast_law, e, r, a, w)  # asserts the same finiteness per field
            finite.append(bool(np.isfinite(d_r.f2_hat).all()))
    assert finite == [True] * 10 + [False] * 10  # the NaN reached the weights and stays, in both
    worst.check()


# ------------------------------------------------------------------------------------------------ drop-in
def test_make_controller_engine():
    for name in ("mlnn", "slnn-s", "slnn-l"):
        fast = make_controller(name, PAPER_MODEL, 0.01, seed=3, engine="fast")
        ref = make_controller(name, PAPER_MODEL, 0.01, seed=3)
        assert isinstance(fast, FastNNLaw) and fast.name == name and fast.cfg == ref.cfg
        for k in ("nn1", "nn2"):
            assert np.array_equal(getattr(fast, k).V, getattr(ref, k).V)
            assert np.array_equal(getattr(fast, k).W, getattr(ref, k).W)
    assert isinstance(make_controller("pid", PAPER_MODEL, 0.01, engine="fast"), CascadedPID)
    with pytest.raises(ValueError):
        make_controller("mlnn", PAPER_MODEL, 0.01, engine="turbo")


def test_the_drop_in_interface():
    ref = make_controller("mlnn", PAPER_MODEL, 0.01)
    fast = FastNNLaw.from_reference(ref)
    assert fast.model is not None and fast.dt == 0.01 and fast.passive_rates == ()
    assert fast.LIVE_FIELDS == NNBacksteppingLaw.LIVE_FIELDS
    # the constructor builds the same law as from_reference
    other = FastNNLaw(PAPER_MODEL, default_law_config("mlnn"), 0.01)
    assert np.array_equal(other.state, fast.state) and np.array_equal(other.params, fast.params)
    # no shared state with the reference it was built from
    ref.nn1.W += 1.0
    assert not np.array_equal(ref.nn1.W, fast.nn1.W)
    # the weights are views of the state; assigning writes into it (tests/test_closed_loop.py does so)
    fast.nn1.V = 2.0 * fast.nn1.V
    assert np.shares_memory(fast.nn1.V, fast.state)
    assert fast.weights_within_bounds()
    fast.nn2.W = np.full(fast.nn2.W.shape, 1e3)  # tr(ŴᵀŴ) = 33e6 > 1e5
    assert not fast.weights_within_bounds()
    # diagnostics: the dataclass's fields, a fresh array each step
    _, events = recording("paper-helix", "mlnn", 10.0)
    _, est, r, a, we = steps_of(events)[0]
    _, d1 = fast.step(est, r, a, we)
    e1 = d1.e1.copy()
    _, d2 = fast.step(est, r, a, we)
    assert isinstance(d1, LawDiagnostics) and isinstance(d1, FastLawDiagnostics)
    assert [f.name for f in dataclasses.fields(d1)] == list(FIELDS)
    assert np.array_equal(d1.e1, e1) and type(d1.theta1) is float
    assert dataclasses.asdict(d2).keys() == set(FIELDS)
    # a copy or an unpickled law (a campaign's worker) has its own state, and its weights are views of it
    for other in (copy.deepcopy(fast), pickle.loads(pickle.dumps(fast))):
        assert np.array_equal(other.state, fast.state) and other.cfg == fast.cfg and other.name == fast.name
        other.step(est, r, a, we)
        assert not np.array_equal(other.state, fast.state)
        assert np.shares_memory(other.nn2.V, other.state) and not np.shares_memory(other.nn2.V, fast.state)


def test_layout_sizes():
    law = make_controller("mlnn", PAPER_MODEL, 0.01)
    P = K.pack_params(law)
    S = K.pack_state(law, P)
    assert P.size == K.P_SIZE and S.size == K.state_size(P)
    c = law.cfg
    assert S.size == K.S_NN + 2 * ((c.nn1.n_in + 1) * c.nn1.n_hidden) + (c.nn1.n_hidden + 1) * 3 \
        + 2 * ((c.nn2.n_in + 1) * c.nn2.n_hidden) + (c.nn2.n_hidden + 1) * 3


# ------------------------------------------------------------------------------------------------ closed loop
def _fast_hook(t, x, pipe):
    if not isinstance(pipe.law, FastNNLaw):
        pipe.law = FastNNLaw.from_reference(pipe.law)


@pytest.mark.parametrize("scenario,kw", [("paper-helix", {}), ("bluerov2-helix", {"actuators": "thrusters"})],
                         ids=["paper-helix", "bluerov2-helix"])
def test_closed_loop_runs_agree(scenario, kw):
    """A run whose pipeline flies the fast law (swapped in by the hook before the first period) against the
    reference run: every summary number (but the wall time) and the logged e-norms, wrench, position error."""
    ref = simulate(scenario, "mlnn", duration_s=30.0, **kw)
    fast = simulate(scenario, "mlnn", duration_s=30.0, hook=_fast_hook, **kw)
    assert ref.diverged_at_s is None and fast.diverged_at_s is None
    a, b = ref.summary(), fast.summary()
    assert a.keys() == b.keys()
    numbers = 0
    for k, v in a.items():
        if k in ("wall_s", "rtf"):  # the machine's speed
            continue
        if isinstance(v, (bool, str)) or v is None:
            assert b[k] == v, k
        else:
            numbers += np.size(v)
            np.testing.assert_allclose(b[k], v, rtol=CLOSED_LOOP_RTOL, atol=0, err_msg=k)
    assert numbers >= 10
    for k in ("e_norms", "wrench", "pos_err"):
        x, y = ref.arrays[k], fast.arrays[k]
        assert x.shape == y.shape
        assert np.abs(y - x).max() <= CLOSED_LOOP_RTOL * np.abs(x).max(), k
