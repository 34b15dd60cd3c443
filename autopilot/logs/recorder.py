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
    cycle journal at least once per second of wall time (and every
    ``flush_rows`` cycles, so a lockstep run faster than real time loses no more
    than that), and at the end writes ``autopilot.npz`` and ``summary.json``.
"""
from __future__ import annotations

import json
import os
import sys
import threading
import time
from pathlib import Path
from typing import Callable

from autopilot.logs.cycle_log import JOURNAL_NAME, NPZ_NAME, CycleJournal
from autopilot.logs.tlog import TlogWriter

__all__ = ["RecordingLink", "RunRecorder", "run_config", "write_json_atomic", "TLOG_NAME", "CONFIG_NAME",
           "SUMMARY_NAME", "CAN_NAME"]

TLOG_NAME = "mavlink.tlog"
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
    """

    def __init__(self, inner, tlog: TlogWriter, stamp: Callable[[], int], on_activity: Callable[[], None]):
        self._inner = inner
        self._tlog = tlog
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
            for m in msgs:
                self._tlog.write(s, bytes(m.get_msgbuf()))
            self.recorded_in += len(msgs)
            self._on_activity()
        return msgs

    def send(self, msg) -> bool:
        ok = self._inner.send(msg)  # packs msg (sequence number, signature): get_msgbuf() is what went out
        self._tlog.write(self._stamp(), bytes(msg.get_msgbuf()))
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
    """

    def __init__(self, run_dir: str | Path, lockstep: bool, clock, flush_interval_s: float = 1.0,
                 flush_rows: int = 100):
        self.dir = Path(run_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.lockstep = lockstep
        self.clock = clock
        self.epoch_offset_us = time.time_ns() // 1000 - self.clock.now_ns() // 1000
        self.tlog = TlogWriter(self.dir / TLOG_NAME, self.epoch_offset_us)
        self._flush_clock = _WallClock()  # never the stamping clock: reading it would move its last reading
        self._flush_ns = round(flush_interval_s * 1e9)
        self._flush_rows = flush_rows
        self._last_flush = self._flush_clock.now_ns()
        self._log = None
        self._journal: CycleJournal | None = None
        self._can = None
        self._lock = threading.Lock()  # the loop and a watchdog thread may both send
        self.finished = False

    # ------------------------------------------------------------ start

    def runner_clocks(self) -> dict:
        """Keyword arguments for :class:`~autopilot.loop.runner.Runner`: ``clock`` (realtime) or ``watchdog``."""
        return {"watchdog": self.clock} if self.lockstep else {"clock": self.clock}

    def wrap(self, link) -> RecordingLink:
        stamp = self.clock.now_ns if self.lockstep else (lambda: self.clock.last_ns)
        return RecordingLink(link, _LockedTlog(self.tlog, self._lock), stamp, self.maybe_flush)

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
        cfg["recording"] = {"tlog": TLOG_NAME, "tlog_epoch_offset_us": self.epoch_offset_us,
                            "tlog_stamps": "wall-clock arrival (lockstep)" if self.lockstep
                            else "loop clock the loop stamped each message with",
                            "cycle_log": NPZ_NAME, "cycle_journal": JOURNAL_NAME,
                            "scenario_file": SCENARIO_COPY if scenario_source else None,
                            "vehicle_file": VEHICLE_COPY if vehicle_source else None,
                            "can_log": CAN_NAME, "flush_interval_s": self._flush_ns / 1e9,
                            "python": sys.version.split()[0], "argv": list(sys.argv)}
        write_json_atomic(self.dir / CONFIG_NAME, cfg)
        return cfg

    def attach(self, runner) -> None:
        """Journal the runner's per-cycle log (``cycles.npy``) from now on."""
        self._log = runner.log
        self._journal = CycleJournal(self.dir / JOURNAL_NAME, runner.log.dtype)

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
            self._log.n - 1 - self._journal.rows >= self._flush_rows
        if rows_due or now - self._last_flush >= self._flush_ns:
            self.flush(now)

    def flush(self, now_ns: int | None = None) -> None:
        """Write the queued tlog records and the complete cycle rows (all but the one being filled)."""
        with self._lock:
            self.tlog.flush()
            if self._journal is not None and self._log is not None:
                done = self._log.n - (0 if self.finished else 1)
                if done > self._journal.rows:
                    self._journal.append(self._log.records(self._journal.rows, done))
            if self._can is not None:
                self._can.flush()
        self._last_flush = self._flush_clock.now_ns() if now_ns is None else now_ns

    # ------------------------------------------------------------ end

    def close_streams(self) -> None:
        """Flush every row and record and close the tlog and CAN log (the journal stays until :meth:`finish`)."""
        self.finished = True
        self.flush()
        self.tlog.close()
        if self._can is not None:
            self._can.close()

    def finish(self, meta: dict, summary: dict | None) -> None:
        """Write ``autopilot.npz`` (then drop the journal) and ``summary.json``; idempotent streams."""
        if not self.finished:
            self.close_streams()
        if self._log is not None:
            self._log.save(self.dir / NPZ_NAME, meta)
            if self._journal is not None:
                self._journal.close(remove=True)
                self._journal = None
        if summary is not None:
            write_json_atomic(self.dir / SUMMARY_NAME, summary)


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

