"""The compiled plant (auv/kernels.py, hil_plant/physics/kernels.py, hil_plant/physics/fast.py) against the
readable reference it compiles: auv/rigid_body.py, hil_plant/physics/{dynamics,disturbances,thrusters,sensors}.py,
mixers/curves.py and the offline simulator's loop (autopilot/sim/offline.py), which stay the oracle.

The bound is the last bit. The kernels do the reference's arithmetic in its order (numba without fastmath), and
where the reference calls numpy on small arrays they reproduce numpy's order: ``np.interp``'s formula, and the
BLAS products of the bank and the attitude noise as OpenBLAS's Haswell kernels sum them, which
tests/conftest.py pins on every x86-64 machine with AVX2 and FMA (autopilot/logs/numerics.py). Measured: every
output equal to the reference bit for bit, trajectories of 60 s included; equality is asserted on the bits
(signed zeros and NaN payloads included). A looser bound would mean nothing for the trajectories: the paper
plant flown open loop on a recorded command sequence is unstable, a 1-ulp change of the initial surge velocity
grew to 1.2e-5 m by 30 s and to 1 m at 39.7 s (measured), so any difference at all shows.

Where the BLAS kernels cannot be pinned (not x86-64 with AVX2 and FMA), the two products are compared within
their rounding (``_ROUNDING``, 4 ulp of the sum of |terms|) and the trajectory tests are skipped: there, a
last-bit difference per step is expected and grows as above.
"""
from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from autopilot.logs.numerics import can_pin
from autopilot.sim.offline import simulate
from auv import kernels as ak
from auv.config import load_scenario, load_vehicle
from auv.rigid_body import body_constants, hydro_constants
from auv.rigid_body import rates as ref_rates
from auv.rigid_body import rk4_step as ref_rb_rk4_step
from hil_plant.physics import kernels as pk
from hil_plant.physics.build import build_plant
from hil_plant.physics.disturbances import Table2Disturbance
from hil_plant.physics.dynamics import PlantParams
from hil_plant.physics.dynamics import rk4_step as ref_plant_rk4_step
from hil_plant.physics.fast import FastPlant
from hil_plant.physics.sensors import NoiseModel
from hil_plant.physics.sensors import measure as ref_measure
from hil_plant.physics.thrusters import ThrusterBank
from mixers.allocation import hover_wrench
from mixers.curves import CurveGroup, LinearCurve, get_curve

PINNED = can_pin()  # the conftest pinned OpenBLAS's Haswell kernels: the BLAS order is the one modelled
HYPOTHESIS = settings(derandomize=True, deadline=None, database=None, max_examples=150)
_ROUNDING = 4 * np.finfo(float).eps


def _bits(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=float).view(np.uint64)


def assert_bits(fast, ref) -> None:
    """Equal to the bit (signed zeros too)."""
    f, r = np.asarray(fast, float), np.asarray(ref, float)
    assert f.shape == r.shape
    assert np.array_equal(_bits(f), _bits(r)), f"max |diff| {np.max(np.abs(f - r))}\nfast {f}\nref  {r}"


def assert_blas(fast, ref, terms_scale) -> None:
    """A BLAS product: to the bit when pinned, else within its rounding (``terms_scale``: Σ |terms| per entry)."""
    if PINNED:
        assert_bits(fast, ref)
    else:
        assert np.all(np.abs(np.asarray(fast) - np.asarray(ref)) <= _ROUNDING * np.asarray(terms_scale) + 1e-300)


# ------------------------------------------------------------------------------ strategies

_f = st.floats
POS = _f(-200.0, 200.0)
QC = _f(-1.0, 1.0)
VEL = _f(-3.0, 3.0)
RATE = _f(-2.0, 2.0)


@st.composite
def states(draw):
    """13 floats: any position, any non-degenerate quaternion (not unit: the model normalises), velocities."""
    q = [draw(QC) for _ in range(4)]
    assume(math.sqrt(sum(c * c for c in q)) > 1e-3)
    return np.array([draw(POS) for _ in range(3)] + q + [draw(VEL) for _ in range(3)] + [draw(RATE) for _ in range(3)])


WRENCH = st.lists(_f(-600.0, 600.0), min_size=6, max_size=6).map(np.array)
FORCES = st.lists(_f(-60.0, 60.0), min_size=6, max_size=6).map(np.array)
TIME = _f(0.0, 700.0)
DT = st.sampled_from([0.01, 0.005, 0.001, 0.02, 0.0125])

