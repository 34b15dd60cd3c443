"""Ground-truth log of the HIL plant: one row per logged frame (schema ``hil_truth/2``).

Written into the run directory as it goes and, when the plant stops (end of run,
SIGTERM, SIGINT, peer loss or divergence), as ``truth.npz`` (compressed numpy
arrays, plus ``schema`` and a JSON ``meta`` string). Columns of the logged rows:

========== ========= ==========================================================
key        shape     meaning
========== ========= ==========================================================
frame      (K,)      frame index k of the row (t = k·dt)
t          (K,)      plant time of the sensor frame (s)
x          (K, 13)   true state ``[η1 NED m, q w-x-y-z, v1 body m/s, v2 body rad/s]`` at t
eta_d      (K, 3)    the scenario's reference at t (NED, m)
thrust_N   (K, n)    thrust of each thruster at t (N; the plant's own thruster order)
command    (K, n)    normalised command applied for the period after t (0 when stopped)
armed      (K,)      vehicle armed during that period
sent_ns    (K,)      CLOCK_MONOTONIC when the frame was sent (ns; system-wide on Linux)
cmd_rx_ns  (M,)      CLOCK_MONOTONIC at each HIL_ACTUATOR_CONTROLS received (ns), during the head
all_t      (N,)      every frame: its plant time (s); stored only if it is not ``k·dt`` (``meta["dt_s"]``)
all_pos_err_m (N,)   every frame: true position error ‖η1 − η_d‖ (m), as ``autopilot.report`` computes it
========== ========= ==========================================================

Which frames get a row: every frame of the first ``head_s`` (20 s) of plant time,
then one frame in ``round(rate / rows_hz)`` (2 rows a second by default; ``full``:
every frame), as the autopilot's cycle log does (:mod:`autopilot.logs.cycle_log`),
so that a long run takes constant memory and a small file. Every frame has its time
and position error, so the run's true-error figures (maximum over the last half,
time to converge) cover every frame; ``meta`` holds the largest |thrust| of each
thruster over every frame (``max_abs_thrust_N``), the frame and row counts and the
log rate.

While the plant runs, the rows go to ``truth_rows.npy`` and every frame's position
error to ``truth_frames.npy`` (append-only journals, flushed every :data:`FLUSH_ROWS`
frames: each a valid ``.npy`` at every instant), with ``meta`` and the frame period in
``truth_meta.json``, so a plant killed with SIGKILL leaves a truth log that
:func:`load_truth` reads, up to its last flush; ``truth.npz`` replaces them when the
plant stops. A truth log of version 1 (every frame a row, no
``frame``/``all_*``) loads with those added.
"""
from __future__ import annotations

import ast
import io
import json
import math
import os
import zipfile
from pathlib import Path

import numpy as np

__all__ = ["TruthLog", "load_truth", "SCHEMA", "ROWS_NAME", "FRAMES_NAME", "FLUSH_ROWS", "HEAD_S",
           "DEFAULT_ROWS_HZ"]

SCHEMA = "hil_truth/2"
_READS = ("hil_truth/1", "hil_truth/2")
NPZ_NAME = "truth.npz"
ROWS_NAME = "truth_rows.npy"
FRAMES_NAME = "truth_frames.npy"
META_NAME = "truth_meta.json"
FLUSH_ROWS = 100
HEAD_S = 20.0
DEFAULT_ROWS_HZ = 2.0
_BUF_ROWS = 256  # rows held in memory between flushes (at most FLUSH_ROWS + 1 are ever pending)


def parse_rows_hz(text: str | float | None) -> float | None:
    """``"full"`` → None (every frame); ``"default"`` / None → :data:`DEFAULT_ROWS_HZ`; else rows a second (> 0)."""
    if text is None or text == "default":
        return DEFAULT_ROWS_HZ
    if isinstance(text, str) and text.strip().lower() == "full":
        return None
    hz = float(text)
    if not hz > 0 or not math.isfinite(hz):
        raise ValueError(f"truth log rate {text!r}: rows per second must be > 0")
    return hz


