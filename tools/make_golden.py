"""Rebuild the golden replay fixtures under ``tests/data/golden/`` (a few seconds of HIL flight each).

Each fixture is the run directory of one ``autopilot demo`` (the HIL plant as a
child process, the autopilot over UDP loopback), trimmed to what replay needs:
``config.json``, ``scenario.toml``, ``vehicle.toml``, ``mavlink.tlog``,
``autopilot.npz``, ``summary.json`` (the plant's ``truth.npz`` and ``plant.log``
are dropped). ``tests/test_replay_golden.py`` replays each and requires every
command to be bit-identical, so any change of the loop's behaviour shows up.

After an *intended* change of behaviour (gains, law, filter, runner logic,
message encoding), regenerate and commit the fixtures with the change::

    python tools/make_golden.py            # all fixtures (about 10 s)
    python tools/make_golden.py --only lockstep-mlnn-helix

and say in the commit why the outputs changed. The kernels are pinned as in the tests
(:mod:`autopilot.logs.numerics`), so the fixtures replay bit for bit on any x86-64 machine with AVX2. Exit status 1 if a fixture is
larger than ``--max-kb`` (300) or does not replay identically.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from autopilot.logs.numerics import pin_kernels  # noqa: E402  (before numpy loads, here and in the demos)

pin_kernels()
GOLDEN = ROOT / "tests" / "data" / "golden"
KEEP = ("config.json", "scenario.toml", "vehicle.toml", "mavlink.tlog", "autopilot.npz", "summary.json")

FIXTURES: dict[str, list[str]] = {
    "lockstep-mlnn-helix": ["--scenario", "paper-helix", "--controller", "mlnn", "--duration", "2"],
    "lockstep-pid-far": ["--scenario", "paper-far-1", "--controller", "pid", "--duration", "2"],
    "realtime-mlnn-helix": ["--scenario", "paper-helix", "--controller", "mlnn", "--duration", "2", "--realtime"],
    "realtime-pid-sigint": ["--scenario", "paper-helix", "--controller", "pid", "--duration", "10", "--realtime"],
}
"""Fixture name → ``autopilot demo`` options."""
INTERRUPT_AFTER_S = {"realtime-pid-sigint": 1.0}
"""Fixtures stopped by SIGINT (as Ctrl-C) once the demo's progress passes this much flight (s)."""


def make(name: str, dest_root: Path = GOLDEN) -> Path:
    """Record fixture ``name`` into ``dest_root/name`` (replacing it); returns the directory."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p))
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / name
        _demo(name, run, env)
        dest = dest_root / name
        if dest.exists():
            shutil.rmtree(dest)
        dest.mkdir(parents=True)
        for f in KEEP:
            shutil.copy2(run / f, dest / f)
        cfg = json.loads((dest / "config.json").read_text())
        cfg["golden"] = {"fixture": name, "demo_options": FIXTURES[name], "made_by": "tools/make_golden.py"}
        (dest / "config.json").write_text(json.dumps(cfg, indent=2, default=str))
    return dest


def _demo(name: str, run: Path, env: dict) -> None:
    cmd = [sys.executable, "-m", "autopilot", "demo", *FIXTURES[name], "--run-dir", str(run), "--json"]
    after = INTERRUPT_AFTER_S.get(name)
    if after is None:
        r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
        # 4: flew, but left the path (a far start recorded for 2 s is still 30 m off it, as it should be)
        if r.returncode not in (0, 4):
            raise RuntimeError(f"{name}: demo failed ({r.returncode}): {r.stderr[-2000:]}")
        return
    p = subprocess.Popen(cmd, cwd=ROOT, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, text=True)
    try:
        for line in p.stderr:  # the demo's progress lines: "<scenario>/<controller> T/D s"
            m = re.search(r"(\d+\.\d)/\d+ s$", line.strip())
            if m and float(m.group(1)) >= after:
                p.send_signal(signal.SIGINT)
                break
        p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    if p.returncode not in (0, 1):
        raise RuntimeError(f"{name}: interrupted demo exited {p.returncode}")


def size_kb(d: Path) -> float:
    return sum(p.stat().st_size for p in d.iterdir()) / 1024


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", action="append", choices=sorted(FIXTURES), help="just this fixture (repeatable)")
    ap.add_argument("--out", default=str(GOLDEN), help="fixture root (default tests/data/golden)")
    ap.add_argument("--max-kb", type=float, default=300.0)
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    from autopilot.replay.run import replay_run

    bad = 0
    for name in args.only or FIXTURES:
        d = make(name, Path(args.out))
        r = replay_run(d).result
        kb = size_kb(d)
        ok = r["first_divergence"] is None and r["identical"] == r["compared"] > 0 and kb <= args.max_kb
        bad += not ok
        print(f"{name}: {kb:.0f} kB, {r['cycles']} cycles, {r['identical']}/{r['compared']} commands identical, "
              f"rows {r['rows_identical']}/{r['rows_compared']}{'' if ok else '  <-- FAILED'}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
