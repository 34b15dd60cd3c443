"""Run a campaign: its cases on a back end, the rows appended as they finish, a killed campaign resumed.

:func:`run_campaign` expands the spec, reads back the rows of an earlier run in the same output directory
(:class:`autopilot.campaign.results.ResultStore`; matched on the case keys), runs only the missing cases
(serially with one worker, else on a pool of local processes, or on Ray), appends each row as it finishes and,
at the end, writes the report (:mod:`autopilot.campaign.report`). Progress: a line on stderr per case
(done/total, ETA), or a callable of your own.
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

from auv.config.validate import ConfigError
from autopilot.campaign.backends import default_workers, pool_cases, ray_cases, serial_cases
from autopilot.campaign.spec import CampaignSpec, Case

__all__ = ["run_campaign", "CampaignResult", "select", "row_columns", "ProgressLine"]


@dataclass
class CampaignResult:
    """What :func:`run_campaign` did.

    Attributes
    ----------
    rows : one row per case of the campaign (or of ``only``), in case order.
    out_dir : the output directory (None: nothing written).
    ran : cases run now; resumed : cases whose rows were read back from ``out_dir``.
    wall_s : wall time of this call (s).
    report : the report files written (name → path; empty when none).
    """

    rows: list[dict]
    out_dir: Path | None
    ran: int
    resumed: int
    wall_s: float
    report: dict


def row_columns(spec: CampaignSpec) -> list[str]:
    """The columns of the results files: ``index``, ``key``, the configuration's, the metrics."""
    from autopilot.campaign.case import METRIC_COLUMNS

    return ["index", "key", *spec.column_names(), *METRIC_COLUMNS]


def select(cases: list[Case], only: Iterable[str], source: str) -> list[Case]:
    """The cases named by ``only`` (whole keys or unique prefixes of at least 4 digits), in case order."""
    picked: dict[int, Case] = {}
    for want in only:
        hits = [c for c in cases if c.key.startswith(want)] if len(want) >= 4 else []
        if len(hits) != 1:
            why = "no case has" if not hits else f"{len(hits)} cases have"
            raise ConfigError(f"{source}: --only {want}: {why} this key (of {len(cases)} cases; --dry-run lists "
                              "them; a prefix needs at least 4 hex digits)")
        picked[hits[0].index] = hits[0]
    return [picked[i] for i in sorted(picked)]


class ProgressLine:
    """A line on stderr per finished case: ``campaign NAME: 12/200 (3 read back) mlnn 1a2b… on_path 0.071 m,
    4.1 s; ETA 5m02s`` (the ETA from this run's elapsed time per case so far)."""

    def __init__(self, name: str, stream=None):
        self.name, self.stream, self.t0, self.first = name, stream or sys.stderr, time.perf_counter(), None

    def __call__(self, done: int, total: int, row: dict, ran: int) -> None:
        elapsed = time.perf_counter() - self.t0
        left = total - done
        eta = elapsed / ran * left if ran else None
        err = row.get("max_pos_err_last_half_m")
        what = f"{row.get('verdict')} {'-' if err is None else f'{err:.3g} m'}"
        eta_text = "-" if eta is None else (f"{int(eta // 60)}m{int(eta % 60):02d}s" if left else "done")
        print(f"campaign {self.name}: {done}/{total} {row.get('controller')} {row['key']} {what}, "
              f"{row.get('wall_s') or 0:.1f} s; ETA {eta_text}", file=self.stream, flush=True)


def run_campaign(spec: CampaignSpec, out_dir: Path | None = None, workers: int | None = None, ray: str | None = None,
                 progress: bool | Callable = False, only: Iterable[str] | None = None,
                 report: bool = True, session=None) -> CampaignResult:
    """Run the cases of ``spec`` that ``out_dir`` has no row for.

    Parameters
    ----------
    out_dir : the output directory (results, report); None: nothing written, nothing read back.
    workers : local processes (default: all cores; 1: in this process); with ``ray="local"``, its CPUs.
    ray : None (local), ``"local"``, ``"auto"`` or a cluster address (:func:`autopilot.campaign.backends.ray_cases`).
    progress : True: a line on stderr per case (:class:`ProgressLine`); a callable: called as
        ``progress(done, total, row, ran)`` after each case (``done`` counts the rows read back too).
    only : keys (or unique prefixes) of the cases to run, whatever ``out_dir`` holds; no report.
    report : write ``report.md``, ``report.json`` and ``boxplots.png`` at the end (with ``out_dir``, without ``only``).
    session : a :func:`autopilot.campaign.backends.backend_session`'s, kept across campaigns (its process pool).

    Returns
    -------
    CampaignResult
    """
    from autopilot.campaign.results import ResultStore

    t0 = time.perf_counter()
    cases = spec.cases()
    if only is not None:
        cases = select(cases, list(only), spec.source)
    store = ResultStore(Path(out_dir), row_columns(spec)) if out_dir is not None else None
    try:
        old = store.latest() if (store is not None and only is None) else {}
        rows: dict[str, dict] = {c.key: {**old[c.key], "index": c.index} for c in cases if c.key in old}
        resumed = len(rows)
        todo = [c for c in cases if c.key not in rows]
        if progress is True:
            progress = ProgressLine(spec.name)
            if resumed:
                print(f"campaign {spec.name}: {resumed} of {len(cases)} cases read back from {store.dir}, "
                      f"{len(todo)} to run", file=sys.stderr, flush=True)
        n = min(workers or default_workers(), max(1, len(todo)))
        if ray is not None:
            gen = ray_cases(todo, ray, workers)
        elif n <= 1:
            gen = serial_cases(todo)
        elif session is not None and session.pool is not None:
            gen = pool_cases(todo, session.pool_workers, session.pool)
        else:
            gen = pool_cases(todo, n)
        ran = 0
        try:
            for case, row in gen:
                row = {"index": case.index, **row}
                rows[case.key] = row
                ran += 1
                if store is not None:
                    store.append(row)
                if progress:
                    progress(resumed + ran, len(cases), row, ran)
        finally:
            gen.close()
        ordered = [rows[c.key] for c in cases]
        files: dict = {}
        if store is not None:
            pq = store.write_parquet()
            if pq is not None:
                files["parquet"] = pq
            if report and only is None:
                from autopilot.campaign.report import write_report

                files.update(write_report(spec, ordered, store.dir, ran=ran, resumed=resumed,
                                          wall_s=time.perf_counter() - t0))
    finally:
        if store is not None:
            store.close()
    return CampaignResult(rows=ordered, out_dir=store.dir if store is not None else None, ran=ran, resumed=resumed,
                          wall_s=time.perf_counter() - t0, report=files)
