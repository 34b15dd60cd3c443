"""Cascaded PID baseline, built as ArduSub's position, velocity, attitude and rate controllers are.

The loops (NED world frame, body FRD, SI; docs/design.md §2)::

    position P ──► velocity PI (+ feed-forward η̇_d, η̈_d, net weight) ──► world force F
                                                      │ heading from F's line │ F on the body axes
    attitude P (√-shaped) ──► rate PI(D) ──► moment        yaw set-point ψ_sp     T_x, T_z

* **Position P → velocity set-point**: ``v_sp = η̇_d + kp e_p`` (``kp_pos`` horizontal, ``kp_depth``
  vertical, ``e_p = η_d − η1``), through ArduPilot's square-root controller (linear near zero, then the
  speed from which the vehicle can stop within ``e_p`` at the acceleration it has) and at most
  ``max_speed_correction_mps``: the feed-forward of the reference velocity is ``η̇_d``.
* **Velocity PI → acceleration → force**: ``a = η̈_d + kv (v_sp − v) + ki ∫(v_sp − v)`` (``kd_pos``,
  ``ki_pos`` horizontal; ``kv_depth``, ``ki_depth`` vertical), then the world force
  ``F = [M_x a_x, M_x a_y, M_z a_z − W]``: the net weight ``W = m g − b`` is fed forward (ArduSub's hover
  throttle), the integrator holds what the model lacks (in m/s², so it is a fraction of the vehicle's
  acceleration whatever its mass).
* **Heading from the force (the underactuated sway, as a BlueROV pilot flies it)**: the vehicle can push
  only along its nose (no sway force), so it turns its nose onto the line of the horizontal force and
  pushes forward or backward along it. Which end of the line: the one nearer the heading; it changes only
  when that end is more than 90° + ``flip_hysteresis_rad`` away (the vehicle never turns more than about
  120° for a flip, and a force that swings about the beam does not make it chase 180° turns). A small
  force does not swing the heading: the set-point is the direction of ``σ F_h + F_b ĥ`` (``ĥ`` the
  heading, ``F_b = max(min_steer_force_N, M_x · steer_accel_mps2)``), so below ``F_b`` the nose holds.
  The surge and heave forces are ``F`` on the body axes (``T_x = F·x_b``, ``T_z = F·z_b``); what falls on
  the sway axis is what the turn has still to deliver. On a vehicle with no side force at all (the
  paper's plant) a body-fixed side disturbance cannot be held off by any steady heading; the loop then
  turns continuously, as the NN law does (its yaw rate reaches 5 rad/s there), and the rate limit below is
  what bounds the spin.
* **Attitude P → rate PID → moment**: roll and pitch held level, yaw to ``ψ_sp`` (plus the path's own turn
  rate as feed-forward); ``ω_sp = sqrt_controller(e_att, kp_att, α)`` within ``±ω_max``;
  ``τ = I (kp_rate Δω + ki_rate ∫Δω + kd_rate dΔω/dt)``. A passive roll or pitch
  (``VehicleModel.passive_dofs``) gets no moment and no integrator.

**The rule for the gains** (they are per unit mass or inertia, so a new vehicle's forces and moments come
from its M and I; the class defaults are the rule at 100 Hz):

* rate loop ``kp_rate = 0.2 / dt`` (20 /s at 100 Hz): the sampled integrator with a period of delay,
  ``z² − z + g``, ``g = kp_rate dt = 0.2``, is stable to ``g < 1`` (a gain margin of 5);
* each outer loop a factor ``4`` slower: attitude ``kp_att = 5``, velocity ``kd_pos = 1.25`` /s; the position
  loop a factor 5 below that, ``kp_pos = 0.25`` /s (the horizontal velocity goes through the heading, one
  more lag);
* integrators with their zero a factor 4 below the loop's crossover: ``ki = k² / 4`` (``ki_rate = 100``,
  ``ki_pos = 0.39``);
* the vertical loops are actuated directly (no heading in between): twice the horizontal velocity loop,
  ``kv_depth = 2.5``, the same ratios below it, ``kp_depth = 0.5``, ``ki_depth = 1.56``;
* **limits from the thruster limits** (:meth:`CascadedPID.set_authority`, the largest single-axis wrench
  ``A`` the allocation delivers from the hover trim, :func:`wrench_authority`): linear accelerations
  ``a = A_X / M_x``, ``A_Z / M_z``, angular ``α = A_K / I_x, A_M / I_y, A_N / I_z``; the square-root
  controllers use ``authority_fraction`` (½) of them, the rate limits are the peak rate of such a
  ``π/2`` turn, ``ω_max = √(½ α π / 2)`` (at most ``max_rate_radps``), the integrators are clamped at
  ``integrator_fraction`` (½) of ``a`` and ``α`` (at most ``i_limit`` N or N·m, ArduSub's IMAX).
  Without :meth:`set_authority` the vehicle is assumed to have ``default_accel_mps2`` (g: thrusters that
  can lift its weight) and ``default_ang_accel_radps2`` (5 rad/s²).

Anti-windup (the pipeline's ``adapt`` argument, False after a saturated period, ``autopilot/pipeline.py``):
an integrator may only shrink then (ArduPilot's PID ``limit`` flag), and always stays within its clamp.

Errors for the metrics: ``e1, e2`` with the NN law's definitions (``λ1``, ``ρ``), ``e3 = v2 − ω_sp``.
Pure: explicit state (integrators, the heading's end σ, the last rate error), ``dt`` fixed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autopilot.core.law import VehicleModel
from autopilot.core.types import RefSample, StateEstimate
from auv.frames import euler_from_rot, wrap_pi

__all__ = ["PIDConfig", "PIDDiagnostics", "CascadedPID", "sqrt_controller", "wrench_authority"]

GRAVITY_MPS2 = 9.81


def sqrt_controller(error: float, k: float, accel: float) -> float:
    """ArduPilot's square-root controller: ``k e`` for ``|e| ≤ a / k²``, beyond it
    ``sign(e) √(2 a (|e| − a / (2 k²)))`` (continuous with its slope), the rate from which a stop at
    acceleration ``a`` ends at the target. ``a ≤ 0`` or ``k ≤ 0``: plain ``k e``."""
    if accel <= 0.0 or k <= 0.0:
        return k * error
    linear = accel / (k * k)
    if abs(error) <= linear:
        return k * error
    return math.copysign(math.sqrt(2.0 * accel * (abs(error) - 0.5 * linear)), error)


@dataclass(frozen=True)
class PIDConfig:
    """Gains (SI, per unit mass or inertia: module docstring, "The rule for the gains") and the rule's knobs.

    Attributes
    ----------
    kp_pos, kp_depth : position P, horizontal and vertical: velocity set-point per metre (1/s).
    kd_pos, kv_depth : velocity P, horizontal and vertical: acceleration per m/s of velocity error (1/s).
    ki_pos, ki_depth : velocity I, horizontal and vertical (1/s²).
    min_steer_force_N, steer_accel_mps2 : the force ``F_b = max(min_steer_force_N, M_x steer_accel_mps2)``
        below which the heading holds rather than follows the force.
    flip_hysteresis_rad : how far beyond 90° the force's end may be before the nose turns to the other end.
    kp_att : attitude P: rate set-point per radian (1/s).
    kp_rate, ki_rate, kd_rate : rate PID: angular acceleration per rad/s of rate error (1/s), its integral
        (1/s²) and derivative (dimensionless).
    max_rate_radps : upper bound of the rate limits the authority gives.
    i_limit : upper bound of the integrators' clamps, N (velocity loops) or N·m (rate loop).
    max_speed_correction_mps : the largest speed the position loop adds to ``η̇_d``.
    authority_fraction, integrator_fraction : the fractions of the vehicle's acceleration the square-root
        controllers use and the integrators may hold.
    default_accel_mps2, default_ang_accel_radps2 : the authority assumed without
        :meth:`CascadedPID.set_authority`.
    """

    kp_pos: float = 0.25
    kd_pos: float = 1.25
    ki_pos: float = 0.390625
    min_steer_force_N: float = 0.0
    steer_accel_mps2: float = 0.1
    flip_hysteresis_rad: float = 0.5
    kp_depth: float = 0.5
    kv_depth: float = 2.5
    ki_depth: float = 1.5625
    kp_att: float = 5.0
    kp_rate: float = 20.0
    ki_rate: float = 100.0
    kd_rate: float = 0.0
    max_rate_radps: float = 10.0
    i_limit: float = 1.0e4
    max_speed_correction_mps: float = 1.0
    authority_fraction: float = 0.5
    integrator_fraction: float = 0.5
    default_accel_mps2: float = GRAVITY_MPS2
    default_ang_accel_radps2: float = 5.0


@dataclass
class PIDDiagnostics:
    """One step's errors (the metrics', body frame), set-points and integrators.

    ``e1`` m, ``e2`` m/s (the NN law's definitions), ``e3 = v2 − rate_sp`` rad/s; ``rate_sp`` rad/s body;
    ``yaw_sp`` rad; ``force_ned`` the world force asked for (N); ``thrust_sign`` +1 when the nose is on the force
    (forward thrust), −1 on its opposite (reverse thrust); ``i_vel`` m/s² NED, ``i_rate`` rad/s² body."""

    e1: np.ndarray
    e2: np.ndarray
    e3: np.ndarray
    rate_sp: np.ndarray
    yaw_sp: float
    force_ned: np.ndarray
    thrust_sign: float
    i_vel: np.ndarray
    i_rate: np.ndarray


class CascadedPID:
    """Cascaded PID with explicit state; ``step`` has the NN law's interface.

    Parameters
    ----------
    model : the vehicle as the controller believes it (M, I, net weight, passive rotations).
    cfg : the gains (may be replaced between steps, e.g. by a parameter set: the derived limits follow).
    dt : control period, s.
    lambda1, rho : the NN law's λ1 and ρ, for the error definitions only.
    """

    name = "pid"

    def __init__(self, model: VehicleModel, cfg: PIDConfig, dt: float, lambda1: float,
                 rho: tuple[float, float, float]):
        self.model, self.cfg, self.dt = model, cfg, dt
        self._M = np.asarray(model.M, float)
        self._I = np.asarray(model.I, float)
        self._lambda1 = lambda1
        self._rho = np.asarray(rho, float)
        self._active = np.array([d not in model.passive_dofs for d in ("roll", "pitch")] + [True], float)
        self.i_vel = np.zeros(3)  # m/s², NED
        self.i_rate = np.zeros(3)  # rad/s², body
        self._sigma = 1.0  # +1: the nose on the force (forward thrust), −1: on its opposite (reverse thrust)
        self._prev_rate_err = np.zeros(3)
        self.authority: np.ndarray | None = None
        self._derived_for: PIDConfig | None = None

    def set_authority(self, wrench_max) -> None:
        """The vehicle's thrust authority (5,): the largest ``[X, Z]`` force (N) and ``[K, M, N]`` moment (N·m)
        it can make along each axis alone from its hover trim (:func:`wrench_authority`); ``None``: the
        defaults of :class:`PIDConfig`. An axis the thrusters cannot reach (inf, a passive one) keeps the
        default."""
        self.authority = None if wrench_max is None else np.asarray(wrench_max, float).copy()
        self._derived_for = None

    def _derive(self) -> None:
        """The limits from the authority, the mass and inertia and ``cfg`` (recomputed when ``cfg`` changes)."""
        cfg = self.cfg
        acc = np.full(3, cfg.default_accel_mps2)  # [horizontal, horizontal, vertical] m/s²
        ang = np.full(3, cfg.default_ang_accel_radps2)  # [roll, pitch, yaw] rad/s²
        if self.authority is not None:
            a = self.authority
            for i, (w, m) in enumerate(((a[0], self._M[0]), (a[0], self._M[0]), (a[1], self._M[2]))):
                if math.isfinite(w) and w > 0.0:
                    acc[i] = w / m
            for i in range(3):
                if math.isfinite(a[2 + i]) and a[2 + i] > 0.0:
                    ang[i] = a[2 + i] / self._I[i]
        self._acc_use = cfg.authority_fraction * acc
        self._ang_use = cfg.authority_fraction * ang
        self._rate_max = np.minimum(np.sqrt(self._ang_use * (math.pi / 2.0)), cfg.max_rate_radps)
        M3 = np.array([self._M[0], self._M[0], self._M[2]])
        self._i_vel_max = np.minimum(cfg.integrator_fraction * acc, cfg.i_limit / M3)
        self._i_rate_max = np.minimum(cfg.integrator_fraction * ang, cfg.i_limit / self._I)
        self._kp = np.array([cfg.kp_pos, cfg.kp_pos, cfg.kp_depth])
        self._kv = np.array([cfg.kd_pos, cfg.kd_pos, cfg.kv_depth])
        self._ki = np.array([cfg.ki_pos, cfg.ki_pos, cfg.ki_depth])
        self._f_steer = max(cfg.min_steer_force_N, self._M[0] * cfg.steer_accel_mps2)
        self._derived_for = cfg

    def reset_signals(self) -> None:
        """A re-engage after a FAILSAFE: the derivative term's memory is dropped; the integrators (the PID's
        counterpart of the NN weights, within their clamps) and the heading's end are kept."""
        self._prev_rate_err = np.zeros(3)

    @staticmethod
    def _integrate(i: np.ndarray, increment: np.ndarray, limit: np.ndarray, adapt: bool) -> np.ndarray:
        new = np.clip(i + increment, -limit, limit)
        if not adapt:  # saturated last period: an integrator may only shrink
            new = np.where(np.abs(new) < np.abs(i), new, i)
        return new

    def step(self, est: StateEstimate, ref: RefSample, adapt: bool = True):
        """One period: the wrench ``[T_x, T_z, τ_x, τ_y, τ_z]`` (N, N·m, body FRD) and :class:`PIDDiagnostics`.
        ``adapt`` False (the last period saturated): the integrators may only shrink."""
        if self._derived_for is not self.cfg:
            self._derive()
        cfg, dt = self.cfg, self.dt
        R = est.R
        Rt = R.T
        roll, pitch, yaw = euler_from_rot(R)
        v_ned = R @ est.v1
        # Position P → velocity set-point (square-root shaped, bounded), feed-forward of η̇_d.
        e_p = ref.eta_d - est.eta1
        corr = np.zeros(3)
        eh = math.hypot(float(e_p[0]), float(e_p[1]))
        if eh > 0.0:
            corr[:2] = e_p[:2] * (min(sqrt_controller(eh, self._kp[0], self._acc_use[0]),
                                      cfg.max_speed_correction_mps) / eh)
        cz = sqrt_controller(float(e_p[2]), self._kp[2], self._acc_use[2])
        corr[2] = max(-cfg.max_speed_correction_mps, min(cfg.max_speed_correction_mps, cz))
        e_v = ref.deta_d + corr - v_ned
        # Velocity PI → acceleration (feed-forward η̈_d) → world force (net weight fed forward).
        self.i_vel = self._integrate(self.i_vel, self._ki * e_v * dt, self._i_vel_max, adapt)
        a = ref.ddeta_d + self._kv * e_v + self.i_vel
        F = np.array([self._M[0] * a[0], self._M[0] * a[1], self._M[2] * a[2] - self.model.net_weight_N])
        # The nose onto the nearer end of the horizontal force's line; below F_b it holds.
        ch, sh = math.cos(yaw), math.sin(yaw)
        fx, fy = float(F[0]), float(F[1])
        if math.hypot(fx, fy) > self._f_steer:
            off = wrap_pi(math.atan2(self._sigma * fy, self._sigma * fx) - yaw)
            if abs(off) > math.pi / 2.0 + cfg.flip_hysteresis_rad:
                self._sigma = -self._sigma
        yaw_sp = math.atan2(self._sigma * fy + self._f_steer * sh, self._sigma * fx + self._f_steer * ch)
        speed2 = float(ref.deta_d[0] ** 2 + ref.deta_d[1] ** 2)  # the path's turn rate, fed forward
        r_ff = (float(ref.deta_d[0] * ref.ddeta_d[1] - ref.deta_d[1] * ref.ddeta_d[0]) / speed2
                if speed2 > 1e-4 else 0.0)
        F_body = Rt @ F
        # Attitude P (square-root shaped) → rate set-point → rate PID → moment.
        ang = self._ang_use
        rate_sp = np.array([sqrt_controller(-roll, cfg.kp_att, ang[0]),
                            sqrt_controller(-pitch, cfg.kp_att, ang[1]),
                            sqrt_controller(wrap_pi(yaw_sp - yaw), cfg.kp_att, ang[2]) + r_ff])
        rate_sp = np.clip(rate_sp, -self._rate_max, self._rate_max) * self._active
        rate_err = (rate_sp - est.v2) * self._active
        self.i_rate = self._integrate(self.i_rate, cfg.ki_rate * rate_err * dt, self._i_rate_max, adapt)
        d_err = (rate_err - self._prev_rate_err) / dt
        self._prev_rate_err = rate_err
        tau = self._I * (cfg.kp_rate * rate_err + cfg.kd_rate * d_err + self.i_rate) * self._active
        wrench = np.array([F_body[0], F_body[2], tau[0], tau[1], tau[2]])
        # Errors with the NN law's definitions (λ1, ρ), for the metrics.
        c = Rt @ ref.deta_d
        e1 = Rt @ (est.eta1 - ref.eta_d)
        e2 = est.v1 - c + self._lambda1 * e1 / self._M - self._rho
        e3 = est.v2 - rate_sp
        return wrench, PIDDiagnostics(e1=e1, e2=e2, e3=e3, rate_sp=rate_sp, yaw_sp=yaw_sp, force_ned=F,
                                      thrust_sign=self._sigma, i_vel=self.i_vel.copy(), i_rate=self.i_rate.copy())

    def weights_within_bounds(self) -> bool:
        return True


