"""Preflight: what the vehicle says before a dive (:mod:`~autopilot.preflight.check`, and the CAN ESCs: :mod:`~autopilot.preflight.can_bus`)."""
