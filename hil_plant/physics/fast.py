"""The plant on its compiled kernels (:mod:`hil_plant.physics.kernels`), for Python callers.

:class:`FastPlant` is built from a :class:`~hil_plant.physics.build.Plant` (``build_plant``) and steps it as the
offline simulator and the ``hil-plant`` server step the reference (``rk4_step`` of
:mod:`hil_plant.physics.dynamics`, the :class:`~hil_plant.physics.thrusters.ThrusterBank`,
:func:`~hil_plant.physics.sensors.measure`), with the same numbers. It owns copies of the state and the bank's
thrust; it shares the plant's generator, which it draws from in blocks (:attr:`NOISE_BLOCK` samples ahead), so
the measurements are the reference's while nothing else draws from that generator.

The arrays the kernels take are attributes (``rb``, ``dist``, ``trig``, ``noise``, ``bp``, ``bs``, ``work``):
a fused ``njit`` loop passes them to :func:`~hil_plant.physics.kernels.plant_period` and
:func:`~hil_plant.physics.kernels.measure` directly.
"""
from __future__ import annotations

import numpy as np

from hil_plant.physics.build import Plant
from hil_plant.physics.kernels import (MEAS_SIZE, PERIOD_HOLD, PERIOD_IDEAL, bank_params, bank_set_normalised,
                                       bank_set_thrust, bank_state, bank_step, bank_stop, bank_trim, bank_wrench,
                                       dist_params, measure, noise_params, plant_period, plant_period_delayed,
                                       plant_rk4_step, rigid_body_params_of, table2_forces, trig_state)
from hil_plant.physics.sensors import Measurement

__all__ = ["FastPlant"]


