"""The autopilot's per-cycle controller log: schema ``autopilot_cycles``, version 1.

One row per loop cycle, written by the runner (:mod:`autopilot.loop.runner`).
Every field, its width, type, unit and frame is in :data:`FIELDS` (``n`` = the
vehicle's thruster count, in the vehicle file's thruster order); the same table
is stored as JSON with the data, so a log explains itself.

Two files, both loaded by numpy in one call:

``autopilot.npz`` (the log of a finished run)
    ``np.load(path)``: one array per field (``(N,)`` or ``(N, width)``) plus
    ``schema`` (``"autopilot_cycles/1"``), ``schema_version`` (``1``),
    ``schema_json`` (the field table) and ``meta`` (JSON: scenario, controller,
    runner summary). Written once, atomically (temporary file, then rename), and
    compressed.

``cycles.npy`` (the journal, while the run is going)
    ``np.load(path)``: a structured array, one record per cycle (``a["e1"]`` is
    ``(N, 3)``). Append-only: :class:`CycleJournal` appends the new complete rows
    and then rewrites the fixed-size ``.npy`` header with the new row count, so at
    every instant the file is a valid ``.npy`` holding every row up to the last
    flush. A writer killed between the two steps leaves rows beyond the header's
    count; :func:`load_cycles` recovers them (whole rows only). Removed once
    ``autopilot.npz`` exists.

Versioning: a change that removes or redefines a field bumps :data:`SCHEMA_VERSION`;
adding a field does not (readers look fields up by name).
"""
from __future__ import annotations

import ast
import json
import math
import os
from pathlib import Path

import numpy as np

__all__ = ["SCHEMA", "SCHEMA_NAME", "SCHEMA_VERSION", "FIELDS", "ESC_FIELDS", "CycleLog", "CycleJournal", "load_cycles",
           "schema_json", "NPZ_NAME", "JOURNAL_NAME"]

SCHEMA_NAME = "autopilot_cycles"
SCHEMA_VERSION = 1
SCHEMA = f"{SCHEMA_NAME}/{SCHEMA_VERSION}"
NPZ_NAME = "autopilot.npz"
JOURNAL_NAME = "cycles.npy"

# (name, width, dtype, unit / frame, meaning). Width "n" = one per thruster.
FIELDS: tuple[tuple[str, int | str, str, str, str], ...] = (
    ("t_clock", 1, "f8", "s", "loop clock at the cycle (monotonic live; the plant's frame time in lockstep)"),
    ("t_clock_ns", 1, "i8", "ns", "the same, exact integer (replay wakes realtime cycles at it)"),
    ("deadline_ns", 1, "i8", "ns", "realtime: the scheduler deadline the cycle served (0 in lockstep)"),
    ("t_ref", 1, "f8", "s", "reference time (NaN while unknown)"),
    ("mode", 1, "u1", "-", "mode after the cycle's transitions: 0 WAIT_SENSORS, 1 ACTIVE, 2 FAILSAFE"),
    ("stepped", 1, "u1", "-", "1 if the control law ran this cycle"),
    ("eta1", 3, "f8", "m, NED", "law input: position η1 as used"),
    ("R", 9, "f8", "-, body FRD → NED", "law input: attitude, row-major"),
    ("v1", 3, "f8", "m/s, body FRD", "law input: linear velocity Rᵀ v_ned"),
    ("v2", 3, "f8", "rad/s, body FRD", "law input: body rates"),
    ("input_age_us", 1, "f8", "µs", "age of the oldest required input when the law used it"),
    ("est_eta1", 3, "f8", "m, NED", "filtered position (what the law saw)"),
    ("est_v1", 3, "f8", "m/s, body FRD", "filtered linear velocity"),
    ("est_v2", 3, "f8", "rad/s, body FRD", "filtered body rates"),
    ("eta_d", 3, "f8", "m, NED", "reference position the law tracked (approach blend included)"),
    ("e1", 3, "f8", "m, body FRD", "position error e1 = Rᵀ(η1 − η_d)"),
    ("e2", 3, "f8", "m/s, body FRD", "velocity error e2"),
    ("e3", 3, "f8", "rad/s, body FRD", "rate error e3 = v2 − v2d"),
    ("e_norms", 3, "f8", "m, m/s, rad/s", "‖e1‖, ‖e2‖, ‖e3‖"),
    ("f1_hat", 3, "f8", "N, body FRD", "NN1 estimate f̂1 (NaN for controllers without one)"),
    ("f2_hat", 3, "f8", "N·m, body FRD", "NN2 estimate f̂2 (NaN for controllers without one)"),
    ("w_norms", 4, "f8", "-", "‖Ŵ1‖_F, ‖V̂1‖_F, ‖Ŵ2‖_F, ‖V̂2‖_F (NaN without NNs)"),
    ("wrench", 5, "f8", "N, N·m, body FRD", "commanded [T_x, T_z, τ_x, τ_y, τ_z]"),
    ("wrench_achieved", 5, "f8", "N, N·m, body FRD", "what the allocation and thruster model deliver"),
    ("thrust_N", "n", "f8", "N", "per-thruster thrust sent (after lag compensation)"),
    ("controls", "n", "f8", "normalised [-1, 1]", "per-thruster command as sent (0 when not ACTIVE)"),
    ("saturated", "n", "u1", "-", "per-thruster saturation flag"),
    ("saturated_any", 1, "u1", "-", "any thruster saturated"),
    ("jitter_us", 1, "f8", "µs", "realtime: wake-up − deadline (0 in lockstep)"),
    ("overrun", 1, "u1", "-", "realtime: the previous cycle overran its period"),
    ("compute_us", 1, "f8", "µs", "wall time of the cycle's control work"),
    ("esc_rpm", "n", "f8", "rpm", "CAN output: newest esc.Status rpm of each thruster's ESC (NaN: none yet / no CAN)"),
    ("esc_voltage_V", "n", "f8", "V", "CAN output: esc.Status supply voltage"),
    ("esc_current_A", "n", "f8", "A", "CAN output: esc.Status current"),
    ("esc_temperature_K", "n", "f8", "K", "CAN output: esc.Status temperature"),
    ("esc_error_count", "n", "f8", "-", "CAN output: esc.Status error count"),
    ("esc_age_s", "n", "f8", "s", "CAN output: age of that esc.Status at the cycle"),
)

