"""The first design: λ1, λ2, λ3 and ρ1 from the vehicle's model, the rate, the thrusters' lag and the delay.

The rule (docs/tuning.md has it with the numbers for the built-in vehicles), innermost loop first, each loop's
bandwidth the pole the design gives it (docs/design.md §8.2: ``λ3/I``, ``λ2/M²``, ``λ1/M``):

1. **Rate loops** (λ3): the sampled rate loop ``I ω̇ = f`` behind the thrusters' lag, its deadbeat compensation
   and ``n`` whole periods of delay the predictor does not cancel, has the characteristic polynomial
   ``z^{n+2} − z^{n+1} + g (z + 1)/2`` in ``g = λ3 dt / I`` (``z^{n+1} − z^n + g`` without a lag; the closed form
   :mod:`autopilot.core.stability` is checked against). Its critical gain ``g*(n)`` (2 at n = 0, 0.83 at n = 1:
   :func:`critical_gain`) over a design gain margin of 5 gives ``ω3 = g*(n) / (5 dt)`` and ``λ3 = ω3 · min I``
   over the closed rate loops. 5 is the schedule's 2 (``MIN_GAIN_MARGIN``, which every candidate must keep)
   times 2.5 for what the linear model leaves out: the deadbeat inverse saturating, the yaw moment's share of
   the surge thrusters, the sensor noise λ3 passes to the thrusters. Measured on bluerov-helix (60 s): at a
   margin of 2.5 (λ3 = 22.4) the thrusters saturated 67 % of the time and the vehicle left the path (1.45 m); at
   5 (λ3 = 11.2) it flew at 0.063 m. ``n`` counts the delay the predictor misses: the spread, plus the delay
   itself when the scenario's predictor horizon is fixed elsewhere.
2. **Velocity loops** (λ2): a cascade's inner loop a ``separation`` (5) faster than the loop it serves. The
   sway velocity is flown through the yaw rate (the underactuated axis, design.md §4.3), and surge and heave
   through the thrusters, whose lag ``τ`` sets a bandwidth ``1/τ`` the deadbeat inverse holds only while nothing
   saturates: ``ω2 = min(ω3, 1/τ) / 5``, ``λ2 = ω2 · M_y²`` (the sway axis, the one behind the rate loop).
   The closed form of step 1 with the translation loops' velocity gain ``(λ1 + λ2/M)/M`` caps it again (never
   binding at these separations).
3. **Position loop** (λ1): ``ω1 = ω2 / 2`` (``position_ratio`` 0.5), ``λ1 = ω1 · M_y``. The backstepping cancels
   the e1–e2 coupling in its Lyapunov function (design.md §4.2), but not the underactuated axis' path-following
   dynamics, which no loop of the analysis models: on paper-helix (60 s) ``ω1 = ω2`` diverged at 54 s where
   ``ω1 = ω2/2`` flew at 0.025 m. The price is the floor ``M_x ρ1/λ1``, which grows as ``ω2/ω1``: bluerov-helix
   flies ``ω1 = ω2`` at 0.063 m and the rule's ``ω2/2`` at 0.124 m; the search (:mod:`autopilot.tune.search`) is
   what finds how far a vehicle's position loop can go.
4. **ρ1**, the largest of three: the yaw-rate command's noise ``K σ_v̂ ≤ 0.02 rad/s`` with
   ``K = λ2/(M_x M_y ρ1)`` the gain from a sway velocity error to the yaw-rate command near the path (design.md
   §4.3) and ``σ_v̂`` the velocity estimate's noise (the scenario's sensor noise through its filter:
   :func:`velocity_noise_std`; 0.02 rad/s is the noise of bluerov-helix's gains, 2.3 % saturated; ten times
   that saturated its thrusters all the time, the scenario's comment); ``2 (M_y − M_x) U / M_x``, which keeps
   the sway loop's ``A12 = M_y U − M_x (ρ1 + U)`` at least half of ``−M_x ρ1`` at the path speed ``U``
   (stability.py's sway loop: A12 → 0 takes the yaw rate's authority); and 0.05 m/s (the shipped 0.048, where
   ``Θ D² Θᵀ`` is well conditioned: on paper-helix ρ1 = 0.02 with the shipped λ's saturated 61 % of the time).

The design is then checked by the stability analysis (:func:`autopilot.tune.margins.check_margins`, every loop
at the delay range with its gain doubled). Where the closed forms miss (no lag compensation, a slow TD filter),
the gains are lowered by the schedule's own factors (:func:`autopilot.core.schedule.schedule`) and
:attr:`Design.backed_off` says so.

Not covered, as in the analysis: saturation, the NNs' adaptation, and the slow path-following modes of the
underactuated axis (step 3). Pure: no clock, no I/O.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from auv.config import NoiseLevels
from autopilot.core.estimator import FilterConfig
from autopilot.core.schedule import MIN_GAIN_MARGIN, ScheduleRequest, schedule
from autopilot.core.td import td_matrices
from autopilot.tune.context import LoopContext
from autopilot.tune.gains import Gains
from autopilot.tune.margins import check_margins

__all__ = ["DesignRules", "Design", "first_design", "critical_gain", "velocity_noise_std", "residual_periods",
           "inside_margin"]


@dataclass(frozen=True)
class DesignRules:
    """The constants of the rule (module docstring).

    Attributes
    ----------
    margin : the gain margin every loop must keep (the schedule's, 2): the gate's.
    rate_margin : the gain margin the rate loops are designed at (step 1).
    separation : how much faster the velocity loop's inner loops are than it (step 2).
    position_ratio : the position loop's bandwidth over the velocity loop's (step 3).
    yaw_rate_noise_radps : the yaw-rate command noise allowed (rad/s, one standard deviation; step 4).
    rho_min : the smallest ρ1 (m/s; step 4).
    """

    margin: float = MIN_GAIN_MARGIN
    rate_margin: float = 5.0
    separation: float = 5.0
    position_ratio: float = 0.5
    yaw_rate_noise_radps: float = 0.02
    rho_min: float = 0.05


@dataclass(frozen=True)
class Design:
    """A first design and how it was reached.

    Attributes
    ----------
    gains : the design's gains.
    bandwidth_radps : ``{"rate", "velocity", "position"}``: ω3, ω2, ω1 as designed (rad/s; before a back-off).
    residual_periods : ``n`` of step 1.
    critical_gain : ``g*(n)``.
    velocity_noise_mps : σ_v̂ of step 4 (m/s).
    rho_terms : ``{"noise", "speed", "min"}``: the three candidates of step 4 (m/s).
    floor_m : ``M_x ρ1/λ1`` (m).
    backed_off : ``(k2, k3)`` the schedule lowered λ2, λ3 by, or None when the rule's gains kept the margin.
    margin_ok : the analysis' verdict on ``gains`` (after any back-off).
    notes : what bound each step.
    """

    gains: Gains
    bandwidth_radps: dict
    residual_periods: int
    critical_gain: float
    velocity_noise_mps: float
    rho_terms: dict
    floor_m: float
    backed_off: tuple[float, float] | None
    margin_ok: bool
    notes: tuple[str, ...] = field(default_factory=tuple)

    def as_dict(self) -> dict:
        return {"gains": self.gains.as_dict(), "bandwidth_radps": dict(self.bandwidth_radps),
                "residual_periods": self.residual_periods, "critical_gain": self.critical_gain,
                "velocity_noise_mps": self.velocity_noise_mps, "rho_terms": dict(self.rho_terms),
                "floor_m": self.floor_m, "backed_off": list(self.backed_off) if self.backed_off else None,
                "margin_ok": self.margin_ok, "notes": list(self.notes)}


def _radius(poly: np.ndarray) -> float:
    return float(np.max(np.abs(np.roots(poly))))


def _rate_poly(g: float, n: int, lagged: bool) -> np.ndarray:
    """``z^{n+2} − z^{n+1} + g(z + 1)/2`` (lag compensated) or ``z^{n+1} − z^n + g`` (no lag), highest power first."""
    if lagged:
        p = np.zeros(n + 3)
        p[0], p[1] = 1.0, -1.0
        p[-2] += 0.5 * g
        p[-1] += 0.5 * g
    else:
        p = np.zeros(n + 2)
        p[0], p[1] = 1.0, -1.0
        p[-1] += g
    return p


def critical_gain(n: int, lagged: bool = True, iters: int = 60) -> float:
    """The loop gain ``g = λ dt / I`` at which the sampled rate loop of step 1 reaches the unit circle.

    Parameters
    ----------
    n : whole periods of delay not cancelled by the predictor (≥ 0).
    lagged : the thrusters' first-order lag is there and compensated by its deadbeat inverse (the trapezoid
        form); False: no lag (ideal actuators).
    """
    if n < 0:
        raise ValueError(f"n must be >= 0 (got {n})")
    lo, hi = 0.0, 4.0
    while _radius(_rate_poly(hi, n, lagged)) < 1.0:  # never: every such loop has a finite critical gain
        hi *= 2.0
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _radius(_rate_poly(mid, n, lagged)) < 1.0 else (lo, mid)
    return lo


def residual_periods(ctx: LoopContext) -> int:
    """The whole periods of delay the predictor misses at the worst end of the range (rounded up)."""
    t = ctx.timing
    miss = abs(t.delay_s - t.predictor_s) + max(0.0, ctx.spread_s)
    return int(math.ceil(miss / t.dt - 1e-9))


def _steady_gain(F: np.ndarray, H: np.ndarray, Q: np.ndarray, R: np.ndarray, iters: int = 20000) -> np.ndarray:
    """The Kalman filter's steady-state gain (Riccati iteration)."""
    P = np.eye(F.shape[0])
    K = np.zeros((F.shape[0], H.shape[0]))
    for _ in range(iters):
        Pp = F @ P @ F.T + Q
        K_new = Pp @ H.T @ np.linalg.inv(H @ Pp @ H.T + R)
        P = (np.eye(F.shape[0]) - K_new @ H) @ Pp
        if np.abs(K_new - K).max() <= 1e-14 * (1.0 + np.abs(K_new).max()):
            break
        K = K_new
    return K_new


