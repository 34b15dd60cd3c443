"""Recording a run: the stamping clock, the recording link, and the run directory's writer.

What replay needs from a live run is what the loop saw and when it saw it
(docs/design.md §6): every message in, stamped with the loop-clock time the loop stamped
it with, every message out, and (realtime) when each cycle ran. The pieces:

:class:`~autopilot.loop.clock.StampingClock` (in the loop, which owns the clocks)
    The live monotonic clock, quantised to whole microseconds (so that the tlog's
    µs timestamps hold the loop's times exactly) and remembering its last reading.
    It is the runner's loop clock in realtime and its watchdog clock in lockstep.

:class:`RecordingLink`
    Wraps any link (same four calls). Everything :meth:`~RecordingLink.read`
    returns and everything sent goes into the tlog. Realtime, a message is stamped
    with the loop clock's *last reading* before the read that returned it: the
    runner reads the clock just before each ``link.read`` and stamps the samples
    with that reading, so the tlog time is exactly the stamp the loop used.
    Lockstep (time is the plant's frame time), the stamp is the wall-clock
    arrival time. Sent messages are stamped with the last reading too.

:class:`RunRecorder`
    Owns the run directory's files (layout in :mod:`autopilot.logs`): writes
    ``config.json`` and the TOML copies at the start, flushes the tlog and the
    cycle journals at least once per second of wall time (and every
    ``flush_rows`` cycles, so a lockstep run faster than real time loses no more
    than that), and at the end writes ``autopilot.npz`` and ``summary.json``.

Constant memory and a small run directory, however long the run
(:mod:`autopilot.logs`): the runner's :class:`~autopilot.logs.cycle_log.CycleLog`
is bounded to a ring of its newest rows (:meth:`RunRecorder.attach`); at each
flush the completed rows go to :class:`~autopilot.logs.cycle_stats.CycleStats`
(the run's tracking figures), their times to ``cycle_times.npy`` and the rows the
:class:`~autopilot.logs.cycle_log.LogRate` keeps to ``cycles.npy``; each stream is
sealed into a segment every couple of MiB and compressed in the background
(:mod:`autopilot.logs.segments`). At the end the segments become one
``autopilot.npz`` and (if the tlog was sealed) one ``mavlink.tlog.xz``.
"""
from __future__ import annotations

import json
import os
import sys
import threading
import time
from pathlib import Path
from typing import Callable

import numpy as np

from autopilot.logs.cycle_log import (
    JOURNAL_NAME,
    NPZ_NAME,
    RING_ROWS,
    TIMES_FIELDS,
    TIMES_NAME,
    CycleJournal,
    LogRate,
    _read_npy_records,
    times_dtype,
    write_npz,
)
from autopilot.logs.cycle_stats import CycleStats
from autopilot.logs.segments import (
    JOURNAL_SEGMENT_BYTES,
    SEGMENT_BYTES,
    Compressor,
    compress_file,
    next_segment_number,
    read_segment,
    remove_segments,
    segment_name,
    segment_paths,
)
from autopilot.logs.tlog import TlogWriter, whole_xz_path

__all__ = ["RecordingLink", "RunRecorder", "run_config", "write_json_atomic", "TLOG_NAME", "CONFIG_NAME",
           "SUMMARY_NAME", "CAN_NAME"]

TLOG_NAME = "mavlink.tlog"
GCS_TLOG_NAME = "gcs.tlog"
"""The ground station's own endpoint's traffic (``autopilot run --gcs``), apart from the vehicle link's."""
CONFIG_NAME = "config.json"
SUMMARY_NAME = "summary.json"
CAN_NAME = "can.blf"
SCENARIO_COPY = "scenario.toml"
VEHICLE_COPY = "vehicle.toml"