ESC_FIELDS = ("esc_rpm", "esc_voltage_V", "esc_current_A", "esc_temperature_K", "esc_error_count", "esc_age_s")
"""Telemetry of the CAN ESCs (:mod:`autopilot.routes.can`): inputs from the bus, not loop outputs."""
_NAN_FIELDS = ("f1_hat", "f2_hat", "w_norms") + ESC_FIELDS


def _width(w: int | str, n: int) -> int:
    return n if w == "n" else int(w)


def dtype_of(n_thrusters: int) -> np.dtype:
    """The structured row type of schema v1 for ``n_thrusters`` (little-endian, packed)."""
    fields = []
    for name, w, dt, _, _ in FIELDS:
        k = _width(w, n_thrusters)
        fields.append((name, "<" + dt) if k == 1 else (name, "<" + dt, (k,)))
    return np.dtype(fields)


def schema_json(n_thrusters: int) -> str:
    """The field table as JSON: ``{schema, version, n_thrusters, fields: [{name, width, dtype, unit, doc}]}``."""
    return json.dumps({
        "schema": SCHEMA_NAME, "version": SCHEMA_VERSION, "n_thrusters": n_thrusters,
        "fields": [{"name": name, "width": _width(w, n_thrusters), "dtype": dt, "unit": unit, "doc": doc}
                   for name, w, dt, unit, doc in FIELDS]})


class CycleLog:
    """In-memory per-cycle log (schema v1), one structured row per cycle.

    :meth:`row` returns writable views of a fresh row (shape ``(1,)`` for one-wide
    fields, ``(width,)`` otherwise): the runner fills them in during the cycle.
    """

    SCHEMA = SCHEMA

    def __init__(self, n_thrusters: int, capacity: int = 1024):
        self.n_thrusters = n_thrusters
        self.dtype = dtype_of(n_thrusters)
        self.widths = {name: _width(w, n_thrusters) for name, w, *_ in FIELDS}
        self._alloc(capacity)
        self.n = 0

    def _alloc(self, capacity: int) -> None:
        new = np.zeros(capacity, self.dtype)
        for f in _NAN_FIELDS:
            new[f] = math.nan
        if getattr(self, "_buf", None) is not None:
            new[: self.n] = self._buf[: self.n]
        self._buf = new
        self._cols = [(name, new[name], self.widths[name] == 1) for name in self.dtype.names]

    def row(self) -> dict[str, np.ndarray]:
        """Views on a fresh row to fill in (NaN in the estimate fields, zero elsewhere)."""
        if self.n == self._buf.shape[0]:
            self._alloc(2 * self.n)
        i = self.n
        self.n += 1
        j = i + 1
        return {name: (col[i:j] if one else col[i]) for name, col, one in self._cols}

    def records(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Rows ``[start, stop)`` as a structured array (a view: copy it to keep it)."""
        return self._buf[start: self.n if stop is None else stop]

    def arrays(self) -> dict[str, np.ndarray]:
        """One array per field: ``(N,)`` for one-wide fields, ``(N, width)`` otherwise (copies)."""
        return {name: self._buf[name][: self.n].copy() for name in self.dtype.names}

    def last(self, key: str) -> float | None:
        """Latest value of a one-wide field (None before the first row)."""
        return float(self._buf[key][self.n - 1]) if self.n else None

    def record_step(self, row: dict[str, np.ndarray], out) -> None:
        """Fill the pipeline's part of ``row`` from a :class:`autopilot.pipeline.PipelineOutput`
        (filtered state, reference, e1–e3, f̂1, f̂2, weight norms, achieved wrench, saturation)."""
        est, d = out.est, out.diag
        if est is not None:
            row["est_eta1"][:] = est.eta1
            row["est_v1"][:] = est.v1
            row["est_v2"][:] = est.v2
        row["eta_d"][:] = out.ref.eta_d
        row["wrench_achieved"][:] = out.achieved
        if out.saturated is not None:
            row["saturated"][:] = out.saturated
        if d is None:
            return
        row["e1"][:] = d.e1
        row["e2"][:] = d.e2
        row["e3"][:] = d.e3
        f1 = getattr(d, "f1_hat", None)
        if f1 is not None:
            row["f1_hat"][:] = f1
            row["f2_hat"][:] = d.f2_hat
            row["w_norms"][:] = (d.w1_norm, d.v1_norm, d.w2_norm, d.v2_norm)

    def save(self, path: str | Path, meta: dict) -> Path:
        """Write ``autopilot.npz`` (see the module docstring) atomically; returns the path."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez_compressed(tmp, schema=SCHEMA, schema_version=np.int64(SCHEMA_VERSION),
                            schema_json=schema_json(self.n_thrusters), meta=json.dumps(meta, default=str),
                            **self.arrays())
        os.replace(tmp, path)
        return path