def _stationary(A: np.ndarray, BWB: np.ndarray, iters: int = 200000) -> np.ndarray:
    """``Σ = A Σ Aᵀ + BWB`` (a stable A; fixed-point iteration)."""
    S = BWB.copy()
    for _ in range(iters):
        S_new = A @ S @ A.T + BWB
        if np.abs(S_new - S).max() <= 1e-15 * (1.0 + np.abs(S_new).max()):
            return S_new
        S = S_new
    return S


def velocity_noise_std(flt: FilterConfig, noise: NoiseLevels, dt: float) -> float:
    """The standard deviation of the velocity estimate's noise (m/s): the scenario's white sensor noise (position
    ``noise.position_m``, velocity ``noise.velocity_mps``) through the measurement filter at steady state.

    ``kalman``: the constant-velocity filter of :mod:`autopilot.core.estimator` on (position, velocity), its
    steady-state gain from its own ``r_eta1``, ``r_v1``, ``q_v1``, fed the actual noise; ``td``: the velocity's
    tracking differentiator (bandwidth ``k_v1``); ``none``: the sensor's.
    """
    sp, sv = float(noise.position_m), float(noise.velocity_mps)
    if sp == 0.0 and sv == 0.0:
        return 0.0
    if flt.kind == "kalman":
        F = np.array([[1.0, dt], [0.0, 1.0]])
        Q = flt.q_v1 * np.array([[0.25 * dt ** 4, 0.5 * dt ** 3], [0.5 * dt ** 3, dt * dt]])
        H = np.eye(2)
        K = _steady_gain(F, H, Q, np.diag([flt.r_eta1 ** 2, flt.r_v1 ** 2]))
        A = (np.eye(2) - K @ H) @ F  # x̂⁺ = A x̂ + K z: the estimate's response to the measurement noise
        S = _stationary(A, K @ np.diag([sp * sp, sv * sv]) @ K.T)
        return float(math.sqrt(max(S[1, 1], 0.0)))
    if flt.kind == "td":
        phi, gam = td_matrices(flt.k_v1, dt)
        S = _stationary(phi, np.outer(gam, gam) * sv * sv)
        return float(math.sqrt(max(S[0, 0], 0.0)))
    return sv