class FastPlant:
    """A built plant on the compiled kernels.

    Attributes
    ----------
    dt : float
        The control period (s); ``substeps`` RK4 steps of ``hdt = dt / substeps`` each.
    lag : int
        The scenario's command delay in periods (``[plant] command_delay_s``), as the simulator rounds it.
    n_thrusters : int
        0 for ideal actuators (no bank).
    """

    NOISE_BLOCK = 1024  #: samples of standard normals drawn from the generator at a time

    def __init__(self, plant: Plant):
        p = plant
        self.dt = float(p.dt)
        self.substeps = int(p.sc.plant_substeps)
        self.hdt = self.dt / self.substeps
        self.lag = int(round(p.sc.plant_command_delay_s / self.dt))
        self.rb = rigid_body_params_of(p.params)
        self.dist = dist_params(p.dist)
        self.trig = trig_state()
        self.noise = noise_params(p.noise)
        self.noise_is_zero = bool(p.noise.is_zero)
        self.rng = p.rng
        self.ideal = p.bank is None
        if self.ideal:
            self.n_thrusters = 0
            self.bp = np.zeros(2)
            self.bs = np.zeros(1)
        else:
            self.n_thrusters = len(p.bank.thrusters)
            self.bp = bank_params(p.bank)
            self.bs = bank_state(p.bank)
        n = self.n_thrusters
        self._x = np.array(p.x, dtype=float)
        self.work = np.zeros((6, 13))
        self._w6 = np.zeros(6)
        self._w5 = np.zeros(5)
        self._cmd = np.zeros(max(n, 1))
        self._sent = np.zeros(max(n, 1))
        self._ring = np.zeros((self.lag, max(n, 1)))
        self._ring_state = np.zeros(2)
        self._meas = np.zeros(MEAS_SIZE)
        self._z = np.zeros((0, 12))
        self._zi = 0

    @classmethod
    def from_plant(cls, plant: Plant) -> FastPlant:
        """The fast form of ``plant`` as it is now (state, bank thrust and target, generator shared)."""
        return cls(plant)

    # ---------------------------------------------------------------- state

    @property
    def x(self) -> np.ndarray:
        """The true state (13,), a copy."""
        return self._x.copy()

    @x.setter
    def x(self, value) -> None:
        self._x[:] = np.asarray(value, dtype=float)

    @property
    def thrust_N(self) -> np.ndarray:
        """The thrust each thruster produces now (N), a copy (``ThrusterBank.thrust_N``)."""
        return self.bs[0:self.n_thrusters].copy()

    @property
    def target_N(self) -> np.ndarray:
        n = self.n_thrusters
        return self.bs[n:2 * n].copy()

    # ---------------------------------------------------------------- the bank

    def _bank(self):
        if self.ideal:
            raise RuntimeError("ideal actuators: the plant has no thrusters")
        return self.bp, self.bs

    def _per_thruster(self, values, what: str) -> np.ndarray:
        v = np.ascontiguousarray(values, dtype=float)
        if v.shape != (self.n_thrusters,):
            raise ValueError(f"{what}: expected shape ({self.n_thrusters},), got {v.shape}")
        return v

    def set_thrust(self, thrust_N) -> None:
        """``ThrusterBank.set_thrust``: newtons through each curve (dead band) to the target."""
        bp, bs = self._bank()
        bank_set_thrust(bp, bs, self._per_thruster(thrust_N, "thrust_N"))

    def set_normalised(self, u) -> None:
        """``ThrusterBank.set_normalised``: a wire command (normalised; non-finite entries stop)."""
        bp, bs = self._bank()
        bank_set_normalised(bp, bs, self._per_thruster(u, "u"))

    def stop(self) -> None:
        bp, bs = self._bank()
        bank_stop(bp, bs)

    def trim(self, body_wrench) -> np.ndarray:
        """``ThrusterBank.trim``: the least-squares thrust of ``body_wrench`` (6,), set now and as target."""
        bp, bs = self._bank()
        w = np.ascontiguousarray(body_wrench, dtype=float)
        if w.shape != (6,):
            raise ValueError(f"body_wrench: expected shape (6,), got {w.shape}")
        f = np.zeros(self.n_thrusters)
        bank_trim(bp, bs, w, f)
        return f

    def bank_step(self, dt: float) -> np.ndarray:
        """``ThrusterBank.step``: advance the lags by ``dt`` (s); the mean body wrench over it (6,)."""
        bp, bs = self._bank()
        w = np.zeros(6)
        bank_step(bp, bs, float(dt), w)
        return w

    def wrench(self) -> np.ndarray:
        """``ThrusterBank.wrench``: the body wrench of the thrust now (6,)."""
        bp, bs = self._bank()
        w = np.zeros(6)
        bank_wrench(bp, bs, w)
        return w

    # ---------------------------------------------------------------- integration

    def step_wrench(self, t: float, wrench) -> None:
        """A control period from ``t`` under the law's wrench ``[T_x, T_z, τ_x, τ_y, τ_z]`` (ideal actuators:
        no sway force), ``substeps`` RK4 steps."""
        w = np.asarray(wrench, dtype=float)
        if w.shape != (5,):
            raise ValueError(f"wrench: expected [T_x, T_z, tau_x, tau_y, tau_z], shape (5,), got {w.shape}")
        self._w5[:] = w
        plant_period(self._x, float(t), self.hdt, self.substeps, PERIOD_IDEAL, self._w5, self._cmd, self.rb,
                     self.dist, self.trig, self.bp, self.bs, self.work, self._w6)

    def step_thrusters(self, t: float) -> None:
        """A control period from ``t`` through the bank as commanded (the server's lockstep period)."""
        self._bank()
        plant_period(self._x, float(t), self.hdt, self.substeps, PERIOD_HOLD, self._w5, self._cmd, self.rb,
                     self.dist, self.trig, self.bp, self.bs, self.work, self._w6)

    def step_period(self, t: float, wrench=None, thrust_N=None) -> None:
        """The offline simulator's period from ``t``: ideal actuators take ``wrench`` (5,); thrusters take
        ``thrust_N`` (n,) through the scenario's command delay (``lag`` periods), then the substeps."""
        if self.ideal:
            self.step_wrench(t, wrench)
            return
        self._sent[:] = self._per_thruster(thrust_N, "thrust_N")
        plant_period_delayed(self._x, float(t), self.hdt, self.substeps, self._sent, self._ring, self._ring_state,
                             self._cmd, self.rb, self.dist, self.trig, self.bp, self.bs, self.work, self._w6)

    def substep(self, t: float, h: float, wrench6=None) -> None:
        """One RK4 step of ``h`` (s) from ``t``: under the bank's mean wrench over it (the server's real time),
        or under ``wrench6`` (6,) held."""
        if wrench6 is None:
            bp, bs = self._bank()
            bank_step(bp, bs, float(h), self._w6)
        else:
            w = np.asarray(wrench6, dtype=float)
            if w.shape != (6,):
                raise ValueError(f"wrench6: expected shape (6,), got {w.shape}")
            self._w6[:] = w
        plant_rk4_step(self._x, self._w6, float(t), float(h), self.rb, self.dist, self.trig, self.work, self._x)

    # ---------------------------------------------------------------- sensors and disturbance

    def noise_block(self, k: int) -> np.ndarray:
        """``k`` samples' standard normals (k, 12) from the plant's generator (for a fused loop that
        measures ``k`` times); empty when every noise level is zero (the reference draws none)."""
        if self.noise_is_zero:
            return np.zeros((k, 12))
        return self.rng.standard_normal((k, 12))

    def measure(self) -> Measurement:
        """:func:`hil_plant.physics.sensors.measure` at the state now, the same draws from the generator."""
        if self.noise_is_zero:
            z = self._meas  # not read
        else:
            if self._zi >= self._z.shape[0]:
                self._z = self.rng.standard_normal((self.NOISE_BLOCK, 12))
                self._zi = 0
            z = self._z[self._zi]
            self._zi += 1
        m = self._meas
        if measure(self._x, self.noise, z, m) != 0:
            raise ValueError("quaternion has zero norm")
        m = m.copy()  # one copy; the four fields are disjoint views of it
        return Measurement(eta1=m[0:3], R=m[3:12].reshape(3, 3), v1=m[12:15], v2=m[15:18])

    def forces(self, v1, v2, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The disturbance ``(d1, d2)`` (body N, N·m) at velocity ``v1``, rate ``v2``, time ``t`` (zeros if none)."""
        d = np.zeros(6)
        if self.dist[0] != 0.0:
            table2_forces(float(v1[0]), float(v1[1]), float(v1[2]), float(v2[0]), float(v2[1]), float(v2[2]),
                          float(t), self.dist, self.trig, d)
        return d[0:3], d[3:6]
