"""The autopilot's per-cycle controller log: schema ``autopilot_cycles``, version 1.

One row per logged loop cycle, written by the runner (:mod:`autopilot.loop.runner`).
Every field, its width, type, unit and frame is in :data:`FIELDS` (``n`` = the
vehicle's thruster count, in the vehicle file's thruster order); the same table
is stored as JSON with the data, so a log explains itself.

Which cycles have a row (:class:`LogRate`): with ``--log-rate full`` every cycle;
by default every cycle of the first :data:`HEAD_S` seconds (start-up, convergence:
a short run is logged in full) and then one cycle in ``round(rate / rows_hz)``
(:data:`DEFAULT_ROWS_HZ` rows a second: one in 50 cycles at 100 Hz). The ``cycle`` field says which cycle a
row is (0, 1, …). Every cycle, logged or not, has its :data:`TIMES_FIELDS`
(when it ran, its deadline, overrun, mode, whether the law stepped) in the
``all_*`` arrays: what ``autopilot replay`` needs to run the cycles of a realtime
run at their recorded times. The tlog holds every input and every command, so
``autopilot replay RUN --out DIR`` rebuilds every row of a run logged at the
default rate (replay compares every command and the logged rows, bit for bit).

Files, each loaded by numpy in one call:

``autopilot.npz`` (the log of a finished run)
    ``np.load(path)``: one array per field (``(K,)`` or ``(K, width)``, ``K`` logged
    rows) plus ``all_<name>`` (``(N,)``, ``N`` cycles) for each of
    :data:`TIMES_FIELDS` (the two times in ns as ``all_<name>_diff``, the first value
    and then the differences, which compress to a few bytes a cycle where the times
    themselves take four: ``np.cumsum`` gives them back, and :func:`load_cycles`
    does), ``schema`` (``"autopilot_cycles/1"``), ``schema_version``
    (``1``), ``schema_json`` (the field table), ``log_rate`` (JSON: the
    :class:`LogRate`) and ``meta`` (JSON: scenario, controller, runner summary).
    Written once, atomically (temporary file, then rename), and compressed.

``cycles.npy`` and ``cycle_times.npy`` (the journals, while the run is going)
    ``np.load(path)``: structured arrays, one record per logged row (``a["e1"]`` is
    ``(K, 3)``) and one per cycle (:data:`TIMES_FIELDS`). Append-only:
    :class:`CycleJournal` appends the new complete records and then rewrites the
    fixed-size ``.npy`` header with the new count, so at every instant the file is
    a valid ``.npy`` holding every record up to the last flush. A writer killed
    between the two steps leaves records beyond the header's count;
    :func:`load_cycles` recovers them (whole records only). A journal that
    reaches :data:`autopilot.logs.segments.JOURNAL_SEGMENT_BYTES` is sealed as
    ``cycles.000001.npy`` (…) and compressed to ``cycles.000001.npy.xz`` in the
    background (:mod:`autopilot.logs.segments`); :func:`load_cycles` reads the
    segments and the live journal in order. Removed once ``autopilot.npz`` exists.

In memory (:class:`CycleLog`): every row, or, for a recorded run
(:meth:`CycleLog.bound`), a ring of the newest :data:`RING_ROWS` rows, the
completed rows handed on to the journals: the memory a long run takes does not
grow with its length.

Versioning: a change that removes or redefines a field bumps :data:`SCHEMA_VERSION`;
adding a field does not (readers look fields up by name). A log written before
``cycle`` and ``all_*`` existed has a row for every cycle: :func:`load_cycles`
adds both (``cycle`` = 0, 1, …).
"""
from __future__ import annotations

import ast
import io
import json
import math
import os
import zipfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from autopilot.logs.segments import next_segment_number, read_segment, segment_name, segment_paths

__all__ = ["SCHEMA", "SCHEMA_NAME", "SCHEMA_VERSION", "FIELDS", "ESC_FIELDS", "TIMES_FIELDS", "CycleLog",
           "CycleJournal", "LogRate", "load_cycles", "load_times", "schema_json", "write_npz", "NPZ_NAME", "JOURNAL_NAME",
           "TIMES_NAME", "HEAD_S", "DEFAULT_ROWS_HZ", "RING_ROWS", "dtype_of", "times_dtype"]

