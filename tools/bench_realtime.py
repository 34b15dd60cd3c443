"""Real-time benchmark: the HIL plant and the autopilot as two processes on the wall clock, cell by cell.

Each cell starts ``hil-plant --mode realtime`` and ``autopilot run`` (the README's "two processes by hand", with
the shipped defaults: delay compensation and gain schedule ``auto``), optionally MAVProxy between them as a
router, optionally a process keeping one core busy, flies ``--duration`` seconds and reports:

* the true position error (max over the last half, from the plant's truth log) and its ratio to the same
  scenario in lockstep at zero delay (``autopilot demo``, measured first);
* diverged (the plant's state ran away, or the error went past 10 m), the saturated fraction, the loop's jitter p99;
* the delays the plant applied (sensor latency, command delay) beside what the loop measured (sensor age,
  command delay) — the measured parts also hold the link's own (about 1–4 ms on loopback, the zero cell's).

Cells: by default one factor at a time around the zero cell (latency 0/10/20/50/100 ms, command delay 0/20/50
ms, ArduSub-like stream rates, through MAVProxy, one core busy), for paper-helix and bluerov-helix;
``--full`` for every combination; ``--quick`` a handful of 20 s cells. Only 127.0.0.1 is used.

    python tools/bench_realtime.py --quick
    python tools/bench_realtime.py --scenarios bluerov-helix --latency-ms 0,50 --json
    python tools/bench_realtime.py --full --duration 60

Exit status 0 (whatever the cells did); 2 bad arguments.
"""
from __future__ import annotations

import argparse
import itertools
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ARDUSUB_STREAMS = ("ATTITUDE=50", "ATTITUDE_QUATERNION=50", "HIGHRES_IMU=50", "LOCAL_POSITION_NED=5")
"""ArduSub-like rates (Hz): attitude and IMU at 50, position from a DVL at 5."""
DIVERGED_M = 10.0


@dataclass(frozen=True)
class Cell:
    scenario: str
    latency_ms: float = 0.0
    command_delay_ms: float = 0.0
    rates: str = "requested"  # or "ardusub"
    router: str = "direct"  # or "mavproxy"
    load: str = "idle"  # or "busy"


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env() -> dict:
    return dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p))