PAPER = load_vehicle("paper")
BLUEROV = load_vehicle("bluerov")
HEAVY = load_vehicle("bluerov2-heavy")


def _params(profile: str, current=(0.0, 0.0, 0.0), veh=BLUEROV) -> PlantParams:
    return PlantParams(M=veh.M, I=veh.I, weight_N=veh.weight_N, buoyancy_N=veh.buoyancy_N, profile=profile,
                       linear_damping=veh.linear_damping, quadratic_damping=veh.quadratic_damping, cob_m=veh.cob_m,
                       current_ned_mps=current)


PLANT_PARAMS = {
    "paper": _params("paper", veh=PAPER),
    "realistic": _params("realistic"),
    "realistic-current": _params("realistic", (0.3, -0.2, 0.05)),
}


# ------------------------------------------------------------------------------ the rigid body (auv/kernels.py)

@pytest.mark.parametrize("profile", sorted(PLANT_PARAMS))
@HYPOTHESIS
@given(s=states(), w=WRENCH, d=FORCES, with_d=st.booleans())
def test_rigid_body_rates_are_the_references(profile, s, w, d, with_d):
    p = PLANT_PARAMS[profile]
    rb = pk.rigid_body_params_of(p)
    out = np.zeros(13)
    ak.rates(s, w, d, with_d, rb, out)
    forces = (lambda *a: tuple(d.tolist())) if with_d else None
    assert_bits(out, ref_rates(s.tolist(), *w.tolist(), 0.0, p._body, p._hydro, forces))


@pytest.mark.parametrize("profile", sorted(PLANT_PARAMS))
@HYPOTHESIS
@given(s=states(), w=WRENCH, d=FORCES, with_d=st.booleans(), dt=DT)
def test_rigid_body_rk4_step_is_the_references(profile, s, w, d, with_d, dt):
    """The delay predictor's case: forces held over the step (or none)."""
    p = PLANT_PARAMS[profile]
    rb = pk.rigid_body_params_of(p)
    out, work = np.zeros(13), np.zeros((5, 13))
    ak.rk4_step(s, w, d, with_d, dt, rb, work, out)
    forces = (lambda *a: tuple(d.tolist())) if with_d else None
    ref = ref_rb_rk4_step(s.tolist(), *w.tolist(), 0.0, dt, p._body, p._hydro, forces)
    assert_bits(out, ref)
    ak.rk4_step(s, w, d, with_d, dt, rb, work, s)  # in place
    assert_bits(s, ref)


def test_rigid_body_params_layout_is_the_reference_tuples():
    p = PLANT_PARAMS["realistic-current"]
    rb = pk.rigid_body_params_of(p)
    assert rb.shape == (ak.RB_SIZE,) and rb[ak.RB_HYDRO] == 1.0
    assert_bits(rb[0:7], body_constants(p.M, p.I, p.net_weight_N))
    assert_bits(rb[ak.RB_CURRENT:], hydro_constants(p.current_ned_mps, p.linear_damping, p.quadratic_damping,
                                                    p.buoyancy_N, p.cob_m))
    assert rb[ak.RB_CURRENT + 1] == -0.2 and rb[ak.RB_NB] == -p.buoyancy_N
    assert pk.rigid_body_params_of(PLANT_PARAMS["paper"])[ak.RB_HYDRO] == 0.0


# ------------------------------------------------------------------------------ Table 2 and the plant's RK4

@HYPOTHESIS
@given(v=st.lists(_f(-5.0, 5.0), min_size=6, max_size=6), t=TIME, scale=st.sampled_from([1.0, 0.2, 0.37]))
def test_table2_forces_are_the_references(v, t, scale):
    dist = Table2Disturbance(scale)
    out = np.zeros(6)
    pk.table2_forces(*v, t, pk.dist_params(dist), pk.trig_state(), out)
    assert_bits(out, dist.forces(*v, t))


