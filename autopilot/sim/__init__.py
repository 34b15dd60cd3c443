"""Where the controller meets the plant: the offline simulator (one process) and the two-process demo.

The only part of :mod:`autopilot` that imports :mod:`hil_plant`.
"""
