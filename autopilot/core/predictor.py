"""Delay compensation: predict the state over a known command delay (Smith-predictor style).

Why (measured with tools/delay_sweep.py; thrusters): the backstepping law's rate
loop ``I ė3 = −λ3 e3`` is fast (λ3/I ≈ 147 rad/s on paper-helix, 36 rad/s on
bluerov-helix) and the thrusters add about one period of their own (the lag
compensator is deadbeat). A transport delay of ``n`` periods turns the discrete
rate loop into ``z^{n+2} − z^{n+1} + g(z + 1)/2`` with ``g = λ3 dt / I``, stable only
for g < 0.83 (n = 1), 0.54 (n = 2), 0.26 (n = 5), 0.14 (n = 10): paper-helix
(g = 1.47) diverges from 10 ms, bluerov-helix (g = 0.36) saturates from 50 ms, as
the simulator shows. On paper-helix the sway → yaw-rate loop (≈ λ2 u / (M² ρ1) ≈
66 rad/s) is fast too, so lowering λ3 alone does not help there (nor on
bluerov-helix: λ3 = 5 still saturates at 50 ms).

Remedy: the command computed at period ``k`` reaches the plant at ``k + n``, so
the law should act on the state the vehicle *will* have then. The commands that
act before it, ``w_{k−n} … w_{k−1}``, are already known (sent, not applied): keep
them in a FIFO and integrate the nominal rigid-body model (what the law knows:
``M``, ``I``, net weight) from the filtered measurement over those ``n`` periods. It is
:mod:`auv.rigid_body`, the plant's equations, run with the law's parameters and without the
hydrodynamic terms::

    η̇1 = R v1
    Ṙ  = R S(v2)                       (unit quaternion, renormalised)
    M v̇1 = −S(v2) M v1 + [T_x, 0, T_z] + Rᵀ W u_z + f1
    I v̇2 = τ + f2

``f1, f2`` (N, N·m, body) are what the model does not know (damping, restoring
moments, disturbances), held constant over the horizon; the pipeline passes zero.
Measured alternatives that did worse (tools/delay_sweep.py, bluerov-helix, 50 ms):
the law's NN estimates ``f̂_n1, f̂_n2`` as ``f1, f2`` (0.67 m instead of 0.07 m, the
thrusters saturated 96 % of the time), and a low-passed n-step prediction error
added back as a bias (1.9 m, saturated). Classical RK4 (:func:`auv.rigid_body.rk4_step`),
one step per period, with the wrench of that period held.

A delay that is not a whole number of periods, ``d = n dt + δ`` (0 < δ < dt; a
realtime link: measured 2–4 ms through the HIL plant on loopback), is predicted
exactly too (:meth:`StatePredictor.for_delay`): over ``[t, t + δ)`` the command
sent ``n + 1`` periods ago still acts, then the ``n`` later ones for a period each,
so the FIFO holds ``n + 1`` wrenches and the first RK4 step is ``δ`` long. (The
offline simulator and the lockstep plant delay whole periods only.)

Pure: explicit state (the FIFO), no clock, no I/O. ``n = 0`` (and ``δ = 0``) is the identity.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np

from autopilot.core.law import VehicleModel
from autopilot.core.types import StateEstimate
from auv.frames import quat_from_rot, rot_from_quat
from auv.rigid_body import body_constants, rk4_step


def _wrench(w) -> tuple[float, ...]:
    out = tuple(float(v) for v in np.asarray(w, float).ravel())
    if len(out) != 5:
        raise ValueError(f"wrench must have 5 entries [T_x, T_z, τ_x, τ_y, τ_z] (got {len(out)})")
    return out


class StatePredictor:
    """Predict ``(η1, R, v1, v2)`` ``n`` control periods ahead over the commands not yet applied.

    Parameters
    ----------
    model : VehicleModel
        The law's nominal model (``M``, ``I``, net weight).
    dt : float
        Control period (s).
    n_steps : int
        Delay in periods (>= 0); 0 makes :meth:`predict` the identity.

    State: ``queue``, for each of the ``n`` commands in flight (oldest, applied next, first) the wrench
    ``[T_x, T_z, τ_x, τ_y, τ_z]`` it delivers on average over its period and on average over the last
    ``δ`` of it (the same without a thruster lag; behind one, the thrust ramps over the period).

    Use per period: ``est_ahead = predict(est)`` → the law → ``push(w, w_tail)`` with what the command just
    sent will deliver (``n`` periods from now).
    """

    def __init__(self, model: VehicleModel, dt: float, n_steps: int, partial_s: float = 0.0):
        if not (isinstance(n_steps, int) and n_steps >= 0):
            raise ValueError(f"n_steps must be an integer >= 0 (got {n_steps!r})")
        if not dt > 0.0:
            raise ValueError(f"dt must be > 0 (got {dt!r})")
        if not 0.0 <= partial_s < dt:
            raise ValueError(f"partial_s must be in [0, dt) (got {partial_s!r})")
        self.model = model
        self.dt = float(dt)
        self.partial_s = float(partial_s)  #: δ, the fraction of a period beyond the n whole ones
        self.n = n_steps + (1 if partial_s > 0.0 else 0)  #: FIFO length (commands in flight)
        # step lengths, oldest command first: δ with the one sent n + 1 periods ago, then whole periods
        self._steps = ([self.partial_s] if partial_s > 0.0 else []) + [self.dt] * n_steps
        self._body = body_constants(model.M, model.I, model.net_weight_N)  # nominal: the law's, not the plant's
        self.queue: deque[tuple[float, ...]] = deque()
        self.reset()

    @classmethod
    def for_delay(cls, model: VehicleModel, dt: float, delay_s: float) -> StatePredictor:
        """A predictor over ``delay_s`` (s): whole periods plus the remainder (see the module docstring)."""
        if not (math.isfinite(delay_s) and delay_s >= 0.0):
            raise ValueError(f"delay must be finite and >= 0 (got {delay_s!r})")
        n = int(math.floor(delay_s / dt + 1e-9))
        rest = delay_s - n * dt
        return cls(model, dt, n, rest if rest > 1e-9 * dt else 0.0)

    @property
    def delay_s(self) -> float:
        return sum(self._steps)

    def reset(self, wrench: np.ndarray | None = None) -> None:
        """Fill the FIFO with ``wrench`` (what the plant applies now, steadily; zeros by default)."""
        w = (0.0,) * 5 if wrench is None else _wrench(wrench)
        self.queue = deque([(w, w)] * self.n, maxlen=self.n)

    def push(self, wrench: np.ndarray, tail: np.ndarray | None = None) -> None:
        """What the command just sent delivers (applied ``n`` periods from now): its mean wrench over a
        period and, if it differs, over the last ``δ`` of it; drops the oldest."""
        if self.n == 0:
            return
        w = _wrench(wrench)
        self.queue.append((w, w if tail is None else _wrench(tail)))  # maxlen = n: the oldest falls out

    def predict(self, est: StateEstimate, f1: np.ndarray | None = None,
                f2: np.ndarray | None = None) -> StateEstimate:
        """The state ``n`` periods after ``est`` under the queued wrenches (``est`` itself when ``n = 0``).

        ``f1`` (N) and ``f2`` (N·m): body forces and moments the model does not know,
        held over the horizon (default zero).
        """
        if self.n == 0:
            return est
        d = (*((0.0, 0.0, 0.0) if f1 is None else (float(v) for v in f1)),
             *((0.0, 0.0, 0.0) if f2 is None else (float(v) for v in f2)))

        def held(u, v, w, p, q, r, t):  # f1, f2: constant over the horizon
            return d

        body = self._body
        s = [*(float(v) for v in est.eta1), *(float(v) for v in quat_from_rot(est.R)),
             *(float(v) for v in est.v1), *(float(v) for v in est.v2)]
        first_tail = self.partial_s > 0.0  # the oldest command acts over the last δ of its period only
        for i, ((full, tail), h) in enumerate(zip(self.queue, self._steps)):
            T_x, T_z, K, M, N = tail if (i == 0 and first_tail) else full
            # No sway force: -0.0, because x + (-0.0) is x for every x (signed zeros included), so the
            # term adds nothing at all. The time is unused (f1, f2 are constant).
            s = rk4_step(s, T_x, -0.0, T_z, K, M, N, 0.0, h, body, None, held)
        return StateEstimate(eta1=np.array(s[0:3]), R=rot_from_quat(np.array(s[3:7])),
                             v1=np.array(s[7:10]), v2=np.array(s[10:13]))