@pytest.mark.parametrize("profile", sorted(PLANT_PARAMS))
@HYPOTHESIS
@given(x=states(), w=WRENCH, t=TIME, dt=DT, table2=st.booleans())
def test_plant_rk4_step_is_the_references(profile, x, w, t, dt, table2):
    """Table 2 evaluated per RK4 stage (its velocity and time), as hil_plant.physics.dynamics.rk4_step does."""
    p = PLANT_PARAMS[profile]
    dist = Table2Disturbance(0.5) if table2 else None
    out = np.zeros(13)
    pk.plant_rk4_step(x, w, t, dt, pk.rigid_body_params_of(p), pk.dist_params(dist), pk.trig_state(),
                      np.zeros((6, 13)), out)
    assert_bits(out, ref_plant_rk4_step(x, w, t, dt, p, dist))


def test_a_zero_quaternion_fails_as_the_reference_fails():
    """The simulator counts these exceptions as divergence: the compiled path raises the same ones."""
    x = np.zeros(13)
    p = PLANT_PARAMS["paper"]
    with pytest.raises(ZeroDivisionError):
        ref_plant_rk4_step(x, np.zeros(6), 0.0, 0.01, p, None)
    with pytest.raises(ZeroDivisionError):
        pk.plant_rk4_step(x, np.zeros(6), 0.0, 0.01, pk.rigid_body_params_of(p), pk.dist_params(None),
                          pk.trig_state(), np.zeros((6, 13)), np.zeros(13))
    with pytest.raises(ValueError):
        ref_measure(x, NoiseModel(), np.random.default_rng(0))
    fp = FastPlant.from_plant(build_plant(load_scenario("paper-helix"), thrusters=False))
    fp.x = x
    with pytest.raises(ValueError):
        fp.measure()
    assert pk.measure(np.full(13, np.nan), pk.noise_params(NoiseModel()), np.zeros(12), np.zeros(pk.MEAS_SIZE)) == 1


# ------------------------------------------------------------------------------ curves and the bank

def _replace_all(thrusters, **kw):
    return [dataclasses.replace(t, **kw) for t in thrusters]


def _mixed(thrusters):
    """Three groups: T200 at 12 V below its capability, the 16 V table, and linear with odd limits."""
    out = []
    for i, t in enumerate(thrusters):
        if i % 3 == 0:
            out.append(dataclasses.replace(t, curve="t200_12v", max_forward_N=30.0, max_reverse_N=25.0))
        elif i % 3 == 1:
            out.append(dataclasses.replace(t, curve="t200_16v", max_forward_N=51.4, max_reverse_N=39.9))
        else:
            out.append(dataclasses.replace(t, curve="linear", max_forward_N=120.0, max_reverse_N=80.0,
                                           time_constant_s=0.0))
    return out


BANKS = {
    "paper-linear-weak-dead": (PAPER.thrusters, [1.0, 0.0, 0.7, 1.0, 1.0, 1.3]),
    "bluerov-t200-16v": (BLUEROV.thrusters, None),
    "bluerov-t200-12v-dead": (_replace_all(BLUEROV.thrusters, curve="t200_12v", max_forward_N=36.4,
                                           max_reverse_N=28.5), [1.0, 1.0, 0.0, 1.0, 0.5, 1.0]),
    "mixed-curves": (_mixed(BLUEROV.thrusters), [0.9, 1.0, 1.1, 1.0, 0.0, 1.0]),
    "heavy-8": (HEAVY.thrusters, None),
    "heavy-7": (HEAVY.thrusters[:7], None),  # an odd count: the BLAS kernels' one-row path in the trim
}


def _bank(name) -> ThrusterBank:
    thrusters, gains = BANKS[name]
    return ThrusterBank(thrusters, gains)


SPECIAL = [0.0, -0.0, math.inf, -math.inf, math.nan, 1e-300, -1e-300, 1e300]


def _thrust_values(draw, bank, n):
    out = []
    for i in range(n):
        lim = max(bank.upper[i], -bank.lower[i])
        out.append(draw(st.one_of(_f(-1.3 * lim, 1.3 * lim), st.sampled_from(SPECIAL + [bank.upper[i], bank.lower[i]]),
                                  _f(-0.2, 0.2))))  # near the dead band
    return np.array(out)


@functools.cache
def _one_thruster(curve: str):
    """A curve (linear with odd limits, 12 V below its capability, 16 V) and the ``bp`` of a bank of one."""
    c = LinearCurve(137.5, 95.25) if curve == "linear" else get_curve(
        curve, max_forward_N=30.0 if curve == "t200_12v" else None)
    t = dataclasses.replace(PAPER.thrusters[0], curve=curve, max_forward_N=c.max_forward_N,
                            max_reverse_N=c.max_reverse_N)
    return c, pk.bank_params(ThrusterBank([t]))


