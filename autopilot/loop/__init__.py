"""The autopilot's fixed-rate loop: clocks, scheduler, mode machine, sample hold, runner.

Only this package reads the clock (through :mod:`autopilot.loop.clock`), and only
:mod:`autopilot.loop.runner` wires the pure core to the I/O adapters.
"""
