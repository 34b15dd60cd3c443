"""Missions from the ground station: the MAVLink mission protocol and what a mission file holds.

* :mod:`autopilot.mission.items`: the stored mission item (a MISSION_ITEM_INT's fields) and its conversion to
  and from MISSION_ITEM_INT and the legacy float MISSION_ITEM.
* :mod:`autopilot.mission.convert`: which items the autopilot flies and their checks (the protocol's error codes),
  home and the global → local NED conversion, items → :mod:`autopilot.guidance.legs`.
* :mod:`autopilot.mission.protocol`: :class:`~autopilot.mission.protocol.MissionServer`, the vehicle's side of the
  protocol (upload, download, clear, set current), pure, time passed in.
* :mod:`autopilot.mission.wpl`: the QGC WPL 110 plain-text file (MAVProxy's ``wp load``/``wp save``, QGroundControl).
* :mod:`autopilot.mission.patterns`: the paper's helix as a waypoint mission.

All pure except :func:`autopilot.mission.wpl.load_wpl` / :func:`~autopilot.mission.wpl.save_wpl`, which read and
write a file.
"""
