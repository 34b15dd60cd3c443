"""Run directories: where a run's directory goes, what ``autopilot run`` records, and reading one back.

The layout is in :mod:`autopilot.logs`. :func:`open_run_dir` reads any run
directory, also one whose autopilot was killed (no ``summary.json``, the
per-cycle log still as the ``cycles.npy`` journal, a tlog cut inside its last
record): :class:`RunDir` says what is there and loads it.
"""
from __future__ import annotations

import datetime as _dt
import json
from dataclasses import dataclass
from pathlib import Path

from autopilot.logs.cycle_log import JOURNAL_NAME, NPZ_NAME, load_cycles
from autopilot.logs.recorder import CAN_NAME, CONFIG_NAME, SUMMARY_NAME, TLOG_NAME, RunRecorder, run_config
from autopilot.logs.segments import segment_paths
from autopilot.logs.tlog import TlogStats, read_tlog_all, tlog_files

__all__ = ["default_run_dir", "record_cli_run", "write_cli_config", "RunDir", "open_run_dir"]


def default_run_dir(scenario: str, controller: str, root: str | Path = "runs", kind: str = "") -> Path:
    """``runs/<UTC timestamp>-<scenario>-<controller>[-kind]/``."""
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%S.%fZ")
    return Path(root) / f"{stamp}-{Path(scenario).stem}-{controller}{'-' + kind if kind else ''}"


def record_cli_run(args, clock) -> RunRecorder:
    """The recorder of an ``autopilot run``, in ``--log-dir`` (default ``runs/<stamp>-<scenario>-<controller>-run``).

    ``clock`` is the run's :class:`~autopilot.loop.clock.StampingClock`. Wrap the link with
    :meth:`RunRecorder.wrap` before anything else sends on it, then
    call :func:`write_cli_config` once the settings are final.
    """
    d = Path(args.log_dir) if args.log_dir else default_run_dir(args.scenario, args.controller, kind="run")
    return RunRecorder(d, lockstep=args.lockstep, clock=clock, log_rate=getattr(args, "log_rate", None))


def write_cli_config(rec: RunRecorder, args, scenario, vehicle, runner_config, initial_thrust_N=None) -> dict:
    """``config.json`` of an ``autopilot run``: every command-line option, the runner and pipeline settings
    as ``autopilot.cli.run`` makes them (keep the two in step), the TOML copies."""
    pipeline = {"controller": args.controller, "dt": 1.0 / runner_config.rate_hz, "actuators": "thrusters",
                "thrust_scale": getattr(args, "thrust_scale", 1.0), "lag_compensation": True,
                "anti_windup": "compensate",
                "delay_compensation_s": None if scenario.delay_compensation_auto else scenario.delay_compensation_s,
                "gain_schedule": scenario.gain_schedule, "reference": getattr(args, "reference", None) or "scenario",
                "engine": getattr(args, "engine", "reference")}
    return rec.write_config(run_config(
        "run", options=dict(vars(args)), scenario=scenario, vehicle=vehicle, pipeline=pipeline,
        runner_config=runner_config, initial_thrust_N=initial_thrust_N,
        route={"output": getattr(args, "output", "hil")},
        link={"url": args.connect, "system_id": args.system_id, "component_id": args.component_id}),
        scenario.source, vehicle.source)


@dataclass
class RunDir:
    """A run directory as found on disk.

    Attributes
    ----------
    path : the directory.
    config : ``config.json`` (empty if missing).
    complete : ``summary.json`` exists (the autopilot ended normally).
    """

    path: Path
    config: dict
    complete: bool

    @property
    def tlog_path(self) -> Path:
        """The live tlog (``mavlink.tlog``): the whole tlog of a short run, the newest records of a long one
        (see :meth:`tlog_files`)."""
        return self.path / TLOG_NAME

    def tlog_files(self) -> list[Path]:
        """Every file of the tlog, in order (:func:`autopilot.logs.tlog.tlog_files`)."""
        return tlog_files(self.tlog_path)

    @property
    def can_path(self) -> Path:
        return self.path / CAN_NAME

    def files(self) -> list[str]:
        return sorted(p.name for p in self.path.iterdir())

    def summary(self) -> dict | None:
        p = self.path / SUMMARY_NAME
        return json.loads(p.read_text()) if p.is_file() else None

    def cycles(self):
        """``(arrays, meta)`` of the per-cycle log (``autopilot.npz``, else the ``cycles.npy`` journal)."""
        return load_cycles(self.path)

    def has_cycles(self) -> bool:
        return (self.path / NPZ_NAME).is_file() or bool(segment_paths(self.path / JOURNAL_NAME))

    def tlog(self) -> tuple[list, TlogStats]:
        """Every record of the tlog (all its files: :func:`autopilot.logs.tlog.read_tlog_all`)."""
        return read_tlog_all(self.tlog_path)


def open_run_dir(path: str | Path) -> RunDir:
    """Read what a run directory holds (raises FileNotFoundError if there is no ``config.json``)."""
    p = Path(path)
    cfg_path = p / CONFIG_NAME
    if not cfg_path.is_file():
        raise FileNotFoundError(f"{p}: no {CONFIG_NAME} (not a run directory)")
    return RunDir(p, json.loads(cfg_path.read_text()), (p / SUMMARY_NAME).is_file())
