"""What every firmware emulation of the plant shares: the common firmware state and the PWM outputs.

:class:`_Firmware` is the base of :class:`~hil_plant.firmware.ardusub.ArduSubFirmware`
and :class:`~hil_plant.firmware.px4.Px4Firmware`, and as it is the ``px4-hil``
personality's firmware (it handles no message). :class:`PwmOutputs` turns a PWM
firmware's outputs into the ESC commands the plant steps on. The personalities:
:mod:`hil_plant.firmware.personalities`.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from hil_plant.firmware.params import ParamTable
from mixers.curves import PWM_NEUTRAL_US, pwm_us_to_normalised

__all__ = ["PwmOutputs", "PWM_NEUTRAL"]

PWM_NEUTRAL = int(PWM_NEUTRAL_US)  #: stop, as the firmware's integer outputs carry it (µs)


class PwmOutputs:
    """What the plant's ESCs see from a PWM personality: ``target()`` like :class:`~hil_plant.link.vehicle_link.EscInput`.

    ``pwm_of(channel, now_s)`` is the firmware's output; the normalised ESC command
    is ``(pwm − 1500) / 400`` (:func:`mixers.curves.pwm_us_to_normalised`). None
    until a thruster output first leaves neutral: the realtime plant holds its start
    until then (a flying start, as for the HIL route, whose plant waits for an armed
    command; a real vehicle does not wait).
    """

    def __init__(self, firmware, channels, now: Callable[[], float]):
        self.fw, self.channels, self.now = firmware, tuple(channels), now
        self.started = False

    def put(self, cmd, vehicle_armed: bool, plant_t_s: float) -> None:  # HIL_ACTUATOR_CONTROLS: not for us
        return None

    def answer(self, cmd, vehicle_armed: bool, plant_t_s: float) -> np.ndarray | None:
        """Lockstep: the firmware's outputs once the frame's route messages (then its sync token) are in."""
        return self.target(plant_t_s, vehicle_armed)

    def pwm(self) -> np.ndarray:
        t = self.now()
        return np.array([self.fw.pwm_of(ch, t) for ch in self.channels], float)

    def target(self, plant_t_s: float, vehicle_armed: bool) -> np.ndarray | None:
        if not self.fw.driven:
            return None
        pwm = self.pwm()
        if not self.started:
            if not (pwm != PWM_NEUTRAL).any():
                return None
            self.started = True
        return pwm_us_to_normalised(pwm)


class _Firmware:
    """Common state: parameters, the link (arming), counters, replies to send."""

    def __init__(self, params: ParamTable, link, now: Callable[[], float], log):
        self.params, self.link, self.now, self.log = params, link, now, log
        self.counters: dict[str, int] = {}
        self.driven = False
        self.boot_s = now()

    def count(self, key: str) -> None:
        self.counters[key] = self.counters.get(key, 0) + 1

    @property
    def armed(self) -> bool:
        return self.link.armed

    def disarm(self, why: str) -> None:
        if self.link.armed:
            self.link.armed = False
            self.log(f"disarmed: {why}")

    def tick(self, now_s: float) -> list:
        return []

    def handle(self, m, now_s: float) -> list | None:
        """Replies to ``m``, or None if this firmware does not handle it."""
        return None