def first_design(ctx: LoopContext, noise: NoiseLevels, rules: DesignRules = DesignRules()) -> Design:
    """The first design for the loops of ``ctx`` with the scenario's sensor ``noise`` (module docstring).

    Returns
    -------
    Design
    """
    b, t = ctx.base, ctx.timing
    Mx, My = float(b.M[0]), float(b.M[1])
    rate_axes = [i for i, loop in enumerate(("rate p", "rate q", "rate r")) if loop in b.closed_loops()]
    I_min = min(float(b.I[i]) for i in rate_axes)
    lagged = t.lag_s > 0.0
    n = residual_periods(ctx)
    g_star = critical_gain(n, lagged)
    g_design = g_star / rules.rate_margin
    notes = []
    # 1. rate
    w3 = g_design / t.dt
    lam3 = w3 * I_min
    notes.append(f"rate: g*({n}) = {g_star:.3f}, ω3 = g*/({rules.rate_margin:g}·dt) = {w3:.3g} rad/s, "
                 f"λ3 = ω3·min I = {lam3:.4g}")
    # 2. velocity
    w_act = 1.0 / t.lag_s if lagged else math.inf
    w2 = min(w3, w_act) / rules.separation
    notes.append(f"velocity: ω2 = min(ω3 {w3:.3g}, 1/τ {w_act:.3g}) / {rules.separation:g} = {w2:.3g} rad/s "
                 f"({'the thrusters' if w_act < w3 else 'the rate loop'} bound)")
    # 3. position
    w1 = rules.position_ratio * w2
    lam1 = w1 * My
    lam2 = w2 * My * My
    M_min = float(min(b.M[0], b.M[2]))
    g_v = (lam1 + lam2 / M_min) / M_min * t.dt  # the translation loops' sampled velocity gain (step 2's cap)
    if g_v > g_design:
        k = g_design / g_v
        lam1, lam2 = lam1 * k, lam2 * k
        w1, w2 = w1 * k, w2 * k
        notes.append(f"velocity: capped ×{k:.3g} by the translation loops' sampled gain")
    notes.append(f"position: ω1 = {rules.position_ratio:g}·ω2 = {w1:.3g} rad/s, λ1 = ω1·M_y = {lam1:.4g}; "
                 f"λ2 = ω2·M_y² = {lam2:.4g}")
    # 4. rho
    sv = velocity_noise_std(ctx.filter, noise, t.dt)
    U = float(b.speed_mps)
    terms = {"noise": lam2 * sv / (Mx * My * rules.yaw_rate_noise_radps),
             "speed": max(0.0, 2.0 * (My - Mx) * U / Mx),
             "min": rules.rho_min}
    rho1 = max(terms.values())
    which = max(terms, key=terms.get)
    notes.append(f"rho: max(noise {terms['noise']:.3g}, speed {terms['speed']:.3g}, min {terms['min']:.3g}) = "
                 f"{rho1:.3g} m/s ({which}; σ_v̂ = {sv:.3g} m/s)")
    g = Gains(lambda1=lam1, lambda2=lam2, lambda3=lam3, rho1=rho1, rho_rest=(0.0, 0.0)).rounded(3)
    g, backed, why, ok = inside_margin(ctx, g, rules.margin)
    if backed is not None:
        g = g.rounded(3)
        ok = check_margins(ctx, g, rules.margin).ok
    if backed is not None:
        notes.append(f"backed off: {why}; the schedule's k2 = {backed[0]:.3g}, k3 = {backed[1]:.3g}")
    return Design(gains=g, bandwidth_radps={"rate": w3, "velocity": w2, "position": w1}, residual_periods=n,
                  critical_gain=g_star, velocity_noise_mps=sv, rho_terms=terms, floor_m=g.floor_m(Mx),
                  backed_off=backed, margin_ok=ok, notes=tuple(notes))


def inside_margin(ctx: LoopContext, g: Gains, margin: float = MIN_GAIN_MARGIN
                  ) -> tuple[Gains, tuple[float, float] | None, str, bool]:
    """``g`` if every loop keeps ``margin`` (:func:`~autopilot.tune.margins.check_margins`), else ``g`` with λ2 and
    λ3 lowered by the factors the gain schedule finds (:func:`autopilot.core.schedule.schedule`: what the pipeline
    would fly ``g`` at).

    Returns
    -------
    (gains, (k2, k3) or None, the first failure's reason or "", whether the result keeps the margin)
    """
    check = check_margins(ctx, g, margin)
    if check.ok:
        return g, None, "", True
    req = ScheduleRequest(ctx.loop_gains(g), ctx.timing, ctx.filter, spread_s=ctx.spread_s,
                          min_gain_margin=margin, command_filter=ctx.command_filter)
    res = schedule(req)
    out = g.replace(lambda2=g.lambda2 * res.k2, lambda3=g.lambda3 * res.k3)
    return out, (res.k2, res.k3), check.reason, check_margins(ctx, out, margin).ok
