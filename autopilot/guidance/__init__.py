"""Guidance: what the law tracks. The approach blend onto a scenario's path (:mod:`autopilot.guidance.approach`)."""
