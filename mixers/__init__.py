"""Thruster geometry, control allocation and thrust curves.

Depends on numpy and the standard library only. Frames: body FRD, SI units.

* :mod:`mixers.geometry`: validated :class:`Thruster` records from the vehicle TOML
  ``[[thrusters]]`` tables, and the effectiveness matrix derived from geometry.
* :mod:`mixers.allocation`: :class:`Allocator`, controlled wrench [X, Z, K, M, N]
  → thrust per thruster within asymmetric limits, with depth/attitude priority.
  :func:`mixers.allocation.trim_thrust_N` is the trim (the thrust holding a constant
  wrench, e.g. the hover at a flying start), for the controller and the plant alike.
* :mod:`mixers.curves`: thrust ↔ normalised / PWM µs / DroneCAN raw conversions, and
  the wire conventions themselves (normalised ↔ PWM µs ↔ DroneCAN raw), which the
  routes, the CAN output and the plant's ESC ends call.
"""