@pytest.mark.parametrize("curve", ["linear", "t200_12v", "t200_16v"])
@settings(derandomize=True, deadline=None, database=None, max_examples=300)
@given(data=st.data())
def test_curve_conversions_are_the_references(curve, data):
    """thrust → normalised and normalised → thrust of one thruster, incl. non-finite, the dead band and the
    limits (the table's PWM points themselves among them)."""
    c, bp = _one_thruster(curve)
    lim = max(c.max_forward_N, c.max_reverse_N)
    f = data.draw(st.one_of(_f(-1.3 * lim, 1.3 * lim), _f(-0.3, 0.3), st.sampled_from(SPECIAL)))
    assert_bits(pk.thrust_to_normalised(bp, 0, f), c.thrust_to_normalised(float(f)))
    grid = [(p - 1500.0) / 400.0 for p in getattr(c, "fit_pwm_us", [1100.0, 1500.0, 1900.0])]
    u = data.draw(st.one_of(_f(-1.2, 1.2), st.sampled_from(SPECIAL + grid)))
    assert_bits(pk.normalised_to_thrust(bp, 0, u), c.normalised_to_thrust(float(u)))


@pytest.mark.parametrize("name", sorted(BANKS))
@settings(derandomize=True, deadline=None, database=None, max_examples=60)
@given(data=st.data())
def test_bank_is_the_references(name, data):
    """set_thrust (curve, dead band), set_normalised, step (the lag, the mean wrench through E and the gains),
    wrench, stop and trim, in a random sequence from a random thrust, on the same bank."""
    ref = _bank(name)
    n = len(ref.thrusters)
    bp = pk.bank_params(ref)
    ref.thrust_N = _thrust_values(data.draw, ref, n)
    ref.thrust_N = np.where(np.isfinite(ref.thrust_N), np.clip(ref.thrust_N, ref.lower, ref.upper), 0.0)
    bs = pk.bank_state(ref)
    E_abs = np.abs(ref.E)
    for _ in range(data.draw(st.integers(3, 8))):
        op = data.draw(st.sampled_from(["thrust", "normalised", "step", "step", "stop", "trim", "wrench"]))
        if op == "thrust":
            f = _thrust_values(data.draw, ref, n)
            ref.set_thrust(f)
            pk.bank_set_thrust(bp, bs, f)
        elif op == "normalised":
            u = np.array([data.draw(st.one_of(_f(-1.2, 1.2), st.sampled_from(SPECIAL))) for _ in range(n)])
            ref.set_normalised(u)
            pk.bank_set_normalised(bp, bs, u)
        elif op == "stop":
            ref.stop()
            pk.bank_stop(bp, bs)
        elif op == "trim":
            w = np.array([data.draw(st.one_of(_f(-500.0, 500.0), st.just(math.nan))) for _ in range(6)])
            f = np.zeros(n)
            pk.bank_trim(bp, bs, w, f)
            pinv = np.linalg.pinv(ref.E * ref.gains)
            want = ref.trim(w)
            if np.isnan(w).any():  # NaN goes through the clip as numpy's does (all rows: pinv is dense)
                assert np.all(np.isnan(f) == np.isnan(want))
                assert_bits(f[~np.isnan(f)], want[~np.isnan(want)])
            else:
                assert_blas(f, want, np.abs(pinv) @ np.abs(w))
        else:
            w = np.zeros(6)
            if op == "step":
                dt = data.draw(DT)
                ref_w = ref.step(dt)
                pk.bank_step(bp, bs, dt, w)
            else:
                ref_w = ref.wrench()
                pk.bank_wrench(bp, bs, w)
            assert_blas(w, ref_w, E_abs @ np.abs(ref.gains * np.maximum(np.abs(ref.thrust_N), 1e3)))
        for fast, want in ((bs[0:n], ref.thrust_N), (bs[n:2 * n], ref.target_N)):
            assert np.all(np.isnan(fast) == np.isnan(want))  # NaN after a NaN trim, where the reference has it
            assert_bits(fast[~np.isnan(fast)], want[~np.isnan(want)])


