"""Live parameters over MAVLink: the controller's gains, limits and failsafe settings as named values.

* :mod:`autopilot.params.table`: what the parameters are (name ≤ 16 characters, unit, range, default from the
  loaded configuration, whether it may change in flight) and where each lives in the configuration;
* :mod:`autopilot.params.store`: the values, their validation (type, finite, range, the stability check of
  :mod:`autopilot.params.gain_check`), pending changes and their application between cycles without a jump in
  the command (a ramp);
* :mod:`autopilot.params.protocol`: the server side of the MAVLink parameter protocol;
* :mod:`autopilot.params.files`: ``--params FILE`` in MAVProxy's and QGroundControl's formats.

Pure (no clock, no I/O) but for :mod:`autopilot.params.files`, which reads and writes the file it is given.
The table of every parameter is in docs/parameters.md.
"""
