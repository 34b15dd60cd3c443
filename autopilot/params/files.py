"""``--params FILE``: parameter files in the ground stations' formats, loaded all or nothing, saved as MAVProxy's.

Two formats are read (told apart by their lines):

* MAVProxy's (``param save``, pymavlink's ``MAVParmDict.save``/``load``): one ``NAME VALUE`` per line,
  separated by spaces, tabs or a comma, ``#`` starting a comment anywhere on a line;
* QGroundControl's (``Tools → Save to file`` in its parameter editor): ``#`` comment lines (``# Onboard
  parameters for Vehicle 1`` …), then one ``SYSID<TAB>COMPID<TAB>NAME<TAB>VALUE<TAB>TYPE`` per line. Rows of
  another component than ours (``component_id``; a file saved from the whole vehicle holds the firmware's
  parameters as component 1) are skipped and counted, not errors.

Loading (:func:`load_into`) is all or nothing: every line is checked (syntax, number, a name the table knows,
no name twice, then the store's validation in file order: range, read-only, the stability check), and if any
line is bad nothing is applied and :class:`ParamFileError` lists every bad line as ``FILE:LINE: NAME: problem;
fix``. A line giving a parameter the value it has (in float32) is no change, so a saved file, read-only
parameters included, loads back. Saving (:func:`save`) writes every parameter in MAVProxy's format, sorted by
name as MAVProxy sorts, with the shortest decimal that reads back to the same double (``repr``: MAVProxy's own
``%f`` would write λ-sized and 10⁻⁴-sized values with six decimals, which does not round-trip).

I/O: reads and writes the file it is given; nothing else.
"""
from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from autopilot.params.store import ParamStore, SetContext

__all__ = ["ParamFileError", "ParamFile", "parse", "load_into", "save", "format_mavproxy"]


class ParamFileError(ValueError):
    """A parameter file that cannot be applied; ``errors`` has one line per problem."""

    def __init__(self, errors: list[str]):
        self.errors = list(errors)
        super().__init__("\n".join(self.errors))


@dataclass
class ParamFile:
    """A parsed file: ``entries`` ``(line, name, value)`` in file order; ``fmt`` ``mavproxy`` or ``qgc``."""

    path: str
    fmt: str
    entries: list[tuple[int, str, float]] = field(default_factory=list)
    skipped_other_component: int = 0


def _number(text: str) -> float | None:
    t = text.strip()
    try:
        return float(int(t[2:], 16)) if t.lower().startswith("0x") else float(t)
    except ValueError:
        return None


def parse(path: str | Path, component_id: int | None = None) -> ParamFile:
    """The entries of a MAVProxy or QGroundControl parameter file (syntax only); raises ParamFileError."""
    p = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise ParamFileError([f"{p}: cannot read: {exc.strerror or exc}"]) from None
    errors: list[str] = []
    fmt = None
    out = ParamFile(p, "mavproxy")
    for n, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split("\t") if "\t" in line and len(line.split("\t")) == 5 else line.replace(",", " ").split()
        parts = [x.strip() for x in parts]
        kind = "qgc" if len(parts) == 5 else "mavproxy" if len(parts) == 2 else None
        if kind is None:
            errors.append(f"{p}:{n}: {line[:40]!r}: expected 'NAME VALUE' (MAVProxy) or 'SYSID COMPID NAME VALUE "
                          f"TYPE' (QGroundControl); fix the line or comment it out with '#'")
            continue
        if fmt is None:
            fmt = kind
        elif kind != fmt:
            errors.append(f"{p}:{n}: a {kind} line in a {fmt} file; use one format per file")
            continue
        if kind == "qgc":
            sysid, compid, name, value, _ptype = parts
            if not (sysid.isdigit() and compid.isdigit()):
                errors.append(f"{p}:{n}: {name}: system and component ids must be integers (got {sysid!r}, "
                              f"{compid!r}); fix the line")
                continue
            if component_id is not None and int(compid) != component_id:
                out.skipped_other_component += 1
                continue
        else:
            name, value = parts
        v = _number(value)
        if v is None:
            errors.append(f"{p}:{n}: {name}: {value!r} is not a number; write a decimal number")
            continue
        out.entries.append((n, name, v))
    out.fmt = fmt or "mavproxy"
    if errors:
        raise ParamFileError(errors)
    return out


def load_into(store: ParamStore, path: str | Path, context: SetContext,
              component_id: int | None = None) -> ParamFile:
    """Parse ``path`` and set every entry in ``store``, all or nothing (module docstring); the parsed file.

    The changes are pending as any PARAM_SET (the runner's :meth:`ParamStore.apply` makes them take effect;
    before the first engage with ``ramp=False``)."""
    f = parse(path, component_id)
    p = f.path
    errors: list[str] = []
    seen: dict[str, int] = {}
    table = store.table
    for n, name, v in f.entries:
        if name not in table:
            close = difflib.get_close_matches(name.upper(), [d.name for d in table], n=1)
            hint = f"did you mean {close[0]}?" if close else "see docs/parameters.md for the names"
            errors.append(f"{p}:{n}: {name}: unknown parameter; {hint}")
        elif name in seen:
            errors.append(f"{p}:{n}: {name}: set twice (first on line {seen[name]}); keep one line")
        else:
            seen[name] = n
    if errors:
        raise ParamFileError(errors)
    snap = store.snapshot()
    for n, name, v in f.entries:
        if math.isfinite(v) and np.float32(v) == np.float32(store.get(name)):
            continue  # the value it has: no change (a saved file loads back, read-only parameters included)
        r = store.set(name, v, context)
        if not r.accepted:
            d = table[name]
            reason = r.reason[len(name) + 2:] if r.reason.startswith(name + ": ") else r.reason
            fix = (f"remove the line (read-only: {d.reason})" if d.change == "readonly"
                   else f"use a value in {d.range_text()}" if "outside" in reason or "not" in reason.split(",")[0]
                   else "change the value as the reason says")
            errors.append(f"{p}:{n}: {name}: {reason}; {fix}")
    if errors:
        store.restore(snap)
        raise ParamFileError(errors)
    return f


def format_mavproxy(store: ParamStore, header: str = "") -> str:
    """Every parameter as MAVProxy's ``NAME VALUE`` lines, sorted by name (module docstring)."""
    lines = [f"# {h}" for h in header.splitlines()] if header else []
    for name in sorted(d.name for d in store.table):
        lines.append(f"{name:<16s} {_value_text(store.get(name))}")
    return "\n".join(lines) + "\n"


def _value_text(v: float) -> str:
    if float(v).is_integer() and abs(v) < 1e15:
        return f"{v:.1f}"
    return repr(float(v))


def save(store: ParamStore, path: str | Path, header: str = "") -> None:
    """Write ``store``'s values to ``path`` in MAVProxy's format."""
    Path(path).write_text(format_mavproxy(store, header), encoding="utf-8")
