"""Stability of the sampled control loops under delay: spectral radius, gain and delay margins per loop.

The law's error dynamics are designed in continuous time (paper §3; docs/design.md §4). Run at a fixed
rate, behind a thruster lag, a measurement filter and a delay, each loop becomes a discrete linear system
whose stability is decided by the spectral radius of its one-period map. This module builds that map for
the loops of the law, linearised where it matters, and measures it.

Loops (body FRD, SI; each a linear model, NN estimates held constant, no saturation):

``rate p``, ``rate q``, ``rate r``
    ``I ω̇ = f``, ``τ_a ḟ = u(t − d) − f``; the law ``f_d = −λ3 ω̂`` (e3 with v2d = 0); gain ``λ3``.
    With the law's roll/pitch attitude feedback (``attitude_gain`` k > 0, rate p and q;
    autopilot/core/law.py): the tilt ``φ̇ = ω`` is a state too, measured unfiltered (the attitude passes
    the measurement filter) and predicted with the rate; the demand ``ω_d = −k φ̂`` goes through the command
    filter (bandwidth ``ν_k``, derivative state ν), and ``f_d = −λ3 (ω̂ − ω_dc) + I ν`` (eq. 49 along one
    axis). Continuous poles near ``−k`` and ``−λ3/I``. Gain ``λ3`` (k held).
``surge``, ``heave``
    ``ṗ = v``, ``M v̇ = f`` (lagged, delayed); ``e1 = p̂``, ``e2 = v̂ + λ1 e1/M``,
    ``f_d = −λ1 v̂ − λ2 e2/M − e1/M`` (the bracket of eq. 29 along one axis); gains ``λ1`` (position) and
    ``λ2`` (velocity). Continuous poles ``−λ1/M`` and ``−λ2/M²`` (0.59 and 10 rad/s on paper-helix).
``sway-yaw``
    The underactuated axis: straight flight at the path speed ``U`` along world x, lateral error ``y``,
    heading error ``ψ``, body sway ``v``, yaw rate ``r``::

        ẏ = U ψ + v,  ψ̇ = r,  M_y v̇ = −M_x U r,  I_z ṙ = f_N (lagged, delayed)

    The law (eqs. 8–49 linearised): ``e1_y = y − ψ Δx`` (``Δx = M_x ρ1/λ1``, the surge floor),
    ``c_y = −U ψ``, ``e2_y = v̂ − c_y + λ1 e1_y/M_y``, the yaw-rate demand ``r_d = −bracket_y / A12`` with
    ``A12 = M_y U − M_x (ρ1 + U)`` (the weighted right inverse sends sway demand to yaw rate), the command
    filter on ``r_d`` (bandwidth ``ν_k``, its derivative state is ν), and
    ``f_N = −λ3 (r̂ − r_dc) − A12 M_y e2_y + I_z ν``. Gains ``λ3`` and ``λ2``.

Every loop includes, as the pipeline runs them (autopilot/pipeline.py): the measurement filter (tracking
differentiators with the exact discretisation of :func:`autopilot.core.td.td_matrices`, or the steady-state
gains of the Kalman filters of :mod:`autopilot.core.estimator`), the state predictor over ``predictor_s``
(:mod:`autopilot.core.predictor`, exact for these linear models), the deadbeat lag compensation
(:mod:`autopilot.core.actuator`) and a loop delay ``d = n·dt + δ`` (sensor age at use plus command to
output): over ``[t_k, t_k + δ)`` the command of period ``k − n − 1`` acts, then that of ``k − n``. The plant
between samples is integrated exactly (matrix exponential).

Measures per loop:

* ``radius``: spectral radius of the one-period map (< 1: stable);
* ``gain_margin``: the factor by which the loop's gain may grow before ``radius`` reaches 1;
* ``delay_margin_s``: the extra delay (predictor unchanged) the loop takes before ``radius`` reaches 1.

Checked against the closed form of the rate loop (``z^{n+2} − z^{n+1} + g(z + 1)/2`` with ``g = λ3 dt/I`` and
the deadbeat lag compensation, unfiltered; stable for ``g < 0.83`` at n = 1) and against the simulator's
divergence (tests/test_stability.py). Pure: no clock, no I/O.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace

import numpy as np

from autopilot.core.actuator import lag_mean_factor
from autopilot.core.estimator import FilterConfig
from autopilot.core.td import td_matrices

__all__ = ["LoopTiming", "LoopGains", "LoopReport", "analyse", "loop_radius", "LOOPS", "PASSIVE_LOOP"]

LOOPS = ("rate p", "rate q", "rate r", "surge", "heave", "sway")

PASSIVE_LOOP = {"roll": "rate p", "pitch": "rate q"}
"""A passive DOF (``LoopGains.passive_dofs``) → the rate loop the law does not close about it. Its radius is
reported as 0 (no loop: the axis is the vehicle's own, stable by its restoring moment, which the vehicle file's
loader requires), so a margin on it never limits the gain schedule, and :func:`analyse` leaves it out. The
sway-yaw loop is unchanged by a passive roll (its model has no roll rate: the design's yaw-rate path)."""


@dataclass(frozen=True)
class LoopTiming:
    """When things happen in the loop (s).

    Attributes
    ----------
    dt : control period.
    delay_s : total loop delay: the age of the measurement when the law uses it plus the time from the
        command leaving to the thrusters taking it (0 in lockstep: the plant steps on each answer).
    lag_s : thruster first-order time constant (0: none).
    predictor_s : horizon of the state predictor (0: off).
    lag_compensation : the inverse of the lag is on (the pipeline's default).
    lag_inverse : κ, the fraction of the gap between the lag model's thrust and the desired one the inverse
        closes per period (:class:`autopilot.core.actuator.LagCompensator`): 1 the deadbeat inverse, smaller a
        softer one (the thrust reaches the desired value over several periods).
    predict_impulse : the predictor integrates the thrust the lag model says each command in flight delivers
        over each step (its ramp, :func:`lag_mean_factor`), not the end value held (the form before
        2026-12; lockstep hid the difference: see hil_plant/physics/thrusters.py).
    """

    dt: float
    delay_s: float = 0.0
    lag_s: float = 0.0
    predictor_s: float = 0.0
    lag_compensation: bool = True
    predict_impulse: bool = True
    lag_inverse: float = 1.0


@dataclass(frozen=True)
class LoopGains:
    """What the loops need of the vehicle and the law (SI; the law's own model, not the plant's).

    Attributes
    ----------
    M, I : (3,) mass (incl. added mass, kg) and inertia (kg·m²) diagonals.
    lambda1, lambda2, lambda3 : the law's gains.
    rho1 : ρ1 (m/s).
    nu_k : bandwidth of the ν differentiator / command filter on v2d (rad/s).
    speed_mps : the path speed ``U`` the sway-yaw loop is linearised at.
    damping : (6,) the plant's linear damping per DOF (X_u, Y_v, Z_w, K_p, M_q, N_r; N/(m/s), N·m/(rad/s)),
        quadratic damping linearised at the operating point (surge at ``U``): the vehicle file's, when the
        plant has them; the law's own model (and the predictor) has none.
    attitude_gain : (2,) the law's roll/pitch attitude feedback ``(k_φ, k_θ)`` (1/s; ``LawConfig.attitude_gain``);
        ``(0, 0)``: the rate loops without it (the paper's law).
    passive_dofs : ``"roll"`` and/or ``"pitch"``: rotations the law leaves to the vehicle's restoring moment (the
        vehicle file's ``passive_dofs``, ``VehicleModel.passive_dofs``): their rate loop (``rate p``, ``rate q``)
        is not closed, so there is nothing to analyse (see :data:`PASSIVE_LOOP`).
    """

    M: tuple[float, float, float]
    I: tuple[float, float, float]
    lambda1: float
    lambda2: float
    lambda3: float
    rho1: float
    nu_k: float
    speed_mps: float
    damping: tuple[float, float, float, float, float, float] = (0.0,) * 6
    attitude_gain: tuple[float, float] = (0.0, 0.0)
    passive_dofs: tuple[str, ...] = ()

    def closed_loops(self, loops: tuple[str, ...] | None = None) -> tuple[str, ...]:
        """``loops`` (default :data:`LOOPS`) without the rate loops of the passive DOFs."""
        skip = {PASSIVE_LOOP[d] for d in self.passive_dofs}
        return tuple(loop for loop in (LOOPS if loops is None else loops) if loop not in skip)


@dataclass
class LoopReport:
    """One loop's measures (see the module docstring)."""

    loop: str
    radius: float
    gain_margin: float
    delay_margin_s: float
    gain: str  # which gain ``gain_margin`` multiplies

    @property
    def stable(self) -> bool:
        return self.radius < 1.0


# ----------------------------------------------------------------------------- pieces


def _expm(A: np.ndarray) -> np.ndarray:
    """Matrix exponential (scaling and squaring with a Taylor series; small matrices)."""
    n = A.shape[0]
    norm = float(np.abs(A).sum(axis=1).max()) if n else 0.0
    s = max(0, int(math.ceil(math.log2(norm))) + 1) if norm > 0.5 else 0
    X = A / (2.0**s)
    term = np.eye(n)
    out = np.eye(n)
    for k in range(1, 20):
        term = term @ X / k
        out = out + term
    for _ in range(s):
        out = out @ out
    return out


def _zoh(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """``x(t + h) = Φ x(t) + Γ u`` for ``ẋ = A x + B u`` with ``u`` held over ``h``."""
    n, m = A.shape[0], B.shape[1]
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = A * h
    aug[:n, n:] = B * h
    E = _expm(aug)
    return E[:n, :n], E[:n, n:]


def _split(delay_s: float, dt: float) -> tuple[int, float]:
    """``delay = n·dt + δ`` with ``0 ≤ δ < dt``."""
    n = int(math.floor(delay_s / dt + 1e-9))
    rest = delay_s - n * dt
    return n, (rest if rest > 1e-9 * dt else 0.0)


@functools.lru_cache(maxsize=64)
def _kalman_gain_cached(dt: float, q: float, r_p: float, r_v: float, pair: bool) -> np.ndarray:
    F, Q = _cv(dt, q)
    if pair:
        H, R = np.eye(2), np.diag([r_p * r_p, r_v * r_v])
    else:
        H, R = np.array([[1.0, 0.0]]), np.array([[r_p * r_p]])
    K = _kalman_gain(F, H, Q, R)
    K.setflags(write=False)
    return K


def _kalman_gain(F: np.ndarray, H: np.ndarray, Q: np.ndarray, R: np.ndarray, iters: int = 5000) -> np.ndarray:
    """Steady-state gain of the filter ``x' = F x; x⁺ = x' + K (z − H x')`` (Riccati iteration)."""
    P = np.eye(F.shape[0])
    K = np.zeros((F.shape[0], H.shape[0]))
    for _ in range(iters):
        Pp = F @ P @ F.T + Q
        S = H @ Pp @ H.T + R
        K_new = Pp @ H.T @ np.linalg.inv(S)
        P = (np.eye(F.shape[0]) - K_new @ H) @ Pp
        if np.abs(K_new - K).max() <= 1e-13 * (1.0 + np.abs(K_new).max()):
            return K_new
        K = K_new
    return K


def _cv(dt: float, q: float) -> tuple[np.ndarray, np.ndarray]:
    """One axis of the estimator's constant-velocity model (the same F and Q as autopilot/core/estimator.py)."""
    F = np.array([[1.0, dt], [0.0, 1.0]])
    Q = q * np.array([[0.25 * dt**4, 0.5 * dt**3], [0.5 * dt**3, dt * dt]])  # filterpy's Q_discrete_white_noise(2)
    return F, Q


class _State:
    """Named linear state variables, each an array over a batch of basis vectors (columns of the map)."""

    def __init__(self, names_sizes: list[tuple[str, int]]):
        self.layout = names_sizes
        self.n = sum(s for _, s in names_sizes)

    def basis(self) -> dict[str, np.ndarray]:
        eye = np.eye(self.n)
        out, i = {}, 0
        for name, size in self.layout:
            out[name] = eye[i:i + size].copy()  # (size, n): row j is the variable's j-th entry over the batch
            i += size
        return out

    def stack(self, x: dict[str, np.ndarray]) -> np.ndarray:
        return np.vstack([x[name] for name, _ in self.layout])


class _Filter:
    """A linear measurement filter of one signal group: state update and output, in batch form."""

    def __init__(self, kind: str, dt: float, k: float = 0.0, r_p: float = 0.0, r_v: float = 0.0, q: float = 0.0,
                 measures_rate: bool = False, pair: bool = False):
        self.kind = kind
        self.pair = pair  # Kalman on (position, velocity) measurements; else one signal
        if kind == "td":
            phi, gam = td_matrices(k, dt)
            self.phi, self.gam = phi, gam
            self.size = 2
        elif kind == "kalman":
            self.F = _cv(dt, q)[0]
            self.H = np.eye(2) if pair else np.array([[1.0, 0.0]])
            self.K = _kalman_gain_cached(dt, q, r_p, r_v, pair)
            self.size = 2
        else:
            self.size = 0

    def step(self, s: np.ndarray | None, z: list[np.ndarray]) -> tuple[np.ndarray | None, list[np.ndarray]]:
        """New state and the filtered outputs for measurement(s) ``z`` (TD / single: one; pair: two)."""
        if self.kind == "td":
            s_new = self.phi @ s + np.outer(self.gam, z[0])
            return s_new, [s_new[0]]
        if self.kind == "kalman":
            pred = self.F @ s
            Z = np.vstack(z)
            s_new = pred + self.K @ (Z - self.H @ pred)
            return s_new, ([s_new[0], s_new[1]] if self.pair else [s_new[0]])
        return None, list(z)


# ----------------------------------------------------------------------------- loops


def _alpha(lag_s: float, dt: float) -> float:
    return 1.0 if lag_s <= 0.0 else 1.0 - math.exp(-dt / lag_s)


def _plant_with_lag(A: np.ndarray, B: np.ndarray, lag_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Augment ``ẋ = A x + B f`` with the thruster lag ``τ ḟ = u − f`` (state [x, f], input u)."""
    if lag_s <= 0.0:
        return A, B
    n = A.shape[0]
    Aa = np.zeros((n + 1, n + 1))
    Aa[:n, :n] = A
    Aa[:n, n:] = B
    Aa[n, n] = -1.0 / lag_s
    Ba = np.zeros((n + 1, 1))
    Ba[n, 0] = 1.0 / lag_s
    return Aa, Ba


class _Loop:
    """A single-input loop: continuous plant, sampled measurement, filters, predictor, law, lag compensation."""

    def __init__(self, A: np.ndarray, B: np.ndarray, timing: LoopTiming, filters: dict[str, _Filter],
                 pred_model: tuple[np.ndarray, np.ndarray] | None):
        dt = timing.dt
        self.timing = timing
        self.n_plant = A.shape[0]
        self.Ap, self.Bp = _plant_with_lag(A, B, timing.lag_s)  # the thrusters lag, compensated or not
        self.np_ = self.Ap.shape[0]
        self.alpha = _alpha(timing.lag_s, dt) if timing.lag_compensation else 1.0
        self.kappa = float(timing.lag_inverse)
        self.has_lag_state = timing.lag_s > 0.0
        self.n_delay, self.delta = _split(timing.delay_s, dt)
        # plant over the two segments of a period (inputs: the older and the newer command in flight)
        self.seg = []
        if self.delta > 0.0:
            self.seg.append(_zoh(self.Ap, self.Bp, self.delta))
        self.seg.append(_zoh(self.Ap, self.Bp, dt - self.delta))
        self.filters = filters
        # predictor over its horizon: steps δ_p then whole periods, the achieved input held per step
        self.pn, self.pdelta = _split(timing.predictor_s, dt)
        self.p_steps = ([self.pdelta] if self.pdelta > 0.0 else []) + [dt] * self.pn
        self.pred = [] if pred_model is None else [_zoh(pred_model[0], pred_model[1], h) for h in self.p_steps]
        layout = [("plant", self.np_), ("fifo", self.n_delay + 1)]
        for name, f in filters.items():
            if f.size:
                layout.append((f"filt:{name}", f.size))
        if self.has_lag_state and timing.lag_compensation:
            layout.append(("fhat", 1))
        if self.pred:
            layout.append(("pfifo", len(self.pred)))  # f_d of each command in flight (the lag model's end value)
            if timing.predict_impulse and "fhat" in dict(layout):
                layout.append(("pf0", len(self.pred)))  # and the lag model's thrust when it was sent
        # the predictor's per-step inputs: the mean thrust over the last δ of the oldest command's period,
        # then over whole periods (lag_mean_factor; 1 = the end value held, as without predict_impulse)
        self.p_factors = [lag_mean_factor(timing.lag_s, dt, h) for h in self.p_steps]
        self.state = _State(layout)

    def measure(self, x: np.ndarray) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def law(self, est: dict[str, np.ndarray]) -> np.ndarray:
        raise NotImplementedError

    def filter_step(self, X: dict, meas: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def one_period(self) -> np.ndarray:
        X = self.state.basis()
        x = X["plant"]
        meas = self.measure(x)
        est = self.filter_step(X, meas)
        if self.pred:  # predict the estimated plant state over the commands in flight
            s = np.vstack([est[k] for k in self.pred_keys])
            f0s = X["pf0"] if "pf0" in X else X["pfifo"]
            for (Phi, Gam), fd, f0, m in zip(self.pred, X["pfifo"], f0s, self.p_factors):
                f = f0 + (fd - f0) * m if "pf0" in X else fd
                s = Phi @ s + Gam @ f[None, :]
            est = dict(est, **{k: s[i] for i, k in enumerate(self.pred_keys)})
        f_des = self.law(est)
        f_end = f_des  # the lag model's thrust at the end of the period
        if "fhat" in X:  # the inverse: f̂⁺ = f̂ + κ (f_d − f̂), u = f̂ + (f̂⁺ − f̂)/α (deadbeat at κ = 1: f̂⁺ = f_d)
            f0 = X["fhat"][0]
            if self.kappa == 1.0:
                u = f0 + (f_des - f0) / self.alpha
            else:
                f_end = f0 + self.kappa * (f_des - f0)
                u = f0 + (f_end - f0) / self.alpha
            X["fhat"] = f_end[None, :]
        else:
            u = f_des
            f0 = f_des
        fifo = np.vstack([X["fifo"], u[None, :]])  # [u_{k−n−1} … u_{k−1}, u_k]
        if self.delta > 0.0:
            (P1, G1), (P2, G2) = self.seg
            x = P1 @ x + G1 @ fifo[0][None, :]
            x = P2 @ x + G2 @ fifo[1][None, :]
        else:
            (P2, G2), = self.seg
            x = P2 @ x + G2 @ fifo[1][None, :]
        X["plant"] = x
        X["fifo"] = fifo[1:]
        if self.pred:
            X["pfifo"] = np.vstack([X["pfifo"][1:], f_end[None, :]])
            if "pf0" in X:
                X["pf0"] = np.vstack([X["pf0"][1:], f0[None, :]])
        return self.state.stack(X)

    structural_unit_modes = 0
    """Eigenvalues at exactly 1 that the loop has by construction (a state it measures but does not close)."""

    def radius(self) -> float:
        if not self.state.n:
            return 0.0
        ev = np.linalg.eigvals(self.one_period())
        if self.structural_unit_modes:
            order = np.argsort(np.abs(ev - 1.0))
            drop = [i for i in order[: self.structural_unit_modes] if abs(ev[i] - 1.0) < 1e-7]
            ev = np.delete(ev, drop)
        return float(np.max(np.abs(ev))) if ev.size else 0.0


class _RateLoop(_Loop):
    """One body rate; with ``k_att > 0`` (rate p, q) also its tilt angle and the attitude feedback (module
    docstring)."""

    def __init__(self, I: float, lam3: float, timing: LoopTiming, flt: FilterConfig, damping: float = 0.0,
                 k_att: float = 0.0, nu_k: float = 100.0, command_filter: bool = True):
        dt = timing.dt
        if flt.kind == "td":
            f = _Filter("td", dt, k=flt.k_v2)
        elif flt.kind == "kalman":
            f = _Filter("kalman", dt, r_p=flt.r_v2, q=flt.q_v2)
        else:
            f = _Filter("none", dt)
        self.lam3, self.I, self.k_att, self.command_filter = lam3, I, k_att, command_filter
        if k_att > 0.0:  # state [φ, ω]: φ̇ = ω, I ω̇ = f − d ω
            A0 = np.array([[0.0, 1.0], [0.0, 0.0]])
            A = A0.copy()
            A[1, 1] = -damping / I
            B = np.array([[0.0], [1.0 / I]])
            self.pred_keys = ["a", "w"]
            fs = {"w": f, "cmd": _Filter("td", dt, k=nu_k)}  # ν differentiator / command filter on ω_d
            super().__init__(A, B, timing, fs, (A0, B) if timing.predictor_s > 0 else None)
            return
        A = np.array([[-damping / I]])
        B = np.array([[1.0 / I]])
        self.pred_keys = ["w"]
        super().__init__(A, B, timing, {"w": f}, (np.zeros((1, 1)), B) if timing.predictor_s > 0 else None)

    def measure(self, x):
        return {"a": x[0], "w": x[1]} if self.k_att > 0.0 else {"w": x[0]}

    def filter_step(self, X, meas):
        f = self.filters["w"]
        s = X.get("filt:w")
        s_new, out = f.step(s, [meas["w"]])
        if s_new is not None:
            X["filt:w"] = s_new
        self._X = X
        return {"a": meas["a"], "w": out[0]} if self.k_att > 0.0 else {"w": out[0]}

    def law(self, est):
        if self.k_att <= 0.0:
            return -self.lam3 * est["w"]
        w_d = -self.k_att * est["a"]
        X = self._X
        cmd = self.filters["cmd"]
        s = cmd.phi @ X["filt:cmd"] + np.outer(cmd.gam, w_d)
        X["filt:cmd"] = s
        w_dc, nu = (s[0], s[1]) if self.command_filter else (w_d, s[1])
        return -self.lam3 * (est["w"] - w_dc) + self.I * nu


class _TranslationLoop(_Loop):
    def __init__(self, M: float, lam1: float, lam2: float, timing: LoopTiming, flt: FilterConfig,
                 damping: float = 0.0):
        A0 = np.array([[0.0, 1.0], [0.0, 0.0]])
        A = A0.copy()
        A[1, 1] = -damping / M
        B = np.array([[0.0], [1.0 / M]])
        dt = timing.dt
        if flt.kind == "td":
            fs = {"p": _Filter("td", dt, k=flt.k_eta1), "v": _Filter("td", dt, k=flt.k_v1)}
        elif flt.kind == "kalman":
            fs = {"pv": _Filter("kalman", dt, r_p=flt.r_eta1, r_v=flt.r_v1, q=flt.q_v1, pair=True)}
        else:
            fs = {"p": _Filter("none", dt), "v": _Filter("none", dt)}
        self.M, self.lam1, self.lam2 = M, lam1, lam2
        self.pred_keys = ["p", "v"]
        super().__init__(A, B, timing, fs, (A0, B) if timing.predictor_s > 0 else None)

    def measure(self, x):
        return {"p": x[0], "v": x[1]}

    def filter_step(self, X, meas):
        out = {}
        if "pv" in self.filters:
            s_new, (p, v) = self.filters["pv"].step(X["filt:pv"], [meas["p"], meas["v"]])
            X["filt:pv"] = s_new
            return {"p": p, "v": v}
        for k in ("p", "v"):
            s_new, (y,) = self.filters[k].step(X.get(f"filt:{k}"), [meas[k]])
            if s_new is not None:
                X[f"filt:{k}"] = s_new
            out[k] = y
        return out

    def law(self, est):
        M, l1, l2 = self.M, self.lam1, self.lam2
        e1 = est["p"]
        e2 = est["v"] + l1 * e1 / M
        return -(l1 * est["v"] + l2 * e2 / M + e1 / M)


class _SwayLoop(_Loop):
    """The sway velocity error through the yaw-rate loop: state [e2_y, r] (+ lag); input the yaw moment.

    The design's error dynamics along y with the position loop open (docs/design.md §4):
    ``M_y ė2_y = A12 r`` (``A12 = M_y U − M_x (ρ1 + U)``: at the path speed the body's sway error follows the
    yaw rate), ``I_z ṙ = f_N``; the law ``r_d = −(λ2 e2_y / M_y) / A12``, the command filter on ``r_d`` (its
    derivative state is ν), ``f_N = −λ3 (r̂ − r_dc) − A12 M_y e2_y + I_z ν``. Ideal closed loop:
    ``M_y ė2_y = −λ2 e2_y / M_y + A12 e3``, the designed ``−λ2/M_y²``. The sway error is measured through the
    velocity filter, the yaw rate through the rate filter.
    """

    structural_unit_modes = 1  # a constant offset of p = ∫ e2_y dt: the position loop is open here

    def __init__(self, g: LoopGains, timing: LoopTiming, flt: FilterConfig, command_filter: bool = True):
        Mx, My, Iz, U = g.M[0], g.M[1], g.I[2], g.speed_mps
        self.A12 = My * U - Mx * (g.rho1 + U)
        # state [p, e2_y, r]: p = ∫ e2_y dt is what the position channel of the filter sees (not fed back)
        A0 = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, self.A12 / My], [0.0, 0.0, 0.0]])
        A = A0.copy()  # the plant adds its damping (the law's model has none)
        A[1, 1] = -g.damping[1] / My
        A[2, 2] = -g.damping[5] / Iz
        B = np.array([[0.0], [0.0], [1.0 / Iz]])
        dt = timing.dt
        if flt.kind == "td":
            fs = {"e": _Filter("td", dt, k=flt.k_v1), "r": _Filter("td", dt, k=flt.k_v2)}
        elif flt.kind == "kalman":
            fs = {"pe": _Filter("kalman", dt, r_p=flt.r_eta1, r_v=flt.r_v1, q=flt.q_v1, pair=True),
                  "r": _Filter("kalman", dt, r_p=flt.r_v2, q=flt.q_v2)}
        else:
            fs = {"e": _Filter("none", dt), "r": _Filter("none", dt)}
        fs["cmd"] = _Filter("td", dt, k=g.nu_k)  # ν differentiator / command filter on r_d (linear region)
        self.g, self.My, self.Iz = g, My, Iz
        self.command_filter = command_filter
        self.pred_keys = ["p", "e", "r"]
        super().__init__(A, B, timing, fs, (A0, B) if timing.predictor_s > 0 else None)

    def measure(self, x):
        return {"p": x[0], "e": x[1], "r": x[2]}

    def filter_step(self, X, meas):
        out = {"p": meas["p"]}
        keys = ("e", "r")
        if "pe" in self.filters:
            s_new, (out["p"], out["e"]) = self.filters["pe"].step(X["filt:pe"], [meas["p"], meas["e"]])
            X["filt:pe"] = s_new
            keys = ("r",)
        for k in keys:
            s_new, (val,) = self.filters[k].step(X.get(f"filt:{k}"), [meas[k]])
            if s_new is not None:
                X[f"filt:{k}"] = s_new
            out[k] = val
        self._X = X
        return out

    def law(self, est):
        g, My = self.g, self.My
        r_d = -(g.lambda2 * est["e"] / My) / self.A12
        X = self._X
        cmd = self.filters["cmd"]
        s = cmd.phi @ X["filt:cmd"] + np.outer(cmd.gam, r_d)
        X["filt:cmd"] = s
        r_dc, nu = (s[0], s[1]) if self.command_filter else (r_d, s[1])
        return -g.lambda3 * (est["r"] - r_dc) - self.A12 * My * est["e"] + self.Iz * nu


# ----------------------------------------------------------------------------- measures


def _build(loop: str, g: LoopGains, timing: LoopTiming, flt: FilterConfig, command_filter: bool) -> _Loop:
    if loop.startswith("rate "):
        i = "pqr".index(loop[-1])
        k_att = float(g.attitude_gain[i]) if i < 2 else 0.0
        return _RateLoop(g.I[i], g.lambda3, timing, flt, g.damping[3 + i], k_att, g.nu_k, command_filter)
    if loop in ("surge", "heave"):
        i = 0 if loop == "surge" else 2
        return _TranslationLoop(g.M[i], g.lambda1, g.lambda2, timing, flt, g.damping[i])
    if loop == "sway":
        return _SwayLoop(g, timing, flt, command_filter)
    raise ValueError(f"unknown loop {loop!r} (known: {', '.join(LOOPS)})")


def loop_radius(loop: str, g: LoopGains, timing: LoopTiming, flt: FilterConfig = FilterConfig("none"),
                command_filter: bool = True) -> float:
    """Spectral radius of ``loop``'s one-period map (< 1: stable); 0 for the rate loop of a passive DOF."""
    if g.passive_dofs and loop not in g.closed_loops((loop,)):
        return 0.0
    return _build(loop, g, timing, flt, command_filter).radius()


GAIN_OF = {"rate p": "lambda3", "rate q": "lambda3", "rate r": "lambda3", "surge": "lambda2", "heave": "lambda2",
           "sway": "lambda2"}
"""The gain a loop's margin multiplies (λ3 for the rate loops, λ2 for the velocity loops)."""


def _bisect(f, lo: float, hi: float, iters: int) -> float:
    """The boundary of ``f`` (True = stable) between ``lo`` (stable) and ``hi`` (unstable), geometric."""
    for _ in range(iters):
        mid = math.sqrt(lo * hi) if lo > 0 else 0.5 * (lo + hi)
        if f(mid):
            lo = mid
        else:
            hi = mid
    return lo


def gain_margin(loop: str, g: LoopGains, timing: LoopTiming, flt: FilterConfig, command_filter: bool = True,
                max_factor: float = 100.0, iters: int = 24) -> float:
    """Largest factor on the loop's gain (``GAIN_OF[loop]``) that keeps it stable (0 if unstable now)."""
    name = GAIN_OF[loop]

    def ok(k: float) -> bool:
        return loop_radius(loop, replace(g, **{name: getattr(g, name) * k}), timing, flt, command_filter) < 1.0

    if not ok(1.0):
        return 0.0
    if ok(max_factor):
        return math.inf
    return _bisect(ok, 1.0, max_factor, iters)


def delay_margin(loop: str, g: LoopGains, timing: LoopTiming, flt: FilterConfig, command_filter: bool = True,
                 max_extra_s: float = 0.5, resolution_s: float = 1e-4) -> float:
    """The extra loop delay (s, predictor unchanged) the loop takes before it goes unstable (0 if unstable)."""

    def ok(extra: float) -> bool:
        return loop_radius(loop, g, replace(timing, delay_s=timing.delay_s + extra), flt, command_filter) < 1.0

    if not ok(0.0):
        return 0.0
    if ok(max_extra_s):
        return math.inf
    lo, hi = 0.0, max_extra_s
    while hi - lo > resolution_s:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def analyse(g: LoopGains, timing: LoopTiming, flt: FilterConfig, command_filter: bool = True,
            loops: tuple[str, ...] = LOOPS) -> list[LoopReport]:
    """Radius, gain margin and delay margin of every loop (see the module docstring), the passive DOFs' rate
    loops left out (:data:`PASSIVE_LOOP`)."""
    out = []
    for loop in g.closed_loops(loops):
        r = loop_radius(loop, g, timing, flt, command_filter)
        gm = gain_margin(loop, g, timing, flt, command_filter) if r < 1.0 else 0.0
        dm = delay_margin(loop, g, timing, flt, command_filter) if r < 1.0 else 0.0
        out.append(LoopReport(loop, r, gm, dm, GAIN_OF[loop]))
    return out
