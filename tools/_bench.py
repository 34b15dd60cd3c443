"""What the benchmarks ``python tools/bench_{can,loop,replay}.py [--json]`` share.

Importing this module (``python tools/x.py`` puts ``tools/`` on the path, as for ``figures``) puts this
checkout first on ``sys.path``, so a benchmark measures the code beside it and not an installed copy;
:func:`machine` is the head of each report (the load it was measured under) and :func:`machine_line` that
head in the printed table.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
"""The repository."""
sys.path.insert(0, str(ROOT))


def machine() -> dict:
    """``load_average_1min`` and ``cpus``: benchmark timings depend on what else the machine runs."""
    return {"load_average_1min": os.getloadavg()[0], "cpus": os.cpu_count()}


def machine_line(res: dict) -> str:
    """The report's first line: ``load average L on N CPUs``."""
    return f"load average {res['load_average_1min']:.2f} on {res['cpus']} CPUs"
