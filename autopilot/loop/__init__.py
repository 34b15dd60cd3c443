"""The autopilot's fixed-rate loop: clocks, scheduler, mode machine, sample hold, runner.

Only this package reads the clock (through :mod:`autopilot.loop.clock`), and only
:mod:`autopilot.loop.runner` wires the pure core to the I/O adapters.
"""
from autopilot.loop.clock import MonotonicClock, SimulatedClock
from autopilot.loop.hold import SampleHold
from autopilot.loop.scheduler import LoopStats, Scheduler
from autopilot.loop.state import Mode, StateMachine, Transition

__all__ = ["LoopStats", "MonotonicClock", "Mode", "SampleHold", "Scheduler", "SimulatedClock", "StateMachine",
           "Transition"]
