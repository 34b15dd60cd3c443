"""The ground-station figures of issue 14, end to end: ``autopilot run --gcs`` and the HIL plant as processes, a
pymavlink ground station on the ``--gcs`` endpoint, the plant's truth log (every frame) as the measure.

Per configuration (scenario × time base):

* **mission**: uploaded over the mission protocol once the loop is ACTIVE, then AUTO (DO_SET_MODE 3): home;
  DO_CHANGE_SPEED 0.5 m/s; a waypoint 6 m ahead (hold 3 s, radius 0.5 m); one 5 m to port after a turn
  (radius 1 m); one back towards the start and 2 m deeper (radius 1 m). Per leg: its time (plant time from the
  leg's MISSION_CURRENT to its MISSION_ITEM_REACHED), the true distance to the waypoint when the report arrived
  (the arrival error; the executor judges the measured position, so noise can put it a little beyond the radius),
  the closest approach during the leg; the fraction of frames with a thruster command at its limit.
* **guided**: GUID_SPEED 0.5, GUIDED 20 m ahead, and a new target 10 m at 75° to starboard when the reference is
  half-way; per command: the saturated fraction and the largest |command| in the 2 s after it (and before).

Configurations: ``bluerov-lockstep``, ``bluerov-realtime`` (both paced by the wall clock, the plant's sensors
20 ms late: ``--latency-ms 20``), ``paper-lockstep``. Plant time of an event = the last frame the plant sent
before the ground station heard it (CLOCK_MONOTONIC on both sides: tests/test_gcs_harness.py).

    python tools/gcs_figures.py [--json] [--only bluerov-lockstep,paper-lockstep] [--what mission,guided]
                                [--repeat N] [--keep DIR]

A real-time configuration takes its plant time in wall time (mission 75 s, guided 32 s).
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from autopilot.logs.numerics import pin_kernels  # noqa: E402

pin_kernels()  # before numpy: the runs' kernels as the tests' (tests/conftest.py)

from auv.wire.mavlink import mavlink2 as M  # noqa: E402
from tests.test_gcs_harness import (AUTO, Flight, guided_switch, leg_figures, saturated,  # noqa: E402
                                    switch_figures)

L = M.MAV_FRAME_LOCAL_NED
NAN = float("nan")
CONFIGS = {"bluerov-lockstep": ("bluerov-helix", False), "bluerov-realtime": ("bluerov-helix", True),
           "paper-lockstep": ("paper-helix", False)}
START = {"bluerov-helix": (10.0, 0.0, 0.0), "paper-helix": (30.0, 0.0, 0.0)}  # on the helix, going west
MISSION_S, GUIDED_S = 75.0, 32.0


def mission_items(scenario: str):
    n, e, d = START[scenario]
    return [(0, L, 16, 0, 0, 0, 0, 0, 0, 0),
            (1, L, 178, 1, 0.5, -1, 0, 0, 0, 0),
            (2, L, 16, 3.0, 0.5, 0, NAN, n, e - 6.0, d + 0.5),
            (3, L, 16, 0.0, 1.0, 0, NAN, n - 5.0, e - 8.0, d + 1.0),
            (4, L, 16, 0.0, 1.0, 0, NAN, n - 1.0, e - 2.0, d + 2.0)]


def _flight(root: Path, name: str, what: str, duration_s: float) -> Flight:
    scenario, rt = CONFIGS[name]
    return Flight(root / f"{name}-{what}", scenario, duration_s, realtime=rt, latency_ms=20.0 if rt else 0.0)


def run_mission(root: Path, name: str) -> dict:
    scenario, _ = CONFIGS[name]
    items = mission_items(scenario)
    f = _flight(root, name, "mission", MISSION_S)
    t0 = time.monotonic()
    try:
        st = f.station
        st.connect(timeout_s=30.0)
        ack, _ = st.upload(items)
        assert ack.type == M.MAV_MISSION_ACCEPTED, ack
        assert st.set_mode(AUTO).result == M.MAV_RESULT_ACCEPTED
        rc = f.finish(timeout_s=MISSION_S + 60.0)
    finally:
        f.close()
    truth, meta = f.truth()
    legs = leg_figures(st, truth, items)
    done = [m for _, m in st.of("MISSION_CURRENT") if m.mission_state == M.MISSION_STATE_COMPLETE]
    return {"config": name, "what": "mission", "rc": rc, "wall_s": round(time.monotonic() - t0, 1),
            "legs": legs, "reached": [g["seq"] for g in legs], "complete": bool(done),
            "sat_frac": float(saturated(truth).mean()), "frames": int(len(truth["t"])),
            "thrust_stops": meta.get("counters", {}).get("thrust_stops")}


def run_guided(root: Path, name: str) -> dict:
    f = _flight(root, name, "guided", GUIDED_S)
    t0 = time.monotonic()
    try:
        st = f.station
        st.connect(timeout_s=30.0)
        g = guided_switch(st)
        rc = f.finish(timeout_s=GUIDED_S + 60.0)
    finally:
        f.close()
    truth, meta = f.truth()
    sw = [switch_figures(truth, t) for t in g["t_ns"]]
    return {"config": name, "what": "guided", "rc": rc, "wall_s": round(time.monotonic() - t0, 1),
            "switches": sw, "sat_frac": float(saturated(truth).mean()),
            "thrust_stops": meta.get("counters", {}).get("thrust_stops")}


def _table(results) -> str:
    rows = ["| config | run | leg / command | plant time (s) | leg time (s) | arrival error (m) | radius (m) | "
            "closest (m) | sat. 2 s after | max |u| 2 s before → after |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        if r["what"] == "mission":
            for g in r["legs"]:
                rows.append(f"| {r['config']} | mission | item {g['seq']} | {g['t_reached_s']:.2f} | {g['leg_s']:.2f} |"
                            f" {g['err_at_report_m']:.3f} | {g['radius_m']:g} | {g['closest_in_leg_m']:.3f} | | |")
            rows.append(f"| {r['config']} | mission | whole (reached {r['reached']}, complete {r['complete']}) | | | |"
                        f" | | {100 * r['sat_frac']:.2f} % of frames | |")
        else:
            for i, s in enumerate(r["switches"]):
                before = "–" if s["peak_before"] is None else f"{s['peak_before']:.3f}"
                rows.append(f"| {r['config']} | guided | target {i + 1} | {s['t_s']:.2f} | | | | |"
                            f" {100 * s['sat_after']:.1f} % | {before} → {s['peak_after']:.3f} |")
    return "\n".join(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    ap.add_argument("--only", default=",".join(CONFIGS), help="configurations, comma-separated")
    ap.add_argument("--what", default="mission,guided", help="mission, guided or both")
    ap.add_argument("--repeat", type=int, default=1, help="runs of each")
    ap.add_argument("--keep", default=None, help="keep the run directories here")
    args = ap.parse_args(argv)
    names = [n for n in args.only.split(",") if n]
    for n in names:
        if n not in CONFIGS:
            ap.error(f"--only {n}: one of {', '.join(CONFIGS)}")
    root = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="gcs-figures-"))
    results = []
    for rep in range(args.repeat):
        for n in names:
            for what in args.what.split(","):
                sub = root / f"rep{rep}"
                r = run_mission(sub, n) if what == "mission" else run_guided(sub, n)
                r["repeat"] = rep
                results.append(r)
                print(f"{n} {what} #{rep}: rc {r['rc']}, {r['wall_s']} s", file=sys.stderr)
    if args.json:
        print(json.dumps(results, indent=1, default=float))
    else:
        print(_table(results))
    return 0 if all(r["rc"] == 0 for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