class CycleJournal:
    """Append-only ``.npy`` of structured rows whose header is rewritten with the row count after each append.

    The header is padded to a fixed size (room for any row count), so rewriting it
    never moves the data. ``append`` writes the rows first and the header second.
    """

    def __init__(self, path: str | Path, dtype: np.dtype):
        self.path = Path(path)
        self.dtype = dtype
        self.rows = 0
        self._header_len = len(self._header(10 ** 15))
        self._fd: int | None = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o644)
        os.pwrite(self._fd, self._header(0), 0)

    def _header(self, rows: int) -> bytes:
        d = {"descr": np.lib.format.dtype_to_descr(self.dtype), "fortran_order": False, "shape": (rows,)}
        text = repr(d)
        size = getattr(self, "_header_len", None)
        if size is None:  # first call: the fixed size, a multiple of 64 with slack
            size = 64 * ((10 + len(text) + 1 + 63) // 64 + 1)
        pad = size - 10 - len(text) - 1
        body = (text + " " * pad + "\n").encode("latin1")
        return b"\x93NUMPY\x01\x00" + len(body).to_bytes(2, "little") + body

    def append(self, rows: np.ndarray) -> None:
        """Append complete rows (a structured array of :attr:`dtype`) and publish them in the header."""
        if self._fd is None or rows.shape[0] == 0:
            return
        data = memoryview(np.ascontiguousarray(rows).tobytes())
        off = self._header_len + self.rows * self.dtype.itemsize
        done = 0
        while done < len(data):
            done += os.pwrite(self._fd, data[done:], off + done)
        self.rows += rows.shape[0]
        os.pwrite(self._fd, self._header(self.rows), 0)

    def close(self, remove: bool = False) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
        if remove:
            self.path.unlink(missing_ok=True)


def _read_journal(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    with open(path, "rb") as f:
        major, minor = np.lib.format.read_magic(f)
        if (major, minor) != (1, 0):
            raise ValueError(f"{path}: .npy version {major}.{minor}, expected 1.0")
        hlen = int.from_bytes(f.read(2), "little")
        header = ast.literal_eval(f.read(hlen).decode("latin1"))
        dtype = np.dtype(np.lib.format.descr_to_dtype(header["descr"]))
        start = f.tell()
        size = os.fstat(f.fileno()).st_size
        rows = max(int(header["shape"][0]), (size - start) // dtype.itemsize)  # whole rows past the count too
        a = np.fromfile(f, dtype=dtype, count=rows)
    missing = [name for name, *_ in FIELDS if name not in dtype.names]
    if "t_clock" in missing or "stepped" in missing:
        raise ValueError(f"{path}: not an {SCHEMA_NAME} journal (fields {dtype.names})")
    arrays = {name: a[name].copy() for name in dtype.names}
    return arrays, {"journal": True, "rows_in_header": int(header["shape"][0]), "rows": int(rows),
                    "schema": SCHEMA}


def load_cycles(path: str | Path) -> tuple[dict[str, np.ndarray], dict]:
    """``(arrays, meta)`` of a per-cycle log: ``autopilot.npz``, a ``cycles.npy`` journal, or a run directory.

    Raises ValueError on another schema or a newer version than this reader knows.
    """
    p = Path(path)
    if p.is_dir():
        if (p / NPZ_NAME).is_file():
            p = p / NPZ_NAME
        elif (p / JOURNAL_NAME).is_file():
            p = p / JOURNAL_NAME
        else:
            raise FileNotFoundError(f"{path}: no {NPZ_NAME} or {JOURNAL_NAME}")
    if p.suffix == ".npy":
        return _read_journal(p)
    with np.load(p, allow_pickle=False) as z:
        schema = str(z["schema"])
        name, _, version = schema.partition("/")
        if name != SCHEMA_NAME or not version.isdigit():
            raise ValueError(f"{p}: schema {schema!r}, expected {SCHEMA!r}")
        if int(version) > SCHEMA_VERSION:
            raise ValueError(f"{p}: schema version {version} is newer than this reader ({SCHEMA_VERSION})")
        skip = ("schema", "schema_version", "schema_json", "meta")
        return {k: z[k] for k in z.files if k not in skip}, json.loads(str(z["meta"]))
