"""The autopilot's mode: WAIT_SENSORS → ACTIVE → FAILSAFE, a pure state machine.

Inputs per cycle: the names of the required inputs that are missing or stale,
and a fault string (None if none). Rules:

* WAIT_SENSORS → ACTIVE when no input is missing and there is no fault.
* ACTIVE → FAILSAFE as soon as an input is stale or a fault is reported (the
  reason names them). Thrust is neutral in every mode but ACTIVE.
* FAILSAFE → ACTIVE only if ``recover`` is set, after ``recover_cycles``
  consecutive cycles with every input fresh and no fault.

Every change is returned as a :class:`Transition`, for the caller to announce
(STATUSTEXT and console). No clock, no I/O.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Sequence

__all__ = ["Mode", "Transition", "StateMachine"]


class Mode(enum.IntEnum):
    WAIT_SENSORS = 0
    ACTIVE = 1
    FAILSAFE = 2


@dataclass(frozen=True)
class Transition:
    old: Mode
    new: Mode
    reason: str

    def text(self) -> str:
        return f"{self.new.name}: {self.reason}"


class StateMachine:
    """Parameters: ``recover`` (return to ACTIVE when inputs resume), ``recover_cycles`` (≥ 1)."""

    def __init__(self, recover: bool = True, recover_cycles: int = 5):
        if recover_cycles < 1:
            raise ValueError("recover_cycles must be >= 1")
        self.mode = Mode.WAIT_SENSORS
        self.recover = recover
        self.recover_cycles = recover_cycles
        self._good = 0

    def update(self, missing: Sequence[str], fault: str | None = None) -> Transition | None:
        ok = not missing and fault is None
        why = fault if fault is not None else ("stale " + ", ".join(missing) if missing else "")
        old = self.mode
        if old is Mode.WAIT_SENSORS:
            if ok:
                return self._go(Mode.ACTIVE, "all sensors fresh")
        elif old is Mode.ACTIVE:
            if not ok:
                return self._go(Mode.FAILSAFE, why)
        else:  # FAILSAFE
            self._good = self._good + 1 if ok else 0
            if self.recover and self._good >= self.recover_cycles:
                return self._go(Mode.ACTIVE, "sensors resumed")
        return None

    def fail(self, reason: str) -> Transition | None:
        """Force FAILSAFE now (e.g. a fault found after the mode was decided this cycle)."""
        if self.mode is Mode.FAILSAFE:
            return None
        return self._go(Mode.FAILSAFE, reason)

    def _go(self, new: Mode, reason: str) -> Transition:
        t = Transition(self.mode, new, reason)
        self.mode = new
        self._good = 0
        return t