class _Journal:
    """An append-only ``.npy`` whose fixed-size header is rewritten with the count after each append."""

    def __init__(self, path: Path, dtype: np.dtype):
        self.path, self.dtype, self.rows = path, dtype, 0
        self._hlen = len(self._header(10 ** 15))
        self._fd: int | None = os.open(path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o644)
        os.pwrite(self._fd, self._header(0), 0)

    def _header(self, rows: int) -> bytes:
        text = repr({"descr": np.lib.format.dtype_to_descr(self.dtype), "fortran_order": False, "shape": (rows,)})
        size = getattr(self, "_hlen", None) or 64 * ((10 + len(text) + 1 + 63) // 64 + 1)
        body = (text.ljust(size - 11) + "\n").encode("latin1")
        return b"\x93NUMPY\x01\x00" + (size - 10).to_bytes(2, "little") + body

    def append(self, a: np.ndarray) -> None:
        if self._fd is None or a.shape[0] == 0:
            return
        data = memoryview(np.ascontiguousarray(a).tobytes())
        off, done = self._hlen + self.rows * self.dtype.itemsize, 0
        while done < len(data):
            done += os.pwrite(self._fd, data[done:], off + done)
        self.rows += a.shape[0]
        os.pwrite(self._fd, self._header(self.rows), 0)

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def _read_journal(path: Path) -> np.ndarray:
    """Every whole record of a journal (also past the header's count: a writer killed between the two writes)."""
    data = path.read_bytes()
    f = io.BytesIO(data)
    np.lib.format.read_magic(f)
    hlen = int.from_bytes(f.read(2), "little")
    header = ast.literal_eval(f.read(hlen).decode("latin1"))
    dtype = np.dtype(np.lib.format.descr_to_dtype(header["descr"]))
    start = f.tell()
    return np.frombuffer(data, dtype, count=(len(data) - start) // dtype.itemsize, offset=start).copy()


class TruthLog:
    """The plant's truth log (see the module docstring).

    Parameters
    ----------
    n_thrusters : thrusters of the plant's vehicle.
    meta : stored as ``meta`` (JSON).
    run_dir : where the journals and ``truth.npz`` go; None = nothing is kept (only the running figures).
    rate_hz : the frame rate (for the head and the decimation).
    rows_hz : rows per second after the head (None: every frame).
    head_s : plant seconds from the start with a row for every frame.
    """

    def __init__(self, n_thrusters: int, meta: dict, run_dir: str | Path | None = None, rate_hz: float = 100.0,
                 rows_hz: float | None = DEFAULT_ROWS_HZ, head_s: float = HEAD_S, dt_s: float | None = None):
        self.meta = dict(meta)
        self.dt_s = float(dt_s) if dt_s is not None else 1.0 / rate_hz  #: frame period: frame k is at k·dt_s
        self.n_thrusters = n_thrusters
        self.row_dtype = np.dtype([("frame", "<i8"), ("t", "<f8"), ("x", "<f8", (13,)), ("eta_d", "<f8", (3,)),
                                   ("thrust_N", "<f8", (n_thrusters,)), ("command", "<f8", (n_thrusters,)),
                                   ("armed", "u1"), ("sent_ns", "<i8")])
        self.frame_dtype = np.dtype([("pos_err_m", "<f8")])  # frame k is at k·dt_s
        self._buf = np.zeros(_BUF_ROWS, self.row_dtype)
        self._pe = np.zeros(_BUF_ROWS, self.frame_dtype)
        self.n = 0  #: frames so far
        self._flushed = 0  #: frames handed to the journals
        self.rows_hz = rows_hz
        self.every = 1 if rows_hz is None else max(1, round(rate_hz / rows_hz))
        self.head_frames = math.ceil(head_s * rate_hz - 1e-9)
        self.head_s = head_s
        self.cmd_rx_ns: list[int] = []  #: command arrivals during the head (then only counted)
        self.cmd_rx_total = 0
        self.max_abs_thrust_N = np.zeros(n_thrusters)
        self.rows_kept = 0
        self.dir = Path(run_dir) if run_dir is not None else None
        self._rows: _Journal | None = None
        self._frames: _Journal | None = None
        if self.dir is not None:
            self.dir.mkdir(parents=True, exist_ok=True)
            self._rows = _Journal(self.dir / ROWS_NAME, self.row_dtype)
            self._frames = _Journal(self.dir / FRAMES_NAME, self.frame_dtype)
            (self.dir / META_NAME).write_text(json.dumps(self._meta()))

    def append(self, t: float, x: np.ndarray, eta_d: np.ndarray, thrust_N: np.ndarray, sent_ns: int) -> int:
        """Start the row of frame time ``t``; the command and arming are filled in by :meth:`set_command`."""
        if self.n - self._flushed >= FLUSH_ROWS:
            self.flush()
        i = self.n
        k = i - self._flushed
        b = self._buf
        b["frame"][k], b["t"][k], b["x"][k], b["eta_d"][k] = i, t, x, eta_d
        b["thrust_N"][k], b["sent_ns"][k], b["command"][k], b["armed"][k] = thrust_N, sent_ns, 0.0, 0
        d0, d1, d2 = float(x[0]) - float(eta_d[0]), float(x[1]) - float(eta_d[1]), float(x[2]) - float(eta_d[2])
        # as np.linalg.norm(x[:, 0:3] - eta_d, axis=1) computes it (autopilot.report): squares summed in order
        self._pe["pos_err_m"][k] = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        np.maximum(self.max_abs_thrust_N, np.abs(thrust_N), out=self.max_abs_thrust_N)
        self.n += 1
        return i

    def set_command(self, u: np.ndarray | None, armed: bool) -> None:
        """The command applied after the latest row (None = thrusters stopped)."""
        if self.n > self._flushed:
            k = self.n - 1 - self._flushed
            self._buf["command"][k] = 0.0 if u is None else u
            self._buf["armed"][k] = int(bool(armed))

    def command_received(self, rx_ns: int) -> None:
        """A HIL_ACTUATOR_CONTROLS arrived at ``rx_ns`` (CLOCK_MONOTONIC): kept during the head, counted after."""
        self.cmd_rx_total += 1
        if self.n <= self.head_frames:
            self.cmd_rx_ns.append(int(rx_ns))

    def flush(self, final: bool = False) -> None:
        """Hand the complete rows (all but the newest, whose command may still come; all when ``final``) to the
        journals; the frames between flushes are all the memory this takes."""
        stop = self.n if final else self.n - 1
        m = stop - self._flushed
        if m <= 0:
            return
        rows, pe = self._buf[:m], self._pe[:m]
        if self._frames is not None:
            self._frames.append(pe)
            f = rows["frame"]
            keep = (f < self.head_frames) | ((f - self.head_frames) % self.every == 0)
            self._rows.append(rows[keep])
            self.rows_kept += int(keep.sum())
        rest = self.n - stop
        self._buf[:rest] = self._buf[m: m + rest]
        self._pe[:rest] = self._pe[m: m + rest]
        self._flushed = stop

    def _meta(self) -> dict:
        return {**self.meta, "frames": self.n, "rows": self.rows_kept, "dt_s": self.dt_s,
                "log_rate": {"rows_hz": self.rows_hz, "head_s": self.head_s, "every": self.every,
                             "full": self.rows_hz is None},
                "complete": self.rows_kept == self.n, "max_abs_thrust_N": [float(v) for v in self.max_abs_thrust_N],
                "cmd_rx_total": self.cmd_rx_total}

    def save(self, path: str | Path | None = None) -> Path:
        """Flush everything and write ``truth.npz`` (in the run directory, or ``path``) through a temporary file and
        a rename, from the journals (memory-mapped: any length in bounded memory); then remove the journals."""
        if self.dir is None:
            raise ValueError("a truth log without a run directory keeps no rows")
        self.flush(final=True)
        self._rows.close()
        self._frames.close()
        path = Path(path) if path is not None else self.dir / NPZ_NAME
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp.npz")
        rows = np.load(self._rows.path, mmap_mode="r")
        frames = np.load(self._frames.path, mmap_mode="r")
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED, allowZip64=True) as zf:
            def put(name: str, a) -> None:
                with zf.open(name + ".npy", "w", force_zip64=True) as f:
                    np.lib.format.write_array(f, np.asanyarray(a), allow_pickle=False)

            put("schema", np.array(SCHEMA))
            put("meta", np.array(json.dumps(self._meta())))
            for name in self.row_dtype.names:
                put(name, rows[name].astype(bool) if name == "armed" else rows[name])
            put("cmd_rx_ns", np.array(self.cmd_rx_ns, dtype=np.int64))
            put("all_pos_err_m", frames["pos_err_m"])  # all_t is k·dt_s (meta): rebuilt on load
        del rows, frames
        os.replace(tmp, path)
        self._rows.path.unlink(missing_ok=True)
        self._frames.path.unlink(missing_ok=True)
        (self.dir / META_NAME).unlink(missing_ok=True)
        return path


def _with_frames(arrays: dict[str, np.ndarray], meta: dict) -> dict[str, np.ndarray]:
    """``all_t`` rebuilt as ``k·dt`` where it was left out; version 1 (every frame a row): ``frame``, ``all_t`` and
    ``all_pos_err_m`` added."""
    n = arrays["t"].shape[0]
    if "all_t" not in arrays and "all_pos_err_m" in arrays and meta.get("dt_s") is not None:
        arrays["all_t"] = np.arange(arrays["all_pos_err_m"].shape[0]) * float(meta["dt_s"])
    arrays.setdefault("frame", np.arange(n, dtype=np.int64))
    arrays.setdefault("all_t", arrays["t"])
    if "all_pos_err_m" not in arrays:
        arrays["all_pos_err_m"] = np.linalg.norm(arrays["x"][:, 0:3] - arrays["eta_d"], axis=1) if n else np.zeros(0)
    return arrays


def load_truth(path: str | Path) -> tuple[dict[str, np.ndarray], dict]:
    """``(arrays, meta)`` of a truth log: ``truth.npz``, or a run directory (``truth.npz``, else the journals of a
    plant that was killed: ``meta`` then only says so); raises ValueError on another schema."""
    p = Path(path)
    if p.is_dir():
        if (p / NPZ_NAME).is_file():
            p = p / NPZ_NAME
        elif (p / ROWS_NAME).is_file():
            rows, frames = _read_journal(p / ROWS_NAME), _read_journal(p / FRAMES_NAME)
            meta = json.loads((p / META_NAME).read_text()) if (p / META_NAME).is_file() else {}
            arrays = {name: rows[name].copy() for name in rows.dtype.names}
            arrays["armed"] = arrays["armed"].astype(bool)
            n = frames.shape[0]
            arrays["all_pos_err_m"] = frames["pos_err_m"].copy()
            arrays["all_t"] = np.arange(n) * float(meta.get("dt_s", math.nan))
            arrays["cmd_rx_ns"] = np.zeros(0, np.int64)
            keep = ("dt_s", "rate_hz", "scenario", "vehicle", "mode", "log_rate")
            return arrays, {**{k: meta[k] for k in keep if k in meta}, "journal": True, "frames": n,
                            "rows": int(rows.shape[0]), "complete": rows.shape[0] == n}
        else:
            raise FileNotFoundError(f"{path}: no {NPZ_NAME} or {ROWS_NAME}")
    with np.load(p, allow_pickle=False) as z:
        schema = str(z["schema"])
        if schema not in _READS:
            raise ValueError(f"{p}: schema {schema!r}, expected {SCHEMA!r}")
        arrays = {k: z[k] for k in z.files if k not in ("schema", "meta")}
        meta = json.loads(str(z["meta"]))
    return _with_frames(arrays, meta), meta
