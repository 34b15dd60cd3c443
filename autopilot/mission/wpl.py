"""QGC WPL 110: the plain-text mission file of MAVProxy's ``wp load``/``wp save``, QGroundControl's and Mission
Planner's ``.waypoints`` export.

Format (one item a line after the ``QGC WPL 110`` header; fields separated by tabs, any whitespace read)::

    seq  current  frame  command  param1  param2  param3  param4  x  y  z  autocontinue

``x``/``y`` are latitude/longitude in degrees in the global frames, metres in the local ones (north, east for
MAV_FRAME_LOCAL_NED), the raw param5/param6 for commands without a location; ``z`` metres (altitude up in the
global frames, down in LOCAL_NED). Lines starting with ``#`` are comments, blank lines are skipped. As
pymavlink's ``mavwp.MAVWPLoader`` (MAVProxy's reader) does, a command 0 at seq 0 (Mission Planner's home) is
read as MAV_CMD_NAV_WAYPOINT. Unlike it, the seq column must count from 0 (MAVProxy renumbers silently; a
gap usually means a hand-edited file lost a line), and every error names the file, the line, the field and
the fix.

Why not ``mavwp`` itself: it reads only from a path, stamps ``time.time()`` on every item, keeps x/y as
floats (a float32 on the wire is ~0.4 m of latitude) and reports "invalid waypoint line with 11 values" with
no line number. Its reading is the oracle of ``tests/test_mission_wpl.py``: both readers give the same items
on the same files.

Writing: latitude/longitude with 7 decimals (exactly the MISSION_ITEM_INT's 1e-7°), local x/y with 4 (its
1e-4 m), params and z in the shortest decimal that gives back the same float32 (``nan`` for a NaN), so that
write → read returns the same items bit for bit. MAVProxy's ``wp save`` writes ``%f`` (6 decimals, 0.11 m).

:func:`parse_wpl` / :func:`format_wpl` are pure (text in, text out); :func:`load_wpl` / :func:`save_wpl` read
and write the file.
"""
from __future__ import annotations

import math
import struct
from pathlib import Path
from typing import Sequence

from auv.wire.mavlink import mavlink2
from autopilot.mission.items import (LOCAL_XY_SCALE, BadItem, MissionItem, item_from_floats, x_value, xy_scale,
                                     y_value)

__all__ = ["WplError", "HEADER", "parse_wpl", "format_wpl", "load_wpl", "save_wpl"]

HEADER = "QGC WPL 110"
_FIELDS = ("seq", "current", "frame", "command", "param1", "param2", "param3", "param4", "x", "y", "z",
           "autocontinue")
_INT_FIELDS = {"seq", "current", "frame", "command", "autocontinue"}


_FIELD_OF_RESULT = {mavlink2.MAV_MISSION_INVALID_PARAM1: "param1", mavlink2.MAV_MISSION_INVALID_PARAM2: "param2",
                    mavlink2.MAV_MISSION_INVALID_PARAM3: "param3", mavlink2.MAV_MISSION_INVALID_PARAM4: "param4",
                    mavlink2.MAV_MISSION_INVALID_PARAM5_X: "x", mavlink2.MAV_MISSION_INVALID_PARAM6_Y: "y",
                    mavlink2.MAV_MISSION_INVALID_PARAM7: "z"}


class WplError(ValueError):
    """A mission file that cannot be read: ``source:line: field ...: problem; fix``."""


