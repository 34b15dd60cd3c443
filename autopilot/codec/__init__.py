"""Pure message codecs (no sockets, no clocks): SI values ↔ wire messages.

:mod:`autopilot.codec.mavlink` converts between the SI quantities used inside
the project (m, m/s, rad, rad/s, NED world frame, FRD body frame) and MAVLink 2
messages. Both the autopilot and the HIL plant use it, so the two sides agree on
every unit and sign by construction.
"""
from autopilot.codec.mavlink import (
    ActuatorCommand,
    AttitudeSample,
    CodecError,
    DepthSample,
    Parser,
    PositionSample,
    RateSample,
    SampleRejected,
    SensorFrame,
)

__all__ = [
    "ActuatorCommand",
    "AttitudeSample",
    "CodecError",
    "DepthSample",
    "Parser",
    "PositionSample",
    "RateSample",
    "SampleRejected",
    "SensorFrame",
]
