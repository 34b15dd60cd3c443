"""What a replay returns and writes: :class:`ReplayResult` and the output directory.

``--out DIR`` (default :func:`default_out_dir`, ``runs/<stamp>-replay-<name>/``)
holds ``mavlink.tlog`` (the inbound messages, :func:`_copy_inbound`, and the
replayed loop's outbound), ``autopilot.npz`` (the replayed per-cycle log),
``replay.json`` (the result) and, for a run directory, its ``config.json``
(:func:`_finish_out`). The replay itself: :mod:`autopilot.replay.run`.
"""
from __future__ import annotations

import dataclasses
import datetime as _dt
from pathlib import Path

import numpy as np

from autopilot.replay.link import ReplayLink
from autopilot.logs.recorder import CONFIG_NAME, TLOG_NAME, write_json_atomic
from autopilot.logs.tlog import TlogWriter
from autopilot.loop.clock import NS_PER_S

__all__ = ["ReplayResult", "default_out_dir"]


@dataclasses.dataclass
class ReplayResult:
    """What :func:`autopilot.replay.run.replay` returns: the result dict (``as_dict``), the replayed runner and
    the output dir."""

    result: dict
    runner: object
    out_dir: Path | None

    def as_dict(self) -> dict:
        return self.result


def _out_writer(out_dir: Path | None, epoch_offset_us: int):
    if out_dir is None:
        return None
    out_dir.mkdir(parents=True, exist_ok=True)
    return TlogWriter(out_dir / TLOG_NAME, epoch_offset_us)


def default_out_dir(path: str | Path, root: str | Path = "runs") -> Path:
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%S.%fZ")
    p = Path(path)
    return Path(root) / f"{stamp}-replay-{(p if p.is_dir() else p.parent if p.name == TLOG_NAME else p).stem}"


def _copy_inbound(writer: TlogWriter, link: ReplayLink) -> None:
    """Wrap ``link.read`` so that every inbound message delivered is also written to ``writer``."""
    read = link.read

    def recording_read(max_datagrams: int = 1000):
        msgs = read(max_datagrams)
        if msgs:
            s = link.clock.now_ns()
            for m in msgs:
                writer.write(s, bytes(m.get_msgbuf()))
        return msgs

    link.read = recording_read


def _sim_span(runner) -> float:
    t = runner.log.arrays()["t_clock_ns"] if runner.log.n else np.zeros(0)
    return float(t[-1] - t[0]) / NS_PER_S + runner.dt if t.size else 0.0


def _finish_out(out: Path | None, writer, runner, result: dict, config: dict | None) -> None:
    if out is None:
        return
    writer.close()
    runner.log.save(out / "autopilot.npz", {"replay_of": result["path"], "runner": runner.summary()})
    if config is not None:
        write_json_atomic(out / CONFIG_NAME, {**config, "replay_of": result["path"]})
    write_json_atomic(out / "replay.json", result)