def test_fast_plant_refuses_commands_of_the_wrong_size():
    """The kernels index without bounds checks: the Python methods check the shapes."""
    fp = FastPlant.from_plant(build_plant(load_scenario("paper-helix")))
    for call in (lambda: fp.set_thrust(np.zeros(5)), lambda: fp.set_normalised(np.zeros(7)),
                 lambda: fp.step_period(0.0, thrust_N=np.zeros(4)), lambda: fp.trim(np.zeros(5)),
                 lambda: fp.substep(0.0, 0.01, np.zeros(5))):
        with pytest.raises(ValueError, match="expected shape"):
            call()
    ideal = FastPlant.from_plant(build_plant(load_scenario("paper-helix"), thrusters=False))
    with pytest.raises(ValueError, match="shape"):
        ideal.step_wrench(0.0, np.zeros(6))
    with pytest.raises(RuntimeError, match="no thrusters"):
        ideal.set_thrust(np.zeros(6))


def test_a_curve_without_a_compiled_form_is_refused():
    """Another curve class, or one that overrides a conversion, would silently differ: refused by name."""
    class Bent(LinearCurve):
        def thrust_to_normalised(self, thrust_N):
            return super().thrust_to_normalised(thrust_N) * 0.5

    bank = _bank("paper-linear-weak-dead")
    bank._groups = [CurveGroup(Bent(250.0, 250.0), np.arange(6))]
    with pytest.raises(NotImplementedError, match="overrides thrust_to_normalised"):
        pk.bank_params(bank)


@pytest.mark.parametrize("lag", [0, 1, 3])
def test_delay_line_is_the_simulators_pending_list(lag):
    rng = np.random.default_rng(lag)
    ring, state, out = np.zeros((lag, 4)), np.zeros(2), np.zeros(4)
    pending = []
    for _ in range(12):
        cmd = rng.standard_normal(4)
        pending.append(cmd.copy())
        want = pending.pop(0) if len(pending) > lag else None
        got = pk.delay_line_push(ring, state, cmd, out)
        assert got == (want is not None)
        if want is not None:
            assert_bits(out, want)


# ------------------------------------------------------------------------------ BLAS order

@pytest.mark.skipif(not PINNED, reason="OpenBLAS's Haswell kernels are not pinned on this machine")
@pytest.mark.parametrize("rows", [1, 2, 3, 4, 5, 6, 7, 8, 9])
def test_blas_matvec_sums_as_numpy_does(rows):
    """The model of ``A @ x`` the bank's wrench and trim rest on, on every shape up to 9 × 10."""
    rng = np.random.default_rng(rows)
    for cols in range(1, 11):
        for _ in range(40):
            A = rng.standard_normal((rows, cols)) * rng.uniform(0.01, 100.0)
            x = rng.standard_normal(cols) * rng.uniform(0.01, 100.0)
            out = np.zeros(rows)
            pk.blas_matvec(A.ravel(), 0, rows, cols, x, out)
            assert_bits(out, A @ x)


@pytest.mark.skipif(not PINNED, reason="OpenBLAS's Haswell kernels are not pinned on this machine")
def test_blas_mat3_multiplies_as_numpy_does():
    rng = np.random.default_rng(3)
    for _ in range(500):
        A, B = rng.standard_normal((3, 3)), rng.standard_normal((3, 3))
        out = np.zeros(9)
        pk.blas_mat3(A.ravel(), B.ravel(), out)
        assert_bits(out, (A @ B).ravel())


# ------------------------------------------------------------------------------ sensors

def test_a_block_of_normals_is_the_per_sample_draws():
    """numpy's Generator: one ``standard_normal((k, 12))`` gives the numbers of ``k`` calls of 12, in order (what
    lets the fast path pre-draw the reference's stream)."""
    for seed in (0, 1, 4, 12345):
        a, b = np.random.default_rng(seed), np.random.default_rng(seed)
        block = a.standard_normal((500, 12))
        calls = np.array([b.standard_normal(12) for _ in range(500)])
        assert_bits(block, calls)
        assert_bits(a.standard_normal(7), b.standard_normal(7))  # and the generators are left in step


NOISES = [NoiseModel(), NoiseModel(0.02, 0.005, 0.002, 0.0), NoiseModel(0.0, 0.0, 0.0, 0.01),
          NoiseModel(0.1, 0.0, 0.03, 0.004)]