SCHEMA_NAME = "autopilot_cycles"
SCHEMA_VERSION = 1
SCHEMA = f"{SCHEMA_NAME}/{SCHEMA_VERSION}"
NPZ_NAME = "autopilot.npz"
JOURNAL_NAME = "cycles.npy"
TIMES_NAME = "cycle_times.npy"

HEAD_S = 20.0
"""Seconds of loop time from the start of a run logged at every cycle whatever the log rate."""
DEFAULT_ROWS_HZ = 2.0
"""Rows per second after the head, by default (one in 50 cycles at 100 Hz): with the tlog (0.74 MB a minute of
bluerov-helix at 100 Hz, compressed) the run directory stays under 1 MB a minute (measured 0.96 over 20 minutes
of realtime flight, ``tools/bench_long_run.py``)."""
RING_ROWS = 4096
"""Rows a recorded run keeps in memory (41 s at 100 Hz; 3.6 MB with 6 thrusters)."""

# (name, width, dtype, unit / frame, meaning). Width "n" = one per thruster.
FIELDS: tuple[tuple[str, int | str, str, str, str], ...] = (
    ("cycle", 1, "i8", "-", "index of the cycle since the start of the run (rows may be every k-th: LogRate)"),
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
TIMES_FIELDS = ("t_clock_ns", "deadline_ns", "overrun", "mode", "stepped")
"""Kept for every cycle, logged or not (``all_<name>``): when each cycle ran and what it did."""
_DIFF_FIELDS = ("t_clock_ns", "deadline_ns")  # stored in autopilot.npz as differences (see the module docstring)
_NAN_FIELDS = ("f1_hat", "f2_hat", "w_norms") + ESC_FIELDS
_META_KEYS = ("schema", "schema_version", "schema_json", "meta", "log_rate")


def _width(w: int | str, n: int) -> int:
    return n if w == "n" else int(w)


def dtype_of(n_thrusters: int) -> np.dtype:
    """The structured row type of schema v1 for ``n_thrusters`` (little-endian, packed)."""
    fields = []
    for name, w, dt, _, _ in FIELDS:
        k = _width(w, n_thrusters)
        fields.append((name, "<" + dt) if k == 1 else (name, "<" + dt, (k,)))
    return np.dtype(fields)


def times_dtype() -> np.dtype:
    """The record type of ``cycle_times.npy``: :data:`TIMES_FIELDS`, as in the row type."""
    kinds = {name: dt for name, _, dt, _, _ in FIELDS}
    return np.dtype([(name, "<" + kinds[name]) for name in TIMES_FIELDS])


def schema_json(n_thrusters: int) -> str:
    """The field table as JSON: ``{schema, version, n_thrusters, fields: [{name, width, dtype, unit, doc}]}``."""
    return json.dumps({
        "schema": SCHEMA_NAME, "version": SCHEMA_VERSION, "n_thrusters": n_thrusters,
        "fields": [{"name": name, "width": _width(w, n_thrusters), "dtype": dt, "unit": unit, "doc": doc}
                   for name, w, dt, unit, doc in FIELDS],
        "times_fields": list(TIMES_FIELDS)})


@dataclass(frozen=True)
class LogRate:
    """Which cycles get a row (see the module docstring).

    Attributes
    ----------
    rows_hz : rows per second after the head; None = every cycle (``full``).
    head_s : loop seconds from the start logged at every cycle.
    """

    rows_hz: float | None = DEFAULT_ROWS_HZ
    head_s: float = HEAD_S

    @classmethod
    def parse(cls, text: str | float | None) -> "LogRate":
        """``"full"`` (every cycle), ``"default"`` / None (:data:`DEFAULT_ROWS_HZ`), or rows per second (> 0)."""
        if text is None or text == "default":
            return cls()
        if isinstance(text, str) and text.strip().lower() == "full":
            return cls(None)
        try:
            hz = float(text)
        except ValueError:
            raise ValueError(f"log rate {text!r}: expected 'full', 'default' or rows per second") from None
        if not hz > 0 or not math.isfinite(hz):
            raise ValueError(f"log rate {text!r}: rows per second must be > 0")
        return cls(hz)

    def every(self, rate_hz: float) -> int:
        """After the head, one row every this many cycles (1 = every cycle)."""
        return 1 if self.rows_hz is None else max(1, round(rate_hz / self.rows_hz))

    def head_cycles(self, rate_hz: float) -> int:
        return math.ceil(self.head_s * rate_hz - 1e-9)

    def keep(self, cycles: np.ndarray, rate_hz: float) -> np.ndarray:
        """Boolean mask: which of the cycle indices ``cycles`` get a row."""
        every, head = self.every(rate_hz), self.head_cycles(rate_hz)
        return (cycles < head) | ((cycles - head) % every == 0)

    def plant_text(self) -> str:
        """The same rate as ``hil_plant.truth_log`` reads it: ``"full"`` or rows per second (its head is its own)."""
        return "full" if self.rows_hz is None else repr(float(self.rows_hz))

    def as_dict(self, rate_hz: float | None = None) -> dict:
        d = asdict(self)
        d["full"] = self.rows_hz is None
        if rate_hz is not None:
            d.update(every=self.every(rate_hz), head_cycles=self.head_cycles(rate_hz), rate_hz=float(rate_hz))
        return d


class Row:
    """One row of a :class:`CycleLog` as a read-only mapping field → writable view (``(1,)`` for a one-wide
    field, ``(width,)`` otherwise). A view is made when a field is looked up: a cycle fills a dozen of the
    row's ~40 fields, and making every view up front was a tenth of the loop's own time in lockstep."""

    __slots__ = ("_cols", "_k")

    def __init__(self, cols: dict, k: int):
        self._cols, self._k = cols, k

    def __getitem__(self, name: str) -> np.ndarray:
        col, one = self._cols[name]
        k = self._k
        return col[k:k + 1] if one else col[k]

    def __contains__(self, name) -> bool:
        return name in self._cols

    def __iter__(self):
        return iter(self._cols)

    def __len__(self) -> int:
        return len(self._cols)

    def keys(self):
        return self._cols.keys()

    def items(self):
        return ((name, self[name]) for name in self._cols)


class CycleLog:
    """In-memory per-cycle log (schema v1), one structured row per cycle.

    :meth:`row` returns writable views of a fresh row (shape ``(1,)`` for one-wide
    fields, ``(width,)`` otherwise): the runner fills them in during the cycle.

    Unbounded (the default: tests, replay) it keeps every row. After :meth:`bound`
    (a recorded run, :class:`autopilot.logs.recorder.RunRecorder`) it keeps the
    newest ``ring_rows`` rows: :attr:`first` is the index of the oldest row held,
    :meth:`records`, :meth:`arrays` and :meth:`last` see the rows held, and
    :meth:`take` hands the completed rows on (each once, in order).

    Attributes
    ----------
    n : rows started so far (cycles), including the one being filled.
    """

    SCHEMA = SCHEMA

    def __init__(self, n_thrusters: int, capacity: int = 1024):
        self.n_thrusters = n_thrusters
        self.dtype = dtype_of(n_thrusters)
        self.widths = {name: _width(w, n_thrusters) for name, w, *_ in FIELDS}
        self._blank = np.zeros(1, self.dtype)
        for f in _NAN_FIELDS:
            self._blank[f] = math.nan
        self._ring: int | None = None
        self._taken = 0
        self._on_full: Callable[[], None] | None = None
        self._buf = None
        self.n = 0
        self._alloc(capacity)

    @property
    def first(self) -> int:
        """Index of the oldest row held (0 unless bounded and more than ``ring_rows`` rows were started)."""
        return 0 if self._ring is None else max(0, self.n - self._ring)

    @property
    def complete(self) -> bool:
        """Every row since the start is held in memory."""
        return self.first == 0

    @property
    def taken(self) -> int:
        """Rows handed on by :meth:`take` so far."""
        return self._taken

    def _alloc(self, capacity: int) -> None:
        new = np.repeat(self._blank, capacity)
        if self._buf is not None:
            new[: self.n] = self._buf[: self.n]
        self._buf = new
        self._cols = {name: (new[name], self.widths[name] == 1) for name in self.dtype.names}

    def bound(self, ring_rows: int = RING_ROWS, on_full: Callable[[], None] | None = None) -> None:
        """Keep only the newest ``ring_rows`` rows from now on; ``on_full()`` is called when the oldest held row
        would be overwritten before :meth:`take` handed it on (it must take it)."""
        if ring_rows < 2:
            raise ValueError("ring_rows must be >= 2")
        if self.n > ring_rows:
            raise ValueError(f"{self.n} rows already: bound() before the run ({ring_rows} rows)")
        buf = np.repeat(self._blank, ring_rows)
        buf[: self.n] = self._buf[: self.n]
        self._buf = buf
        self._cols = {name: (buf[name], self.widths[name] == 1) for name in self.dtype.names}
        self._ring = ring_rows
        self._on_full = on_full

    def row(self) -> Row:
        """Views on a fresh row to fill in (NaN in the estimate fields, zero elsewhere; ``cycle`` set): a
        :class:`Row`, read as a dict of field → view."""
        i = self.n
        if self._ring is None:
            if i == self._buf.shape[0]:
                self._alloc(2 * i)
            k = i
        else:
            k = i % self._ring
            if i >= self._ring:
                if i - self._ring >= self._taken and self._on_full is not None:
                    self._on_full()
                if i - self._ring >= self._taken:
                    raise RuntimeError("cycle log: the oldest row was never taken (ring full)")
                self._buf[k] = self._blank[0]
        self.n += 1
        self._buf["cycle"][k] = i
        return Row(self._cols, k)

    def _span(self, start: int, stop: int) -> np.ndarray:
        """Rows ``[start, stop)`` (held ones) as one array: a view unless the ring wraps inside."""
        if stop <= start:
            return self._buf[0:0]
        if self._ring is None:
            return self._buf[start:stop]
        if start < self.first or stop > self.n:
            raise IndexError(f"rows {start}..{stop}: only {self.first}..{self.n} are held")
        a, r = start % self._ring, self._ring
        if a + (stop - start) <= r:
            return self._buf[a: a + stop - start]
        return np.concatenate([self._buf[a:], self._buf[: a + stop - start - r]])

    def records(self, start: int | None = None, stop: int | None = None) -> np.ndarray:
        """Rows ``[start, stop)`` (default: every row held) as a structured array (a view unless the ring
        wraps inside: copy it to keep it)."""
        return self._span(self.first if start is None else start, self.n if stop is None else stop)

    def take(self, stop: int) -> tuple[int, np.ndarray]:
        """The rows not yet handed on, up to (not including) ``stop``, and the index of the first: each row once."""
        start = self._taken
        if stop <= start:
            return start, self._buf[0:0]
        rows = self._span(start, stop).copy()
        self._taken = stop
        return start, rows

    def arrays(self) -> dict[str, np.ndarray]:
        """One array per field of the rows held: ``(N,)`` for one-wide fields, ``(N, width)`` otherwise (copies)."""
        rows = self.records()
        return {name: rows[name].copy() for name in self.dtype.names}

    def last(self, key: str) -> float | None:
        """Latest value of a one-wide field (None before the first row)."""
        if not self.n:
            return None
        k = self.n - 1 if self._ring is None else (self.n - 1) % self._ring
        return float(self._buf[key][k])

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
        """Write ``autopilot.npz`` (see the module docstring) of every row, atomically; returns the path.

        Only for a log that holds every row (unbounded, or bounded and not yet wrapped).
        """
        if not self.complete:
            raise ValueError(f"the log holds rows {self.first}..{self.n} only: write it from its journals")
        rows = self.records()
        return write_npz(path, rows, {f: rows[f] for f in TIMES_FIELDS}, self.n_thrusters, meta,
                         LogRate(None).as_dict())


def write_npz(path: str | Path, rows: np.ndarray, times: dict[str, np.ndarray], n_thrusters: int, meta: dict,
              log_rate: dict | None = None) -> Path:
    """``autopilot.npz`` of structured ``rows`` (any array-like of the row type, e.g. a memory map) and the
    per-cycle ``times`` (:data:`TIMES_FIELDS` → ``(N,)``), written through a temporary file and a rename.

    The arrays are written field by field from ``rows`` (numpy copies a strided field in bounded chunks), so
    a memory-mapped journal of any length is written without loading it.
    """
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp.npz")
    small = {"schema": np.array(SCHEMA), "schema_version": np.int64(SCHEMA_VERSION),
             "schema_json": np.array(schema_json(n_thrusters)), "meta": np.array(json.dumps(meta, default=str)),
             "log_rate": np.array(json.dumps(log_rate or {}))}
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED, allowZip64=True) as zf:
        def put(name: str, a) -> None:
            with zf.open(name + ".npy", "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.asanyarray(a), allow_pickle=False)

        for k, v in small.items():
            put(k, v)
        for name in rows.dtype.names:
            put(name, rows[name])
        for name, v in times.items():
            if name in _DIFF_FIELDS:
                a = np.asarray(v, np.int64)
                put("all_" + name + "_diff", np.diff(a, prepend=np.int64(0)) if a.size else a)
            else:
                put("all_" + name, v)
    os.replace(tmp, path)
    return path


class CycleJournal:
    """Append-only ``.npy`` of structured records whose header is rewritten with the count after each append.

    The header is padded to a fixed size (room for any count), so rewriting it
    never moves the data. ``append`` writes the records first and the header second.
    :meth:`seal` renames the file to its next segment and starts an empty one
    (:mod:`autopilot.logs.segments`).
    """

    def __init__(self, path: str | Path, dtype: np.dtype):
        self.path = Path(path)
        self.dtype = dtype
        self.rows = 0  #: records in the live file
        self.total = 0  #: records in every segment and the live file
        self.segments = 0
        self._header_len = len(self._header(10 ** 15))
        self._fd: int | None = None
        self._open()

    def _open(self) -> None:
        self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o644)
        os.pwrite(self._fd, self._header(0), 0)
        self.rows = 0

    def _header(self, rows: int) -> bytes:
        d = {"descr": np.lib.format.dtype_to_descr(self.dtype), "fortran_order": False, "shape": (rows,)}
        text = repr(d)
        size = getattr(self, "_header_len", None)
        if size is None:  # first call: the fixed size, a multiple of 64 with slack
            size = 64 * ((10 + len(text) + 1 + 63) // 64 + 1)
        pad = size - 10 - len(text) - 1
        body = (text + " " * pad + "\n").encode("latin1")
        return b"\x93NUMPY\x01\x00" + len(body).to_bytes(2, "little") + body

    @property
    def file_bytes(self) -> int:
        return self._header_len + self.rows * self.dtype.itemsize

    def append(self, rows: np.ndarray) -> None:
        """Append complete records (a structured array of :attr:`dtype`) and publish them in the header."""
        if self._fd is None or rows.shape[0] == 0:
            return
        data = memoryview(np.ascontiguousarray(rows).tobytes())
        off = self._header_len + self.rows * self.dtype.itemsize
        done = 0
        while done < len(data):
            done += os.pwrite(self._fd, data[done:], off + done)
        self.rows += rows.shape[0]
        self.total += rows.shape[0]
        os.pwrite(self._fd, self._header(self.rows), 0)

    def seal(self) -> Path:
        """Rename the file to its next segment (``cycles.000001.npy``, …) and go on in a new, empty one."""
        os.close(self._fd)
        self.segments += 1
        sealed = segment_name(self.path, next_segment_number(self.path))
        os.replace(self.path, sealed)
        self._open()
        return sealed

    def close(self, remove: bool = False) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
        if remove:
            self.path.unlink(missing_ok=True)


def _read_npy_records(data: bytes | memoryview, where: str) -> tuple[np.ndarray, int]:
    """Records of a journal's bytes (whole records past the header's count too) and the header's count."""
    f = io.BytesIO(data)
    major, minor = np.lib.format.read_magic(f)
    if (major, minor) != (1, 0):
        raise ValueError(f"{where}: .npy version {major}.{minor}, expected 1.0")
    hlen = int.from_bytes(f.read(2), "little")
    header = ast.literal_eval(f.read(hlen).decode("latin1"))
    dtype = np.dtype(np.lib.format.descr_to_dtype(header["descr"]))
    start = f.tell()
    rows = max(int(header["shape"][0]), (len(data) - start) // dtype.itemsize)
    a = np.frombuffer(data, dtype=dtype, count=rows, offset=start)
    return a, int(header["shape"][0])


def _read_journal_files(live: Path) -> tuple[np.ndarray | None, int]:
    """The records of a journal's segments and live file, concatenated (None if there is none)."""
    parts, last_count = [], 0
    for p in segment_paths(live):
        a, last_count = _read_npy_records(read_segment(p), str(p))
        parts.append(a)
    if not parts:
        return None, 0
    return (parts[0].copy() if len(parts) == 1 else np.concatenate(parts)), last_count


def _with_times(arrays: dict[str, np.ndarray], times: dict[str, np.ndarray] | None) -> dict[str, np.ndarray]:
    """Add ``cycle`` and ``all_*`` where missing: from ``times`` if given, else from the rows (a log written
    before they existed has a row for every cycle)."""
    n = arrays["t_clock"].shape[0]
    if "cycle" not in arrays:
        arrays["cycle"] = np.arange(n, dtype=np.int64)
    for f in TIMES_FIELDS:
        key = "all_" + f
        if key in arrays:
            continue
        if times is not None:
            arrays[key] = times[f]
        elif f in arrays:
            arrays[key] = arrays[f].copy()
    return arrays


def _read_journal(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    """A run's journals (rows: ``path`` and its segments; every cycle: ``cycle_times.npy`` beside it)."""
    a, in_header = _read_journal_files(path)
    if a is None:
        raise FileNotFoundError(f"{path}: no journal")
    dtype = a.dtype
    missing = [name for name, *_ in FIELDS if name not in dtype.names]
    if "t_clock" in missing or "stepped" in missing:
        raise ValueError(f"{path}: not an {SCHEMA_NAME} journal (fields {dtype.names})")
    arrays = {name: a[name].copy() for name in dtype.names}
    t, _ = _read_journal_files(path.with_name(TIMES_NAME)) if path.name == JOURNAL_NAME else (None, 0)
    times = None
    if t is not None:
        # the two journals are flushed together, the times first; after a kill between the two the times may
        # hold cycles past the last row: keep them (they are complete records of cycles that ran)
        times = {f: t[f].copy() for f in t.dtype.names}
    return _with_times(arrays, times), {"journal": True, "rows_in_header": in_header, "rows": int(a.shape[0]),
                                        "schema": SCHEMA}


def load_cycles(path: str | Path) -> tuple[dict[str, np.ndarray], dict]:
    """``(arrays, meta)`` of a per-cycle log: ``autopilot.npz``, a ``cycles.npy`` journal, or a run directory.

    ``arrays`` holds one array per field of the logged rows, ``cycle`` (which cycle each row is) and
    ``all_<name>`` for each of :data:`TIMES_FIELDS` (every cycle); see the module docstring.
    Raises ValueError on another schema or a newer version than this reader knows.
    """
    p = Path(path)
    if p.is_dir():
        if (p / NPZ_NAME).is_file():
            p = p / NPZ_NAME
        elif segment_paths(p / JOURNAL_NAME):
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
        arrays = {k: z[k] for k in z.files if k not in _META_KEYS}
        meta = json.loads(str(z["meta"]))
    for f in _DIFF_FIELDS:
        d = arrays.pop("all_" + f + "_diff", None)
        if d is not None:
            arrays["all_" + f] = np.cumsum(d, dtype=np.int64)
    return _with_times(arrays, None), meta


def load_times(path: str | Path) -> dict[str, np.ndarray]:
    """Every cycle's :data:`TIMES_FIELDS` and its loop-clock time in s, of a run directory (``autopilot.npz``, or
    the ``cycle_times.npy`` journal and its segments while the run is being finished or after a kill) or an
    ``autopilot.npz``: ``{"t_clock_ns", "t_clock", "deadline_ns", "overrun", "mode", "stepped"}`` (``(N,)`` each).

    ``t_clock`` is ``t_clock_ns / 1e9``: what the loop logged as ``t_clock`` (it divides the same integer). This
    reads only the per-cycle times (19 bytes a cycle), not the rows, so that figures over every cycle
    (:func:`autopilot.report.flight_figures`) can be had at the end of a long run.
    """
    p = Path(path)
    times = None
    if p.is_dir() and not (p / NPZ_NAME).is_file():
        t, _ = _read_journal_files(p / TIMES_NAME)
        if t is not None:
            times = {f: t[f].copy() for f in TIMES_FIELDS}
    if times is None:
        arrays, _ = load_cycles(p)
        times = {f: arrays["all_" + f] for f in TIMES_FIELDS}
    times["t_clock"] = times["t_clock_ns"] / 1e9
    return times


def log_rate_of(path: str | Path) -> dict | None:
    """The :class:`LogRate` (as a dict) an ``autopilot.npz`` was written with (None: not stored, every cycle)."""
    with np.load(path, allow_pickle=False) as z:
        return json.loads(str(z["log_rate"])) if "log_rate" in z.files else None
