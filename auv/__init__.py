"""What every part of the stack knows about an AUV, whichever side it is on.

The autopilot and the HIL plant both import this package; it imports neither.

* :mod:`auv.frames`: rotations and quaternions (world NED, body FRD).
* :mod:`auv.path`: the scenarios' reference paths (the helix) with analytic derivatives.
* :mod:`auv.config`: vehicle and scenario TOML files → validated dataclasses.
* :mod:`auv.wire`: the wire both ends speak: MAVLink and DroneCAN codecs, CAN transports, MAVLink signing.
"""