@pytest.mark.parametrize("noise", NOISES, ids=["zero", "bluerov", "attitude-only", "all"])
@settings(derandomize=True, deadline=None, database=None, max_examples=40)
@given(xs=st.lists(states(), min_size=1, max_size=6), seed=st.integers(0, 2**32 - 1))
def test_measurements_are_the_references_and_draw_the_same_stream(noise, xs, seed):
    """FastPlant.measure against sensors.measure on a generator of the same seed, sample after sample (the
    attitude noise's R · R(δ) included); afterwards both generators are at the same point of the stream (the
    fast one a block ahead, so compared through the block it holds)."""
    fp = FastPlant.from_plant(build_plant(load_scenario("paper-helix"), thrusters=False))
    fp.noise, fp.noise_is_zero, fp.rng = pk.noise_params(noise), noise.is_zero, np.random.default_rng(seed)
    rng = np.random.default_rng(seed)
    for x in xs:
        fp.x = x
        m, r = fp.measure(), ref_measure(x, noise, rng)
        for a, b in ((m.eta1, r.eta1), (m.v1, r.v1), (m.v2, r.v2)):
            assert_bits(a, b)
        if noise.attitude_rad:
            assert_blas(m.R, r.R, np.ones((3, 3)))
        else:
            assert_bits(m.R, r.R)
    if not noise.is_zero:  # the next sample of each is the same draw
        assert_bits(fp._z[fp._zi], rng.standard_normal(12))


# ------------------------------------------------------------------------------ whole runs

def _record(sc, actuators: str, duration_s: float):
    """A closed-loop run of the offline simulator (the reference plant): the true state at each period, the
    command it then sent (the law's wrench, or the thrust), and the measurement the law got."""
    xs, cmds, meas = [], [], []

    def hook(t, x, pipe):
        xs.append(x.copy())
        if not cmds and not hasattr(pipe, "_recording"):
            step = pipe.step

            def recording(t, eta1, R, v1, v2):
                meas.append(np.concatenate([eta1, np.ravel(R), v1, v2]))
                out = step(t, eta1, R, v1, v2)
                cmds.append(np.array(out.wrench if actuators == "ideal" else out.thrust_N, dtype=float))
                return out

            pipe.step = recording
            pipe._recording = True

    res = simulate(sc, duration_s=duration_s, actuators=actuators, hook=hook, record=False)
    assert res.diverged_at_s is None
    return np.array(xs), np.array(cmds), np.array(meas)


def _bluerov_current_dead_delay():
    """bluerov-helix (realistic plant, T200 at 16 V, 2 substeps, noise) with a current, a dead and a weak heave
    thruster and 30 ms of command delay (3 periods through the delay line): it still flies (0.22 m)."""
    return dataclasses.replace(load_scenario("bluerov-helix"), current_ned_mps=(0.1, -0.05, 0.02),
                               plant_thruster_gains={"heave_rear_starboard": 0.0, "heave_front_port": 0.6},
                               plant_command_delay_s=0.03)


RUNS = {
    "paper-helix-ideal": (lambda: load_scenario("paper-helix"), "ideal", 60.0),
    "paper-mismatch-thrusters": (lambda: load_scenario("paper-mismatch"), "thrusters", 60.0),
    "bluerov-current-dead-delay": (_bluerov_current_dead_delay, "thrusters", 60.0),
    "bluerov2-heavy-8-thrusters": (lambda: load_scenario("bluerov2-heavy-helix"), "thrusters", 20.0),
}


@pytest.fixture(scope="module", params=sorted(RUNS))
def recorded(request):
    make, actuators, duration = RUNS[request.param]
    sc = make()
    return (sc, actuators) + _record(sc, actuators, duration)


