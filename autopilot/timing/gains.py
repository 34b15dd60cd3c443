"""Gain schedules computed where they do not disturb the loop, and remembered.

A schedule (:func:`autopilot.core.schedule.schedule`) takes 0.3–8 s of CPU (hundreds of loop analyses). The
loop cannot wait that long, and a thread would hold Python's lock for milliseconds at a time, so
:class:`ScheduleWorker` computes it in a separate process. The runner applies a result a fixed number of
cycles after it asked (waiting, in the rare case the worker is slower), so that the same inputs give the same
cycle-by-cycle behaviour live, in lockstep and in replay.

:func:`cached_schedule` keeps every result on disk (``$NNAUV_CACHE_DIR``, default
``$XDG_CACHE_HOME/nnauv-autopilot/schedule`` or ``~/.cache/…``), keyed by a hash of the request: a second run
with the same vehicle, gains and timing starts at once. The cache holds results only; a corrupt or unreadable
entry is recomputed.
"""
from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import hashlib
import json
import multiprocessing
import os
from pathlib import Path

from autopilot.core.schedule import ScheduleRequest, ScheduleResult, schedule
from autopilot.core.stability import LoopReport

__all__ = ["cached_schedule", "ScheduleWorker", "cache_dir"]

_CACHE_VERSION = 2  # bump when the analysis changes what it computes


def cache_dir() -> Path:
    env = os.environ.get("NNAUV_CACHE_DIR")
    if env:
        return Path(env) / "schedule"
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "nnauv-autopilot" / "schedule"


def _key(req: ScheduleRequest) -> str:
    return hashlib.sha256(f"{_CACHE_VERSION}:{req!r}".encode()).hexdigest()[:32]


def _to_json(res: ScheduleResult) -> dict:
    return {"k3": res.k3, "k2": res.k2, "met": res.met, "reason": res.reason,
            "worst_gain_margin": res.worst_gain_margin, "reports": [dataclasses.asdict(r) for r in res.reports],
            "nominal_unstable": res.nominal_unstable}


def _from_json(d: dict) -> ScheduleResult:
    return ScheduleResult(float(d["k3"]), float(d["k2"]), bool(d["met"]),
                          [LoopReport(**r) for r in d["reports"]], dict(d["worst_gain_margin"]), d["reason"],
                          list(d["nominal_unstable"]))


def cached_schedule(req: ScheduleRequest) -> ScheduleResult:
    """:func:`~autopilot.core.schedule.schedule`, from the disk cache when it has it."""
    path = cache_dir() / f"{_key(req)}.json"
    try:
        return _from_json(json.loads(path.read_text()))
    except (OSError, ValueError, KeyError, TypeError):
        pass
    res = schedule(req)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps(_to_json(res)))
        os.replace(tmp, path)
    except OSError:  # a read-only home: compute every time
        pass
    return res


class ScheduleWorker:
    """One worker process computing schedules (see the module docstring); :meth:`close` ends it."""

    def __init__(self):
        self._pool: cf.ProcessPoolExecutor | None = None

    def submit(self, req: ScheduleRequest) -> cf.Future:
        return self.submit_fn(cached_schedule, req)

    def warm(self) -> None:
        """Start the worker process now (live: not in the middle of a flight, where its start-up, about a
        second of CPU importing numpy, would compete with the loop)."""
        self.submit_fn(os.getpid)

    def submit_fn(self, fn, *args) -> cf.Future:
        if self._pool is None:
            self._pool = cf.ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"))
        return self._pool.submit(fn, *args)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None