def write_json_atomic(path: Path, obj) -> None:
    """Write ``obj`` as JSON to a temporary file and rename it over ``path`` (never half-written)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2, default=str))
    os.replace(tmp, path)


class _WallClock:
    """Monotonic time for flushing the files (housekeeping, not the loop's time)."""

    @staticmethod
    def now_ns() -> int:
        return time.monotonic_ns()


class RecordingLink:
    """A link that writes everything read and sent into a :class:`TlogWriter` (see the module docstring).

    Parameters
    ----------
    inner : the link (``poll``, ``read``, ``send``, ``close``, ``stats``).
    tlog : where the packets go.
    stamp : the loop-clock time (ns) of a record.
    on_activity : called after each read and send (the recorder's flush policy).
    gcs_tlog : where the ground station's own endpoint's traffic goes (``--gcs``: messages read marked
        :func:`autopilot.io.dual_link.via_gcs`, and :meth:`send_gcs`); None: into ``tlog`` with the rest.
        Kept apart so that replay knows which link a message came on (a broadcast means a different
        component on each).
    """

    def __init__(self, inner, tlog: TlogWriter, stamp: Callable[[], int], on_activity: Callable[[], None],
                 gcs_tlog=None):
        self._inner = inner
        self._tlog = tlog
        self._gcs_tlog = gcs_tlog
        self._stamp = stamp
        self._on_activity = on_activity
        self.recorded_in = 0
        self.recorded_out = 0

    @property
    def stats(self):
        return self._inner.stats

    def poll(self, timeout_s: float) -> bool:
        return self._inner.poll(timeout_s)

    def read(self, max_datagrams: int = 1000) -> list:
        msgs = self._inner.read(max_datagrams)
        if msgs:
            s = self._stamp()
            gt = self._gcs_tlog
            for m in msgs:
                (gt if gt is not None and getattr(m, "_via_gcs", False) else self._tlog).write(s, bytes(m.get_msgbuf()))
            self.recorded_in += len(msgs)
            self._on_activity()
        return msgs

    def send(self, msg) -> bool:
        ok = self._inner.send(msg)  # packs msg (sequence number, signature): get_msgbuf() is what went out
        self._tlog.write(self._stamp(), bytes(msg.get_msgbuf()))
        self.recorded_out += 1
        self._on_activity()
        return ok

    @property
    def has_gcs_endpoint(self) -> bool:
        """The wrapped link has the ground station's own endpoint (``--gcs``)."""
        return hasattr(self._inner, "send_gcs")

    def send_gcs(self, msg) -> bool:
        """To the ground station's own endpoint (``--gcs``), recorded in the ground-station tlog."""
        inner = getattr(self._inner, "send_gcs", None)
        if inner is None:  # no endpoint of its own: the ground station is on the vehicle's link
            return self.send(msg)
        ok = inner(msg)
        (self._gcs_tlog or self._tlog).write(self._stamp(), bytes(msg.get_msgbuf()))
        self.recorded_out += 1
        self._on_activity()
        return ok

    def close(self) -> None:
        self._inner.close()

    def __getattr__(self, name):  # local_address, mav, parser, … of the wrapped link
        return getattr(self._inner, name)


class RunRecorder:
    """Writes one run directory (layout in :mod:`autopilot.logs`).

    Parameters
    ----------
    run_dir : created if needed.
    lockstep : the run's time mode (which clock stamps the tlog; see :class:`RecordingLink`).
    clock : the run's :class:`~autopilot.loop.clock.StampingClock` (the loop's clock in realtime, its
        watchdog clock in lockstep; see :meth:`runner_clocks`).
    flush_interval_s : wall time between flushes, at most (the most a kill can lose).
    flush_rows : also flush after this many new cycles (lockstep runs faster than real time).
    log_rate : which cycles get a row in the cycle log (:class:`~autopilot.logs.cycle_log.LogRate`, or its
        text: ``"full"``, ``"default"``, rows per second); None = the default.
    segment_bytes : the live tlog is sealed and compressed once it holds this much (None: this module's
        ``SEGMENT_BYTES``, read when the recorder is made); the journals at this or ``JOURNAL_SEGMENT_BYTES``,
        whichever is smaller.
    ring_rows : rows of the cycle log kept in memory.

    Attributes
    ----------
    stats : :class:`~autopilot.logs.cycle_stats.CycleStats` of every completed row (after :meth:`attach`).
    """

    def __init__(self, run_dir: str | Path, lockstep: bool, clock, flush_interval_s: float = 1.0,
                 flush_rows: int = 100, log_rate: LogRate | str | float | None = None,
                 segment_bytes: int | None = None, ring_rows: int = RING_ROWS):
        self.dir = Path(run_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.lockstep = lockstep
        self.clock = clock
        self.log_rate = log_rate if isinstance(log_rate, LogRate) else LogRate.parse(log_rate)
        self.epoch_offset_us = time.time_ns() // 1000 - self.clock.now_ns() // 1000
        self.tlog = TlogWriter(self.dir / TLOG_NAME, self.epoch_offset_us)
        self.gcs_tlog: TlogWriter | None = None  # GCS_TLOG_NAME, made by wrap(link, gcs=True)
        self._flush_clock = _WallClock()  # never the stamping clock: reading it would move its last reading
        self._flush_ns = round(flush_interval_s * 1e9)
        self._flush_rows = flush_rows
        self._segment_bytes = int(SEGMENT_BYTES if segment_bytes is None else segment_bytes)
        self._journal_bytes = min(self._segment_bytes, JOURNAL_SEGMENT_BYTES)
        self._ring_rows = int(ring_rows)
        self._last_flush = self._flush_clock.now_ns()
        self._log = None
        self._rate_hz: float | None = None
        self._journal: CycleJournal | None = None
        self._times: CycleJournal | None = None
        self._compressor = Compressor()
        self.stats = CycleStats()
        self._can = None
        self._lock = threading.Lock()  # the loop and a watchdog thread may both send
        self.finished = False

    # ------------------------------------------------------------ start

    @property
    def log(self):
        """The runner's :class:`~autopilot.logs.cycle_log.CycleLog` (after :meth:`attach`; None before)."""
        return self._log

    def runner_clocks(self) -> dict:
        """Keyword arguments for :class:`~autopilot.loop.runner.Runner`: ``clock`` (realtime) or ``watchdog``."""
        return {"watchdog": self.clock} if self.lockstep else {"clock": self.clock}

    def wrap(self, link, gcs: bool = False) -> RecordingLink:
        """``link`` recorded into the run's tlog; ``gcs``: the link also carries the ground station's own endpoint
        (:class:`autopilot.io.dual_link.DualLink`), whose traffic goes to ``gcs.tlog``."""
        stamp = self.clock.now_ns if self.lockstep else (lambda: self.clock.last_ns)
        gt = None
        if gcs:
            self.gcs_tlog = TlogWriter(self.dir / GCS_TLOG_NAME, self.epoch_offset_us)
            gt = _LockedTlog(self.gcs_tlog, self._lock)
        return RecordingLink(link, _LockedTlog(self.tlog, self._lock), stamp, self.maybe_flush, gt)

    def write_config(self, config: dict, scenario_source: str | None = None,
                     vehicle_source: str | None = None) -> dict:
        """``config.json`` (atomically) with the recording's own keys added; copies the TOML files beside it."""
        cfg = dict(config)
        for src, name, key in ((scenario_source, SCENARIO_COPY, "scenario_toml"),
                               (vehicle_source, VEHICLE_COPY, "vehicle_toml")):
            if src is not None:
                text = Path(src).read_text()
                (self.dir / name).write_text(text)
                cfg.setdefault(key, text)
        if vehicle_source is not None:
            cfg["vehicle_curve_files"] = self._copy_curve_files(Path(vehicle_source))
        cfg["recording"] = {"tlog": TLOG_NAME, "tlog_epoch_offset_us": self.epoch_offset_us,
                            "tlog_stamps": "wall-clock arrival (lockstep)" if self.lockstep
                            else "loop clock the loop stamped each message with",
                            "cycle_log": NPZ_NAME, "cycle_journal": JOURNAL_NAME, "cycle_times": TIMES_NAME,
                            "log_rate": self.log_rate.as_dict(), "segment_bytes": self._segment_bytes,
                            "scenario_file": SCENARIO_COPY if scenario_source else None,
                            "vehicle_file": VEHICLE_COPY if vehicle_source else None,
                            "can_log": CAN_NAME, "flush_interval_s": self._flush_ns / 1e9,
                            "python": sys.version.split()[0], "argv": list(sys.argv)}
        write_json_atomic(self.dir / CONFIG_NAME, cfg)
        return cfg

    def _copy_curve_files(self, vehicle_path: Path) -> list[str]:
        """The CSV thrust curves a vehicle file names (``[curves.NAME] csv``, relative to the file;
        docs/thrust-curves.md), copied beside its copy at the same relative paths, so that replay (which loads
        the copy) reads the same curves. A path that would leave the run directory (``../x.csv``) is not copied:
        replay then names the missing file. Returns the relative paths copied."""
        import shutil
        import tomllib

        try:
            curves = tomllib.loads(vehicle_path.read_text()).get("curves", {})
        except (OSError, tomllib.TOMLDecodeError):
            return []
        copied = []
        for table in curves.values() if isinstance(curves, dict) else ():
            rel = table.get("csv") if isinstance(table, dict) else None
            if not isinstance(rel, str):
                continue
            src = (vehicle_path.parent / rel).resolve()
            dst = (self.dir / rel).resolve()
            if not src.is_file() or self.dir.resolve() not in dst.parents:
                continue
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, dst)
            copied.append(rel)
        return copied

    def attach(self, runner) -> None:
        """Journal the runner's per-cycle log from now on (``cycles.npy``, ``cycle_times.npy``) and bound it to a
        ring of :attr:`ring_rows` rows in memory."""
        self._log = runner.log
        self._rate_hz = float(runner.cfg.rate_hz)
        runner.log.bound(self._ring_rows, on_full=self.flush)
        self._journal = CycleJournal(self.dir / JOURNAL_NAME, runner.log.dtype)
        self._times = CycleJournal(self.dir / TIMES_NAME, times_dtype())

    def can_log(self):
        """The run's CAN log (``can.blf``, opened on first use): see :class:`autopilot.logs.can_log.CanLog`."""
        if self._can is None:
            from autopilot.logs.can_log import CanLog

            self._can = CanLog(self.dir / CAN_NAME, self.epoch_offset_us)
        return self._can

    # ------------------------------------------------------------ during

    def maybe_flush(self) -> None:
        now = self._flush_clock.now_ns()
        rows_due = self._log is not None and self._journal is not None and \
            self._log.n - 1 - self._log.taken >= self._flush_rows
        if rows_due or now - self._last_flush >= self._flush_ns:
            self.flush(now)

    def flush(self, now_ns: int | None = None) -> None:
        """Write the queued tlog records and the complete cycle rows (all but the one being filled); seal a live
        file that has grown past the segment size."""
        with self._lock:
            self.tlog.flush()
            if self.gcs_tlog is not None:
                self.gcs_tlog.flush()
            if not self.finished and self.tlog.file_bytes >= self._segment_bytes:
                self._compressor.submit(self.tlog.seal())
            if self._journal is not None and self._log is not None:
                self._drain(self._log.n - (0 if self.finished else 1))
            if self._can is not None:
                self._can.flush()
        self._last_flush = self._flush_clock.now_ns() if now_ns is None else now_ns

    def _drain(self, done: int) -> None:
        """Rows up to ``done``: into the statistics, their times into ``cycle_times.npy`` (first, so that the times
        never lag the rows), the rows the log rate keeps into ``cycles.npy``."""
        _, rows = self._log.take(done)
        if rows.shape[0] == 0:
            return
        self.stats.update(rows)
        times = np.empty(rows.shape[0], self._times.dtype)
        for f in TIMES_FIELDS:
            times[f] = rows[f]
        self._times.append(times)
        keep = self.log_rate.keep(rows["cycle"], self._rate_hz)
        self._journal.append(rows if keep.all() else rows[keep])
        if not self.finished:
            # the rows of the head stay in one live cycles.npy (a short or killed run: one numpy call reads them
            # all) unless they outgrow a tlog segment; after the head, journals are sealed at the journal size
            in_head = int(rows["cycle"][-1]) < self.log_rate.head_cycles(self._rate_hz)
            for j, limit in ((self._times, self._journal_bytes),
                             (self._journal, self._segment_bytes if in_head else self._journal_bytes)):
                if j.file_bytes >= limit:
                    self._compressor.submit(j.seal())

    # ------------------------------------------------------------ end

    def close_streams(self) -> None:
        """Flush every row and record and close the tlog and CAN log (the journal stays until :meth:`finish`)."""
        self.finished = True
        self.flush()
        self.tlog.close()
        if self.gcs_tlog is not None:
            self.gcs_tlog.close()
        if self._can is not None:
            self._can.close()

    def finish(self, meta: dict, summary: dict | None) -> None:
        """Write ``autopilot.npz`` (then drop the journals and their segments), the whole tlog as
        ``mavlink.tlog.xz`` if it was sealed, and ``summary.json``; idempotent streams."""
        if not self.finished:
            self.close_streams()
        self._compressor.wait()
        if self._log is not None and self._journal is not None:
            rows_path, tmp_rows = self._assembled(self._journal)
            times_path, tmp_times = self._assembled(self._times)
            rows = np.load(rows_path, mmap_mode="r")
            times = np.load(times_path, mmap_mode="r")
            write_npz(self.dir / NPZ_NAME, rows, {f: times[f] for f in TIMES_FIELDS}, self._log.n_thrusters, meta,
                      self.log_rate.as_dict(self._rate_hz))
            del rows, times
            for j, tmp in ((self._journal, tmp_rows), (self._times, tmp_times)):
                j.close(remove=True)
                remove_segments(j.path)
                if tmp is not None:
                    tmp.unlink(missing_ok=True)
            self._journal = self._times = None
        if self.tlog.segments and not whole_xz_path(self.tlog.path).is_file():  # once (finish is idempotent)
            self._merge_tlog()
        self._compressor.close()
        if summary is not None:
            write_json_atomic(self.dir / SUMMARY_NAME, summary)

    def _assembled(self, journal: CycleJournal) -> tuple[Path, Path | None]:
        """One plain ``.npy`` of a journal's segments and live file (the live file itself if never sealed), and
        the temporary file to remove afterwards (None). One segment in memory at a time."""
        if journal.segments == 0:
            return journal.path, None
        tmp = journal.path.with_name(journal.path.stem + ".all.npy")
        out = CycleJournal(tmp, journal.dtype)
        for p in segment_paths(journal.path):
            a, _ = _read_npy_records(read_segment(p), str(p))
            out.append(a)
            del a
        out.close()
        return tmp, tmp

    def _merge_tlog(self) -> None:
        """``mavlink.tlog.xz``: the live file sealed as the last segment, every segment compressed (as in the run:
        :func:`~autopilot.logs.segments.compress_file`), the segments one after the other (concatenated xz streams
        are one xz file); written beside and renamed, then the parts are removed."""
        live = self.tlog.path
        if live.is_file() and live.stat().st_size:
            os.replace(live, segment_name(live, next_segment_number(live)))
        for p in segment_paths(live):
            if p.suffix != ".xz" and p != live:
                compress_file(p)
        whole = whole_xz_path(live)
        tmp = whole.with_name(whole.name + ".tmp")
        with open(tmp, "wb") as out:
            for p in segment_paths(live):
                if p != live:
                    with open(p, "rb") as f:
                        while chunk := f.read(1 << 20):
                            out.write(chunk)
            out.flush()
            os.fsync(out.fileno())
        os.replace(tmp, whole)
        remove_segments(live)
        live.unlink(missing_ok=True)


def run_config(command: str, *, options: dict, scenario, vehicle, pipeline: dict, runner_config,
               initial_thrust_N=None, route: dict | None = None, link: dict | None = None,
               extra: dict | None = None) -> dict:
    """The effective configuration of a run, as ``config.json`` holds it (what replay rebuilds the loop from).

    Parameters
    ----------
    command : ``"run"`` or ``"demo"``.
    options : every command-line option (``vars(args)``) or the demo's options.
    scenario, vehicle : the loaded :class:`~auv.config.Scenario` / ``Vehicle`` (their files are copied).
    pipeline : the :class:`~autopilot.pipeline.ControlPipeline` arguments: ``controller``, ``dt``,
        ``actuators``, ``thrust_scale``, ``lag_compensation``, ``anti_windup``.
    runner_config : the :class:`~autopilot.loop.runner.RunnerConfig`.
    initial_thrust_N : the runner's ``initial_thrust_N`` (per thruster, N) or None.
    route : the output route (``{"output": name, …}``), None for the default (hil).
    link : connection string and our MAVLink ids.
    """
    from dataclasses import asdict

    import numpy as np

    cfg = {
        "schema": "autopilot_run_config", "version": 1, "command": command,
        "options": options,
        "scenario": {"name": scenario.name, "source": scenario.source},
        "vehicle": {"name": vehicle.name, "source": vehicle.source},
        "pipeline": pipeline,
        "runner": asdict(runner_config),
        "initial_thrust_N": None if initial_thrust_N is None else [float(v) for v in np.asarray(initial_thrust_N)],
        "route": route,
        "link": link,
        "seeds": {"controller": scenario.seed, "plant_noise": scenario.seed},
        "versions": _versions(),
    }
    cfg.update(extra or {})
    return cfg


def _versions() -> dict:
    import numpy as np
    import pymavlink

    from autopilot.logs.numerics import fingerprint

    out = {"numpy": np.__version__, "pymavlink": getattr(pymavlink, "__version__", None), "numerics": fingerprint()}
    try:
        import subprocess

        root = Path(__file__).resolve().parents[2]
        r = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=2)
        out["git_commit"] = r.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        out["git_commit"] = None
    return out


class _LockedTlog:
    """A :class:`TlogWriter` whose ``write`` holds the recorder's lock (a watchdog thread may send)."""

    def __init__(self, tlog: TlogWriter, lock: threading.Lock):
        self._tlog, self._lock = tlog, lock

    def write(self, stamp_ns: int, packet: bytes) -> None:
        with self._lock:
            self._tlog.write(stamp_ns, packet)

