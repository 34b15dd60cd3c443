"""Log replay: a run directory or a foreign tlog fed through the real loop on a simulated clock.

:mod:`~autopilot.replay.run` (``replay_run``, the ``autopilot replay`` command), :mod:`~autopilot.replay.link`
(the replay link and pacer), :mod:`~autopilot.replay.recording` (reading a run back),
:mod:`~autopilot.replay.scheduler`, :mod:`~autopilot.replay.compare` (commands and rows, recorded against
replayed), :mod:`~autopilot.replay.output` (the replay's own run directory), :mod:`~autopilot.replay.foreign`
(tlogs not written by this project).
"""
