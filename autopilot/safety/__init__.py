"""Safety around the loop: the failsafes, operator commands, the stall watchdog.

* :mod:`autopilot.safety.config`: :class:`SafetyConfig`, one entry per failsafe, its default and why.
* :mod:`autopilot.safety.monitor`: :class:`SafetyMonitor`, the one object the runner talks to
  (every message from the vehicle, the missing inputs, the latched fault, the tracking error,
  the pose); it owns the vehicle-heartbeat timeout and the tracking-error bound.
* :mod:`autopilot.safety.battery`, :mod:`~autopilot.safety.leak`, :mod:`~autopilot.safety.estimator`,
  :mod:`~autopilot.safety.takeover`, :mod:`~autopilot.safety.envelope`: one failsafe family each,
  pure (times passed in).
* :mod:`autopilot.safety.operator`: :class:`OperatorGate`, commands to the autopilot by system id.
* :mod:`autopilot.safety.watchdog`: :class:`StallWatchdog` (the autopilot's one thread) and
  :class:`LockedLink`.

Every failsafe reports to the mode machine (:mod:`autopilot.loop.state`) either as a *missing
input* (recoverable: FAILSAFE, then ACTIVE again after ``recover_cycles`` good cycles, as for a
stale sensor) or as a *latched fault* (neutral until the operator releases it or the run is
restarted). The rule: latched when recovering on its own would be wrong (the condition does
not heal, or healing is an artefact of stopping, or the pilot has taken the vehicle); missing
when the condition is a measurement that may come back good.
"""