def parse_wpl(text: str, source: str = "<mission>") -> list[MissionItem]:
    """The items of a QGC WPL 110 text (``source`` names it in errors). Raises :class:`WplError`."""
    lines = text.splitlines()
    first = lines[0].lstrip("\ufeff").strip() if lines else ""
    if first != HEADER:
        raise WplError(f"{source}:1: header {first[:40]!r}: not a QGC WPL 110 file; the first line must be "
                       f"'{HEADER}' (QGC WPL 100 and the protobuf format are not read: re-save with MAVProxy "
                       "'wp save' or QGroundControl)")
    items: list[MissionItem] = []
    for number, raw in enumerate(lines[1:], start=2):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        where = f"{source}:{number}"
        cols = line.split()
        if len(cols) != len(_FIELDS):
            raise WplError(f"{where}: {len(cols)} fields, expected 12 ({' '.join(_FIELDS)}); fix the line "
                           "(tab-separated, one item a line)")
        values: dict[str, float | int] = {}
        for name, col in zip(_FIELDS, cols):
            try:
                values[name] = _int(col) if name in _INT_FIELDS else float(col)
            except ValueError:
                kind = "an integer" if name in _INT_FIELDS else "a number (or nan)"
                raise WplError(f"{where}: field {name} = {col!r}: not {kind}; write {kind} there") from None
        if values["seq"] != len(items):
            raise WplError(f"{where}: field seq = {values['seq']}: expected {len(items)}; number the items "
                           "0, 1, 2, ... in file order")
        if values["seq"] == 0 and values["command"] == 0:
            values["command"] = mavlink2.MAV_CMD_NAV_WAYPOINT  # Mission Planner's home, as mavwp reads it
        try:
            items.append(item_from_floats(
                values["seq"], values["frame"], values["command"], values["current"], values["autocontinue"],
                values["param1"], values["param2"], values["param3"], values["param4"],
                values["x"], values["y"], values["z"]))
        except BadItem as e:
            field = _FIELD_OF_RESULT.get(e.result, "param")
            unit = _unit(values["frame"], values["command"]) if field in ("x", "y") else "number"
            raise WplError(f"{where}: field {field}: {e.reason}; write a finite {unit} within range") from None
    return items


def _int(col: str) -> int:
    """An integer column; ``3.0`` (written by some tools) is read as 3, ``3.5`` refused."""
    try:
        return int(col)
    except ValueError:
        v = float(col)
        if not v.is_integer():
            raise
        return int(v)


def _unit(frame: int, command: int) -> str:
    s = xy_scale(frame, command)
    return "value in metres" if s == LOCAL_XY_SCALE else ("value in degrees" if s > 1 else "number")


def _f32_text(v: float) -> str:
    """Shortest decimal of float32 ``v`` that reads back as the same float32."""
    if math.isnan(v):
        return "nan"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    packed = struct.pack("<f", v)
    for digits in range(1, 10):
        s = f"{v:.{digits}g}"
        if struct.pack("<f", float(s)) == packed:
            return s
    return repr(v)


def _xy_text(item: MissionItem, v: float, raw: int) -> str:
    s = xy_scale(item.frame, item.command)
    if s == LOCAL_XY_SCALE:
        return f"{v:.4f}"
    return f"{v:.7f}" if s > 1 else str(raw)


def format_wpl(items: Sequence[MissionItem]) -> str:
    """QGC WPL 110 text of ``items`` (tab-separated, newline-terminated)."""
    out = [HEADER]
    for it in items:
        out.append("\t".join((
            str(it.seq), str(it.current), str(it.frame), str(it.command),
            _f32_text(it.param1), _f32_text(it.param2), _f32_text(it.param3), _f32_text(it.param4),
            _xy_text(it, x_value(it), it.x), _xy_text(it, y_value(it), it.y), _f32_text(it.z),
            str(it.autocontinue))))
    return "\n".join(out) + "\n"


def load_wpl(path: str | Path) -> list[MissionItem]:
    """Read a QGC WPL 110 file. Raises :class:`WplError` (also for a file that cannot be read)."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise WplError(f"{path}: cannot read the mission file: {e}") from None
    return parse_wpl(text, str(path))


def save_wpl(path: str | Path, items: Sequence[MissionItem]) -> None:
    """Write ``items`` as a QGC WPL 110 file."""
    Path(path).write_text(format_wpl(items), encoding="utf-8")
