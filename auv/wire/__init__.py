"""The wire both ends speak: pure codecs and the link plumbing both processes use.

* :mod:`auv.wire.mavlink`: SI quantities (m, m/s, rad, rad/s, NED world, FRD body) ↔ MAVLink 2 messages.
  Both the autopilot and the HIL plant use it, so the two sides agree on every unit and sign by construction.
* :mod:`auv.wire.dronecan_esc`: DroneCAN ``esc.RawCommand`` / ``esc.Status`` frames.
* :mod:`auv.wire.can_transport`: CAN channel strings → python-can buses; :mod:`auv.wire.can_hub`: the
  loopback hub for CAN across processes.
* :mod:`auv.wire.signing`: MAVLink 2 signing keys and link set-up.
"""
