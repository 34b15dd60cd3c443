"""Long runs: memory growth of both processes and run-directory growth, on one ``autopilot demo``.

Starts ``python -m autopilot demo`` (the autopilot in that process, the HIL plant its child), samples
the resident memory of both (``VmRSS`` in ``/proc/PID/status``) and the run directory's size every
``--every`` seconds of wall time, and reports

* memory: RSS (MiB) at the end of the first minute of flight and at the end, and the growth rate after
  the first minute (least-squares slope, MiB per hour of flight), for the autopilot and the plant;
* run directory: bytes at the end, and its growth rate after the first minute (least-squares slope
  of the size while the run goes, MB per minute of flight) and overall (final size / flight time).

Flight time of a sample is interpolated in wall time between the demo's first ``ACTIVE`` line and its
``autopilot stopped`` line (samples after that, while the run directory is finished, are left out of the
rates), so the rates are per minute and hour *of flight* in lockstep too (which runs several times faster
than real time, at a steady pace).

Usage::

    python tools/bench_long_run.py                         # lockstep bluerov-helix, 600 s of flight
    python tools/bench_long_run.py --realtime --duration 1200 --every 10
    python tools/bench_long_run.py --log-rate full --json  # every cycle's row (the old size)

Nothing here is timed against a bound: it prints what it measured (``--json`` for one JSON object).
"""
from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def rss_kb(pid: int) -> int | None:
    """``VmRSS`` of ``pid`` in kB (None once it has gone)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def dir_bytes(path: Path) -> int:
    total = 0
    try:
        for p in path.iterdir():
            try:
                total += p.stat().st_size
            except OSError:  # a segment renamed or removed while we looked
                pass
    except OSError:
        pass
    return total


def slope(xs: list[float], ys: list[float]) -> float | None:
    """Least-squares slope of ys over xs (None below three points)."""
    n = len(xs)
    if n < 3:
        return None
    mx, my = sum(xs) / n, sum(ys) / n
    sxx = sum((x - mx) ** 2 for x in xs)
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sxx if sxx > 0 else None


def run(args) -> dict:
    run_dir = Path(args.run_dir) if args.run_dir else Path(tempfile.mkdtemp(prefix="bench-long-")) / "run"
    cmd = [sys.executable, "-m", "autopilot", "demo", "--scenario", args.scenario, "--controller", args.controller,
           "--duration", repr(args.duration), "--run-dir", str(run_dir), "--json"]
    if args.realtime:
        cmd.append("--realtime")
    if args.log_rate is not None:
        cmd += ["--log-rate", args.log_rate]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen(cmd, cwd=ROOT, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    wall0 = time.monotonic()
    state = {"plant": None, "active": None, "stopped": None}

    def read_stderr():
        for line in p.stderr:
            m = re.search(r"plant pid (\d+)", line)
            if m:
                state["plant"] = int(m.group(1))
            if state["active"] is None and " ACTIVE" in line:
                state["active"] = time.monotonic() - wall0
            if "autopilot stopped" in line:
                state["stopped"] = time.monotonic() - wall0

    reader = threading.Thread(target=read_stderr, daemon=True)
    reader.start()
    raw = []  # (wall s, autopilot kB, plant kB, run dir bytes)
    try:
        while p.poll() is None:
            a = rss_kb(p.pid)
            b = rss_kb(state["plant"]) if state["plant"] else None
            if a is not None:
                raw.append((time.monotonic() - wall0, a, b, dir_bytes(run_dir)))
            time.sleep(args.every)
        out, _ = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    reader.join(timeout=5)
    summary = json.loads(out) if out.strip() else {}
    flight_s = float(summary.get("duration_s") or args.duration)
    final_bytes = dir_bytes(run_dir)
    w0 = state["active"] if state["active"] is not None else 0.0
    w1 = state["stopped"] if state["stopped"] is not None else (raw[-1][0] if raw else 1.0)
    # (wall s, flight s, autopilot kB, plant kB, run dir bytes), flight time interpolated between ACTIVE and stop
    samples = [(w, flight_s * (w - w0) / max(w1 - w0, 1e-9), a, b, d) for w, a, b, d in raw]
    after = [s for s in samples if 60.0 <= s[1] <= flight_s and s[0] <= w1]
    def mb_per_h(col):
        pts = [(s[1], s[col]) for s in after if s[col] is not None]
        k = slope([x for x, _ in pts], [y / 1024 for _, y in pts])
        return None if k is None else k * 3600.0
    def at_minute(col):
        pts = [s[col] for s in samples if s[1] >= 60.0 and s[col] is not None]
        return None if not pts else pts[0] / 1024
    def last(col):
        pts = [s[col] for s in samples if s[col] is not None and s[0] <= w1]
        return None if not pts else pts[-1] / 1024

    def peak(col):
        pts = [s[col] for s in samples if s[col] is not None]
        return None if not pts else max(pts) / 1024
    k_dir = slope([s[1] for s in after], [s[4] / 1e6 for s in after])
    files = sorted((q.name, q.stat().st_size) for q in run_dir.iterdir()) if run_dir.is_dir() else []
    return {
        "scenario": args.scenario, "controller": args.controller, "mode": "realtime" if args.realtime else "lockstep",
        "duration_s": flight_s, "log_rate": args.log_rate or "default", "samples": len(samples),
        "wall_s": round(samples[-1][0], 1) if samples else None, "run_dir": str(run_dir), "exit_status": p.returncode,
        "autopilot_rss_mib": {"at_1_min": at_minute(2), "end": last(2), "growth_mib_per_h": mb_per_h(2),
                             "peak": peak(2)},
        "plant_rss_mib": {"at_1_min": at_minute(3), "end": last(3), "growth_mib_per_h": mb_per_h(3), "peak": peak(3)},
        "timeline": [(round(w, 1), round(f, 1), a, b, d) for w, f, a, b, d in samples] if args.timeline else None,
        "run_dir_mb": {"final": final_bytes / 1e6, "growth_mb_per_min": None if k_dir is None else k_dir * 60.0,
                       "overall_mb_per_min": final_bytes / 1e6 / (flight_s / 60.0)},
        "files": files,
        "summary": {k: summary.get(k) for k in ("ub", "rmse", "max_pos_err_last_half_m", "diverged_at_s")},
    }


def _fmt(v, spec=".2f"):
    return "-" if v is None else format(v, spec)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="bluerov-helix")
    ap.add_argument("--controller", default="mlnn")
    ap.add_argument("--duration", type=float, default=600.0, metavar="S", help="flight time (default 600 s)")
    ap.add_argument("--realtime", action="store_true")
    ap.add_argument("--log-rate", default=None, help="passed to the demo (default: its default)")
    ap.add_argument("--every", type=float, default=2.0, metavar="S", help="sampling interval, wall time")
    ap.add_argument("--run-dir", default=None, help="default: a fresh temporary directory")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--timeline", action="store_true", help="with --json: every sample")
    args = ap.parse_args(argv)
    r = run(args)
    if args.json:
        print(json.dumps(r))
        return 0
    a, b, d = r["autopilot_rss_mib"], r["plant_rss_mib"], r["run_dir_mb"]
    print(f"{r['scenario']}/{r['controller']} {r['mode']} {r['duration_s']:.0f} s of flight, log rate {r['log_rate']}, "
          f"wall {r['wall_s']} s, {r['samples']} samples, exit {r['exit_status']}")
    print("| | RSS at 1 min (MiB) | RSS at the end of flight (MiB) | peak (MiB) | growth after 1 min (MiB/h) |")
    print("|---|---|---|---|---|")
    for name, m in (("autopilot", a), ("plant", b)):
        print(f"| {name} | {_fmt(m['at_1_min'], '.1f')} | {_fmt(m['end'], '.1f')} | {_fmt(m['peak'], '.1f')} | "
              f"{_fmt(m['growth_mib_per_h'])} |")
    print(f"run directory: {d['final']:.2f} MB at the end; growth after 1 min {_fmt(d['growth_mb_per_min'], '.3f')} "
          f"MB/min while running; {d['overall_mb_per_min']:.3f} MB per minute of flight overall")
    for name, size in r["files"]:
        print(f"  {name:32s} {size:>12,d} B")
    print(f"run directory: {r['run_dir']}")
    if r["timeline"]:
        for row in r["timeline"]:
            print(*row)
    return 0


if __name__ == "__main__":
    sys.exit(main())