def _stop(p: subprocess.Popen | None, timeout: float = 5.0) -> None:
    if p is None or p.poll() is not None:
        return
    p.send_signal(signal.SIGINT)
    try:
        p.wait(timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait()


def lockstep_reference(scenario: str, duration: float) -> float | None:
    """The lockstep, zero-delay error of ``scenario`` (max over the last half, m)."""
    with tempfile.TemporaryDirectory() as tmp:
        r = subprocess.run([sys.executable, "-m", "autopilot", "demo", "--scenario", scenario, "--duration",
                            repr(duration), "--json", "--run-dir", str(Path(tmp) / "ref")], cwd=ROOT, env=_env(),
                           capture_output=True, text=True, timeout=600)
    try:
        return json.loads(r.stdout)["max_pos_err_last_half_m"]
    except (ValueError, KeyError):
        return None


def run_cell(cell: Cell, duration: float, workdir: Path) -> dict:
    env = _env()
    a_port = _free_port()  # the autopilot listens here
    plant_url = f"udpout:127.0.0.1:{a_port}"
    procs: list[subprocess.Popen] = []
    out: dict = {**asdict(cell)}
    try:
        if cell.load == "busy":
            procs.append(subprocess.Popen([sys.executable, "-c", "while True: pass"]))
        if cell.router == "mavproxy":
            exe = shutil.which("mavproxy.py")
            if exe is None:
                return {**out, "error": "mavproxy.py not found (pip install -e '.[bench]')"}
            m_port = _free_port()
            plant_url = f"udpout:127.0.0.1:{m_port}"
            procs.append(subprocess.Popen([exe, f"--master=udpin:127.0.0.1:{m_port}",
                                           f"--out=udpout:127.0.0.1:{a_port}", "--daemon", "--non-interactive"],
                                          cwd=workdir, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                          stdin=subprocess.DEVNULL, env=env))
            time.sleep(1.0)
        plant_cmd = [sys.executable, "-m", "hil_plant", "--scenario", cell.scenario, "--mode", "realtime",
                     "--url", plant_url, "--duration", repr(duration + 3.0), "--run-dir", str(workdir),
                     "--latency-ms", repr(cell.latency_ms), "--command-delay-ms", repr(cell.command_delay_ms)]
        if cell.rates == "ardusub":
            for s in ARDUSUB_STREAMS:
                plant_cmd += ["--sensor-rate", s]
        plant = subprocess.Popen(plant_cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                                 stderr=open(workdir / "plant.log", "w"), stdin=subprocess.DEVNULL)
        procs.append(plant)
        ap = subprocess.Popen([sys.executable, "-m", "autopilot", "run", "--connect", f"udpin:127.0.0.1:{a_port}",
                               "--scenario", cell.scenario, "--duration", repr(duration), "--json", "--quiet",
                               "--log-dir", str(workdir / "ap")], cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL)
        procs.append(ap)
        try:  # the run ends after --duration of vehicle time; a loop that never got going is stopped
            ap.wait(duration + 60.0)
        except subprocess.TimeoutExpired:
            out["stopped"] = True
            _stop(ap, 15.0)
        _stop(plant)
        try:
            summary = json.loads((workdir / "ap" / "summary.json").read_text())
        except (OSError, ValueError):
            return {**out, "error": f"autopilot exited {ap.returncode} without a summary"}
        truth_path = workdir / "truth.npz"
        plant_rc = plant.returncode
        return {**out, **_measures(summary, truth_path if truth_path.exists() else None, plant_rc)}
    finally:
        for p in reversed(procs):
            _stop(p)


def _measures(summary: dict, truth_path: Path | None, plant_rc: int | None) -> dict:
    t = summary.get("timing") or {}
    loop = summary.get("loop") or {}
    m = {"loop_jitter_p99_us": loop.get("jitter_p99_us"), "overruns": loop.get("overruns"),
         "measured_age_ms": None if t.get("sensor_age_s") is None else 1e3 * t["sensor_age_s"],
         "measured_command_ms": None if t.get("command_s") is None else 1e3 * t["command_s"],
         "measured_delay_ms": None if t.get("loop_delay_s") is None else 1e3 * t["loop_delay_s"],
         "measured_spread_ms": None if t.get("spread_s") is None else 1e3 * t["spread_s"],
         "gain_scale": t.get("gain_scale"), "predictor_ms": None if t.get("predictor_s") is None
         else 1e3 * t["predictor_s"], "failsafes": sum(1 for _, e in summary.get("events", []) if "FAILSAFE" in e),
         "plant_returncode": plant_rc}
    if truth_path is not None:
        tr = np.load(truth_path)
        pe = np.linalg.norm(tr["x"][:, 0:3] - tr["eta_d"], axis=1)
        armed = tr["armed"] > 0.5 if "armed" in tr else np.ones(pe.size, bool)
        idx = np.nonzero(armed)[0]
        if idx.size:
            pe_a = pe[idx[0]: idx[-1] + 1]
            half = pe_a[pe_a.size // 2:]
            m["true_err_last_half_m"] = float(np.max(half)) if half.size else None
            m["diverged"] = bool(plant_rc == 3 or not np.all(np.isfinite(half)) or np.max(half) > DIVERGED_M)
        cmd = tr["command"] if "command" in tr else None
        if cmd is not None and cmd.size:
            m["saturated_fraction"] = float(np.mean(np.any(np.abs(cmd[idx]) >= 0.999, axis=1))) if idx.size else None
    return m


def plan(args) -> list[Cell]:
    scen = args.scenarios.split(",")
    lat = [float(x) for x in args.latency_ms.split(",")]
    cmd = [float(x) for x in args.command_delay_ms.split(",")]
    if args.full:
        return [Cell(s, l, c, r, ro, lo) for s, l, c, r, ro, lo in itertools.product(
            scen, lat, cmd, ("requested", "ardusub"), ("direct", "mavproxy"), ("idle", "busy"))]
    cells = []
    for s in scen:  # one factor at a time around the zero cell
        cells += [Cell(s, latency_ms=l) for l in lat]
        cells += [Cell(s, command_delay_ms=c) for c in cmd if c]
        cells += [Cell(s, rates="ardusub"), Cell(s, router="mavproxy"), Cell(s, load="busy"),
                  Cell(s, latency_ms=20.0, command_delay_ms=20.0, router="mavproxy", load="busy")]
    return list(dict.fromkeys(cells))


def _fmt(v, spec=".3g") -> str:
    return "-" if v is None else (format(v, spec) if isinstance(v, float) else str(v))


def table(rows: list[dict], refs: dict) -> str:
    head = ("| scenario | latency ms | cmd delay ms | rates | router | load | true err m | × lockstep | diverged "
            "| saturated | jitter p99 µs | age ms (meas.) | cmd ms (meas.) | predictor ms | λ3 factor |")
    lines = [head, "|" + "|".join("---" for _ in range(15)) + "|"]
    for r in rows:
        ref = refs.get(r["scenario"])
        err = r.get("true_err_last_half_m")
        ratio = None if (err is None or not ref) else err / ref
        gs = r.get("gain_scale") or [None, None]
        lines.append("| " + " | ".join([
            r["scenario"], _fmt(r["latency_ms"], "g"), _fmt(r["command_delay_ms"], "g"), r["rates"], r["router"],
            r["load"], _fmt(err), _fmt(ratio, ".2f"), _fmt(r.get("diverged", r.get("error"))),
            _fmt(r.get("saturated_fraction"), ".2f"), _fmt(r.get("loop_jitter_p99_us"), ".0f"),
            _fmt(r.get("measured_age_ms"), ".1f"), _fmt(r.get("measured_command_ms"), ".1f"),
            _fmt(r.get("predictor_ms"), ".1f"), _fmt(gs[1], ".2f")]) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenarios", default="paper-helix,bluerov-helix")
    ap.add_argument("--latency-ms", default="0,10,20,50,100")
    ap.add_argument("--command-delay-ms", default="0,20,50")
    ap.add_argument("--duration", type=float, default=40.0, metavar="S", help="each cell (default 40 s)")
    ap.add_argument("--full", action="store_true", help="every combination of the factors")
    ap.add_argument("--quick", action="store_true", help="a few 20 s cells")
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    args = ap.parse_args(argv)
    if args.quick:
        args.duration = min(args.duration, 20.0)
        cells = [Cell("paper-helix"), Cell("paper-helix", latency_ms=20.0), Cell("bluerov-helix"),
                 Cell("bluerov-helix", latency_ms=50.0), Cell("bluerov-helix", command_delay_ms=50.0)]
    else:
        cells = plan(args)
    refs = {s: lockstep_reference(s, args.duration) for s in dict.fromkeys(c.scenario for c in cells)}
    rows = []
    for i, cell in enumerate(cells, 1):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.monotonic()
            r = run_cell(cell, args.duration, Path(tmp))
            r["wall_s"] = round(time.monotonic() - t0, 1)
        rows.append(r)
        print(f"[{i}/{len(cells)}] {cell}: err {_fmt(r.get('true_err_last_half_m'))} m, "
              f"diverged {r.get('diverged', r.get('error'))}", file=sys.stderr, flush=True)
    if args.json:
        print(json.dumps({"duration_s": args.duration, "lockstep_reference_m": refs, "cells": rows}, default=str))
    else:
        print(table(rows, refs))
        print(f"\nlockstep, zero delay (m): {refs}; each cell {args.duration:g} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