@pytest.mark.skipif(not PINNED, reason="unpinned BLAS: last-bit differences grow in the unstable open loop")
def test_open_loop_trajectories_and_noise_stream_are_the_simulators(recorded):
    """The command sequence a closed-loop run sent, applied open loop to the fast plant from the same start:
    every period's true state is the simulator's (the reference plant under those commands) and every
    measurement is the one the law got (the noise stream, drawn in blocks, identical). 60 s (20 s for the
    8-thruster vehicle): paper profile ideal, paper profile through linear thrusters with a weak one and a
    heavier plant, realistic profile with a current, a dead thruster and a command delay, 8 T200s."""
    sc, actuators, xs, cmds, meas = recorded
    fp = FastPlant.from_plant(build_plant(sc, thrusters=actuators == "thrusters"))
    got_x, got_m = np.empty_like(xs), np.empty_like(meas)
    for k in range(len(cmds)):
        t = k * fp.dt
        got_x[k] = fp.x
        m = fp.measure()
        got_m[k] = np.concatenate([m.eta1, m.R.ravel(), m.v1, m.v2])
        if actuators == "ideal":
            fp.step_period(t, wrench=cmds[k])
        else:
            fp.step_period(t, thrust_N=cmds[k])
    assert np.sum(np.linalg.norm(np.diff(xs[:, 0:3], axis=0), axis=1)) > 3.0  # it went somewhere (>= 0.2 m/s)
    assert_bits(got_x, xs)
    assert_bits(got_m, meas)


@pytest.mark.parametrize("name", ["paper-helix", "paper-helix-noise", "paper-far-1", "paper-mismatch",
                                  "bluerov-helix", "bluerov-helix-delay", "bluerov2-helix", "bluerov2-heavy-helix"])
@pytest.mark.parametrize("thrusters", [False, True], ids=["ideal", "thrusters"])
def test_every_shipped_scenario_builds_and_steps_as_the_reference(name, thrusters):
    """FastPlant.from_plant on every scenario's plant: a second at the hover trim (or the weight held by the
    wrench) with small seeded changes, through the lockstep server's calls (set_normalised, step_thrusters,
    stop) and the real-time server's (substep), against the reference objects."""
    sc = load_scenario(name)
    ref, fp = build_plant(sc, thrusters=thrusters), FastPlant.from_plant(build_plant(sc, thrusters=thrusters))
    rng = np.random.default_rng(7)
    x, sub = ref.x, sc.plant_substeps
    hdt = ref.dt / sub
    if ref.bank is not None:  # the trim thrust as a wire command
        u_trim = np.zeros(len(ref.bank.thrusters))
        for curve, ix in ref.bank._groups:
            u_trim[ix] = curve.thrust_to_normalised(ref.bank.thrust_N[ix])
    for k in range(100):
        t = k * ref.dt
        r, m = ref_measure(x, ref.noise, ref.rng), fp.measure()
        assert_bits(np.concatenate([m.eta1, m.R.ravel(), m.v1, m.v2]),
                    np.concatenate([r.eta1, r.R.ravel(), r.v1, r.v2]))
        if ref.bank is None:
            w5 = np.array([0.0, -ref.params.net_weight_N, 0.0, 0.0, 0.0]) + rng.standard_normal(5)
            wl = w5.tolist()
            for j in range(sub):
                x = ref_plant_rk4_step(x, (wl[0], 0.0, wl[1], wl[2], wl[3], wl[4]), t + j * hdt, hdt, ref.params,
                                       ref.dist)
            fp.step_wrench(t, w5)
        elif k % 25 == 24:
            ref.bank.stop()
            fp.stop()
            x = ref_plant_rk4_step(x, ref.bank.step(ref.dt), t, ref.dt, ref.params, ref.dist)
            fp.substep(t, ref.dt)
        else:
            u = u_trim + rng.uniform(-0.02, 0.02, u_trim.size)
            ref.bank.set_normalised(u)
            fp.set_normalised(u)
            for j in range(sub):
                x = ref_plant_rk4_step(x, ref.bank.step(hdt), t + j * hdt, hdt, ref.params, ref.dist)
            fp.step_thrusters(t)
        assert_blas(fp.x, x, np.abs(x) + 1.0)
        if ref.bank is not None:
            assert_blas(fp.thrust_N, ref.bank.thrust_N, np.abs(ref.bank.thrust_N) + 1.0)


def test_the_trimmed_start_is_the_references():
    """build_plant trims the bank to hold the net weight; the fast bank starts there, and its own trim agrees."""
    for name in ("paper-helix", "paper-mismatch", "bluerov2-heavy-helix"):
        plant = build_plant(load_scenario(name))
        fp = FastPlant.from_plant(plant)
        assert_bits(fp.thrust_N, plant.bank.thrust_N)
        assert np.any(fp.thrust_N != 0.0)
        f = fp.trim(hover_wrench(plant.params.net_weight_N))
        assert_bits(f, plant.bank.trim(hover_wrench(plant.params.net_weight_N)))
