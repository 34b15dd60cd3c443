"""Timing measured online: the vehicle's clock (TIMESYNC), sensor ages, the command-to-output delay.

:mod:`~autopilot.timing.clock_sync` (the offset of the vehicle's clock), :mod:`~autopilot.timing.delays`
(the loop delay the predictor and the gain schedule use). Pure estimators: the runner feeds them.
"""
