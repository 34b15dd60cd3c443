"""Cascaded PID baseline of the kind ArduSub users fly (depth hold, heading hold, surge).

For an underactuated vehicle (no sway force) the horizontal position is held by
thrust vectoring, as a multirotor does: a PID on the horizontal position error
gives the desired world force ``F_h = M (a_d + kp e + kd ė + ki ∫e)``; the desired
heading points along ``F_h`` and the surge force is ``F_h`` projected on the
actual heading. (Line-of-sight steering, which assumes the hull's side force turns
the velocity with the heading, fails on the paper's undamped plant: turning the
nose does not turn the velocity there.) Depth: P on position → PI on vertical speed → force, with the
net-weight feed-forward (ArduSub's hover throttle). Attitude: P on angle → PID
on rate → moment (roll and pitch held level). Same interface as the NN law.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autopilot.core.law import VehicleModel
from autopilot.core.types import RefSample, StateEstimate
from auv.frames import euler_from_rot, wrap_pi


@dataclass(frozen=True)
class PIDConfig:
    """Gains (SI). Angle loops in 1/s, rate loops in N·m/(rad/s) per unit inertia."""

    kp_pos: float = 0.25  # 1/s² (force = M·kp·e)
    kd_pos: float = 1.0  # 1/s
    ki_pos: float = 0.01  # 1/s³
    min_steer_force_N: float = 2.0
    kp_depth: float = 1.0  # (m/s)/m
    kv_depth: float = 3.0
    ki_depth: float = 0.5
    kp_att: float = 3.0  # (rad/s)/rad
    kp_rate: float = 20.0  # 1/s (moment = I·kp·Δω)
    ki_rate: float = 2.0
    kd_rate: float = 0.0
    max_rate_radps: float = 0.5
    i_limit: float = 200.0  # N or N·m, integrator clamp


@dataclass
class PIDDiagnostics:
    e1: np.ndarray
    e2: np.ndarray
    e3: np.ndarray
    rate_sp: np.ndarray
    yaw_sp: float


class CascadedPID:
    """Cascaded PID with explicit integrator state."""

    name = "pid"

    def __init__(self, model: VehicleModel, cfg: PIDConfig, dt: float, lambda1: float,
                 rho: tuple[float, float, float]):
        self.model, self.cfg, self.dt = model, cfg, dt
        self._M = np.asarray(model.M, float)
        self._I = np.asarray(model.I, float)
        self._lambda1 = lambda1
        self._rho = np.asarray(rho, float)
        self.i_pos = np.zeros(2)
        self.i_depth = 0.0
        self.i_rate = np.zeros(3)
        self._prev_rate_err = np.zeros(3)

    def reset_signals(self) -> None:
        """A re-engage after a FAILSAFE: the derivative term's memory is dropped, the integrators kept
        (they are the PID's counterpart of the NN weights, bounded by ``i_limit``)."""
        self._prev_rate_err = np.zeros(3)

    def step(self, est: StateEstimate, ref: RefSample, adapt: bool = True):
        """One step; ``adapt`` False freezes the integrators (anti-windup while saturated)."""
        cfg, dt = self.cfg, self.dt
        R = est.R
        Rt = R.T
        roll, pitch, yaw = euler_from_rot(R)
        v_ned = R @ est.v1
        # Horizontal: thrust vectoring from a position PID (world frame).
        ep = ref.eta_d[:2] - est.eta1[:2]
        ev = ref.deta_d[:2] - v_ned[:2]
        if adapt:
            self.i_pos = np.clip(self.i_pos + ep * dt, -cfg.i_limit, cfg.i_limit)
        F_h = self._M[0] * (ref.ddeta_d[:2] + cfg.kp_pos * ep + cfg.kd_pos * ev + cfg.ki_pos * self.i_pos)
        f_norm = float(np.hypot(*F_h))
        if f_norm > cfg.min_steer_force_N:
            yaw_sp = math.atan2(F_h[1], F_h[0])
        else:
            yaw_sp = math.atan2(ref.deta_d[1], ref.deta_d[0]) if np.hypot(*ref.deta_d[:2]) > 1e-6 else yaw
        T_x = float(F_h @ np.array([math.cos(yaw), math.sin(yaw)]))
        # Depth (NED z down): P on position → PI on vertical speed → world-z force → body z.
        w_sp = float(ref.deta_d[2]) + cfg.kp_depth * float(ref.eta_d[2] - est.eta1[2])
        w_err = w_sp - float(v_ned[2])
        if adapt:
            self.i_depth = float(np.clip(self.i_depth + cfg.ki_depth * w_err * dt * self._M[2], -cfg.i_limit, cfg.i_limit))
        Fz_world = self._M[2] * cfg.kv_depth * w_err + self.i_depth - self.model.net_weight_N
        cz = max(0.2, float(R[2, 2]))
        T_z = Fz_world / cz
        # Attitude: angle P → rate PID → moment.
        att_err = np.array([-roll, -pitch, wrap_pi(yaw_sp - yaw)])
        rate_sp = np.clip(cfg.kp_att * att_err, -cfg.max_rate_radps, cfg.max_rate_radps)
        rate_err = rate_sp - est.v2
        if adapt:
            self.i_rate = np.clip(self.i_rate + cfg.ki_rate * rate_err * dt * self._I, -cfg.i_limit, cfg.i_limit)
        d_err = (rate_err - self._prev_rate_err) / dt
        self._prev_rate_err = rate_err
        tau = self._I * (cfg.kp_rate * rate_err + cfg.kd_rate * d_err) + self.i_rate
        wrench = np.array([T_x, T_z, tau[0], tau[1], tau[2]])
        # Errors with the same definitions as the NN law (e2 with the same λ1 and ρ).
        c = Rt @ ref.deta_d
        e1 = Rt @ (est.eta1 - ref.eta_d)
        e2 = est.v1 - c + self._lambda1 * e1 / self._M - self._rho
        e3 = est.v2 - rate_sp
        return wrench, PIDDiagnostics(e1=e1, e2=e2, e3=e3, rate_sp=rate_sp, yaw_sp=yaw_sp)

    def weights_within_bounds(self) -> bool:
        return True
