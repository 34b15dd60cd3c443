"""What the ``autopilot`` subcommands share: console lines, signals, the real-time priority, progress, exit status."""
from __future__ import annotations

import dataclasses
import os
import signal
import sys


def stderr(text: str) -> None:
    print(f"autopilot: {text}", file=sys.stderr, flush=True)


def install_signals(stop) -> None:
    def handler(signum, frame):
        stop()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def set_rt_priority(priority: int) -> bool:
    """SCHED_FIFO at ``priority`` for this process (children inherit it); False (and a warning) if refused.

    A loaded machine delays an ordinary process's wake-ups by milliseconds; a
    real-time policy keeps the loop's jitter in the tens of µs (tools/bench_loop.py).
    """
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return True
    except (OSError, AttributeError) as exc:
        stderr(f"warning: cannot set SCHED_FIFO priority {priority}: {exc}; running at normal priority")
        return False


class Progress:
    """A progress bar on stderr when it is a terminal, else a line every 10 %."""

    def __init__(self, label: str, enabled: bool):
        self.label, self.enabled, self.tty, self.last = label, enabled, sys.stderr.isatty(), -1

    def __call__(self, t: float, dur: float) -> None:
        if not self.enabled or not dur:
            return
        frac = min(1.0, max(0.0, t / dur))
        if self.tty:
            n = int(frac * 30)
            sys.stderr.write(f"\r{self.label} [{'#' * n}{'.' * (30 - n)}] {t:7.1f}/{dur:.0f} s")
            sys.stderr.flush()
        elif int(frac * 10) > self.last:
            self.last = int(frac * 10)
            stderr(f"{self.label} {t:.1f}/{dur:.0f} s")

    def done(self) -> None:
        if self.enabled and self.tty:
            sys.stderr.write("\r" + " " * 80 + "\r")


def exit_status(s: dict, said: bool) -> int:
    """The exit status of a run or demo from its summary (:func:`autopilot.report.exit_status`); one that
    left the path says so on stderr when the table (``said``) was not printed (``--json``, ``--quiet``)."""
    from autopilot.report import exit_status, path_line

    rc = exit_status(s)
    if rc and not said:
        stderr(path_line(s))
    return rc


def timing_options(sc, args):
    """The scenario with ``--delay-compensation`` and ``--gain-schedule`` applied."""
    if hasattr(args, "delay_compensation"):
        sc = sc.with_delay_compensation(args.delay_compensation)
    if getattr(args, "gain_schedule", None):
        sc = dataclasses.replace(sc, gain_schedule=args.gain_schedule)
    return sc