def wrench_authority(P: np.ndarray, lower_N: np.ndarray, upper_N: np.ndarray, trim_N: np.ndarray) -> np.ndarray:
    """The largest single-axis wrench the linear allocation delivers from a trim, per controlled axis.

    Parameters
    ----------
    P : (n, 5) the allocation's unsaturated map, wrench ``[X, Z, K, M, N]`` → thrust (``mixers.allocation.Allocator.P``).
    lower_N, upper_N : (n,) the thrust limits, N.
    trim_N : (n,) the thrust at the trim (e.g. ``P @ [0, −W, 0, 0, 0]``, the hover), N; within the limits.

    Returns
    -------
    (5,) the largest ``s ≥ 0`` with ``lower ≤ trim ± s P[:, j] ≤ upper`` for both signs, per axis ``j`` (N or
    N·m); ``inf`` for an axis no thruster acts on (a passive one).
    """
    P = np.asarray(P, float)
    lo = np.asarray(lower_N, float) - np.asarray(trim_N, float)
    hi = np.asarray(upper_N, float) - np.asarray(trim_N, float)
    out = np.full(P.shape[1], math.inf)
    tiny = 1e-12 * max(float(np.abs(P).max()), 1e-300)
    for j in range(P.shape[1]):
        col = P[:, j]
        for sign in (1.0, -1.0):
            c = sign * col
            up, down = c > tiny, c < -tiny
            if up.any():
                out[j] = min(out[j], float(np.min(hi[up] / c[up])))
            if down.any():
                out[j] = min(out[j], float(np.min(lo[down] / c[down])))
    return np.maximum(out, 0.0)
