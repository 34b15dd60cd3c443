"""Measure the guidance modes in the offline closed loop (real plant, thrusters, disturbances, noise; seeded).

Runs, on ``bluerov-helix`` and ``paper-helix`` (their vehicles, gains, Table 2 disturbances, noise), with
``actuators = "thrusters"``; the vehicle starts on the scenario's helix, moving, and the guidance engages
HOLD there:

* ``goto``: GUIDED to a target 20 m ahead (at 2 s), then, when the vehicle is half-way, a new target 10 m
  away at 75° to starboard of its direction of travel; the true position error to the reference (max, and
  over each 2 s after a command), the fraction of saturated periods (overall, and in the 2 s after each
  command), the arrival (closest approach of the vehicle to the target, and when);
* ``behind``: GUIDED to a target 10 m straight behind the vehicle (the hard case: the reference turns
  round); the same figures;
* ``mission``: four waypoints: 12 m ahead; 10 m to starboard of it with a 10 s hold; one behind the direction
  of travel and 2 m deeper; back to the start (the last: HOLD there); per leg the time from ``current`` to
  ``reached``, the closest approach, and that every leg was reached;
* ``hold``: HOLD, and at 20 s a push of 0.3 m/s in surge (x[7]); the largest true error to the loiter
  afterwards and the largest distance from the engage point; ``hold-sway``: the same with 0.1 m/s of sway
  (x[8]). (0.2 m/s of sway on bluerov: 99 % of the periods saturated and 1.3–1.6 m of error for the 40 s
  after, a matter of the law, not of the reference; 0.1 m/s: 0.086 m.)

``python tools/guidance_measure.py [--json] [--only goto,behind,mission,hold] [--vehicles bluerov-helix,...]``
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from auv.config import load_scenario, load_vehicle  # noqa: E402
from autopilot.guidance.legs import Waypoint  # noqa: E402
from autopilot.guidance.modes import Guidance  # noqa: E402
from autopilot.sim.offline import simulate  # noqa: E402

SCENARIOS = ("bluerov-helix", "paper-helix")


def _travel(g, t: float) -> float:
    """The direction of travel (NED bearing, rad) of the reference at ``t``. Not the vehicle's heading: the law
    does not regulate it, and the vehicles here often fly crabbing or backwards (measured: bluerov in GUIDED
    at surge −0.3 m/s, paper-helix with 0.25 m/s of sway), so "ahead" and "behind" mean along the motion."""
    v = g(t)[1]
    return math.atan2(float(v[1]), float(v[0]))


def _axes(psi: float):
    return np.array([math.cos(psi), math.sin(psi), 0.0]), np.array([-math.sin(psi), math.cos(psi), 0.0])


def _window(a, t0: float, span: float = 2.0):
    m = (a["t"] >= t0) & (a["t"] < t0 + span)
    return m


def _common(res, cmd_times):
    a = res.arrays
    out = {"diverged_at_s": res.diverged_at_s, "max_err_m": float(a["pos_err"].max()),
           "sat_frac": float(a["saturated_any"].mean()), "wall_s": round(res.wall_s, 2)}
    for i, tc in enumerate(cmd_times):
        m = _window(a, tc)
        out[f"sat_frac_2s_after_cmd{i + 1}"] = float(a["saturated_any"][m].mean()) if m.any() else None
        out[f"max_err_2s_after_cmd{i + 1}_m"] = float(a["pos_err"][m].max()) if m.any() else None
    return out


def _arrival(a, target, t_ref_arrive: float) -> tuple[float, float]:
    """The vehicle's closest approach to ``target`` within 10 s of the reference's arrival (not a later lap):
    (distance m, time s)."""
    win = (a["t"] >= t_ref_arrive - 10.0) & (a["t"] <= t_ref_arrive + 10.0)
    d = np.where(win, np.linalg.norm(a["eta1"] - target, axis=1), np.inf)
    k = int(d.argmin())
    return float(d[k]), float(a["t"][k])


def run_goto(scenario: str, duration_s: float = 140.0) -> dict:
    veh = load_vehicle(load_scenario(scenario).vehicle)
    g = Guidance(veh.guidance)
    st: dict = {}

    def hook(t, x, pipe):
        if "a" not in st and t >= 2.0:
            f, _ = _axes(_travel(g, t))
            st["a"] = x[0:3] + 20.0 * f
            st["t1"] = t
            g.goto(t, st["a"])
        elif "a" in st and "b" not in st and np.linalg.norm(x[0:3] - st["a"]) <= 10.0:
            d = st["a"] - x[0:3]
            psi = math.atan2(d[1], d[0]) + math.radians(75.0)
            st["b"] = x[0:3] + 10.0 * _axes(psi)[0]
            st["t2"] = t
            st["plan_b"] = None
            g.goto(t, st["b"])
            st["t_ref_arrive"] = g._ref.t_arrive_s

    res = simulate(scenario, actuators="thrusters", guidance=g, hook=hook, duration_s=duration_s)
    a = res.arrays
    out = _common(res, [st["t1"], st["t2"]])
    err, t_arr = _arrival(a, st["b"], st["t_ref_arrive"] or st["t2"])
    out.update(t_switch_s=st["t2"], arrival_err_m=err, arrival_after_switch_s=t_arr - st["t2"],
               ref_arrival_after_switch_s=(st["t_ref_arrive"] - st["t2"]) if st["t_ref_arrive"] else None,
               within_acceptance=bool(err <= veh.guidance.acceptance_m))
    return out


def run_behind(scenario: str, duration_s: float = 100.0) -> dict:
    veh = load_vehicle(load_scenario(scenario).vehicle)
    g = Guidance(veh.guidance)
    st: dict = {}

    def hook(t, x, pipe):
        if "a" not in st and t >= 2.0:
            f, _ = _axes(_travel(g, t))
            st["a"] = x[0:3] - 10.0 * f
            st["t1"] = t
            g.goto(t, st["a"])
            st["t_ref_arrive"] = g._ref.t_arrive_s

    res = simulate(scenario, actuators="thrusters", guidance=g, hook=hook, duration_s=duration_s)
    a = res.arrays
    out = _common(res, [st["t1"]])
    err, t_arr = _arrival(a, st["a"], st["t_ref_arrive"] or st["t1"])
    turn = (a["t"] >= st["t1"]) & (a["t"] <= st["t1"] + 30.0)
    out.update(max_err_first_30s_m=float(a["pos_err"][turn].max()), arrival_err_m=err,
               arrival_after_cmd_s=t_arr - st["t1"],
               ref_arrival_after_cmd_s=(st["t_ref_arrive"] - st["t1"]) if st["t_ref_arrive"] else None)
    return out


def mission_legs(p0, psi0: float):
    """The four-waypoint mission relative to the start ``p0`` (NED) and heading ``psi0``."""
    f, r = _axes(psi0)
    dn = np.array([0.0, 0.0, 2.0])
    pts = [p0 + 12.0 * f, p0 + 12.0 * f + 10.0 * r, p0 + 14.0 * f + 3.0 * r + dn, p0.copy()]
    return [Waypoint(1, tuple(pts[0])), Waypoint(2, tuple(pts[1]), hold_s=10.0),
            Waypoint(3, tuple(pts[2])), Waypoint(4, tuple(pts[3]))]


def run_mission(scenario: str, duration_s: float = 260.0) -> dict:
    veh = load_vehicle(load_scenario(scenario).vehicle)
    g = Guidance(veh.guidance)
    st: dict = {"events": []}

    def hook(t, x, pipe):
        for ev in pipe.guidance_events:
            st["events"].append((round(t, 2),) + tuple(ev))
        pipe.guidance_events.clear()
        if "legs" not in st and t >= 2.0:
            st["legs"] = mission_legs(x[0:3].copy(), _travel(g, t))
            for ev in g.start_mission(t, st["legs"]):
                st["events"].append((round(t, 2),) + tuple(ev))

    res = simulate(scenario, actuators="thrusters", guidance=g, hook=hook, duration_s=duration_s)
    a = res.arrays
    out = _common(res, [])
    legs = []
    t_cur = {e[2]: e[0] for e in st["events"] if e[1] == "current"}
    t_reach = {e[2]: e[0] for e in st["events"] if e[1] == "reached"}
    for leg in st["legs"]:
        s = leg.seq
        m = (a["t"] >= t_cur.get(s, math.inf)) & (a["t"] <= t_reach.get(s, a["t"][-1]) + 5.0)
        d = np.linalg.norm(a["eta1"][m] - np.asarray(leg.pos_ned_m), axis=1) if m.any() else np.array([math.nan])
        legs.append({"seq": s, "leg_s": (t_reach[s] - t_cur[s]) if s in t_reach and s in t_cur else None,
                     "closest_m": float(d.min()), "reached": s in t_reach})
    out.update(legs=legs, all_reached=all(x["reached"] for x in legs),
               done=any(e[1] == "done" for e in st["events"]), events=st["events"])
    return out


def run_hold(scenario: str, duration_s: float = 80.0, push_at_s: float = 20.0, surge_mps: float = 0.3,
             sway_mps: float = 0.0) -> dict:
    veh = load_vehicle(load_scenario(scenario).vehicle)
    g = Guidance(veh.guidance)
    st: dict = {}

    def hook(t, x, pipe):
        if "p0" not in st:
            st["p0"] = x[0:3].copy()
        if "push" not in st and t >= push_at_s:
            x[7] += surge_mps
            x[8] += sway_mps
            st["push"] = t

    res = simulate(scenario, actuators="thrusters", guidance=g, hook=hook, duration_s=duration_s)
    a = res.arrays
    out = _common(res, [st["push"]])
    after = a["t"] >= st["push"]
    late = a["t"] >= st["push"] + 20.0
    out.update(max_err_after_push_m=float(a["pos_err"][after].max()),
               max_err_20s_after_push_m=float(a["pos_err"][late].max()),
               max_dist_from_engage_m=float(np.linalg.norm(a["eta1"][after] - st["p0"], axis=1).max()),
               max_err_before_push_m=float(a["pos_err"][~after].max()))
    return out


def run_hold_sway(scenario: str) -> dict:
    """HOLD after a sideways push (0.1 m/s of sway, the axis the vehicle cannot push back on directly)."""
    return run_hold(scenario, surge_mps=0.0, sway_mps=0.1)


RUNS = {"goto": run_goto, "behind": run_behind, "mission": run_mission, "hold": run_hold, "hold-sway": run_hold_sway}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--only", default=",".join(RUNS))
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    args = ap.parse_args(argv)
    results: dict = {}
    t0 = time.perf_counter()
    for sc in args.scenarios.split(","):
        for name in args.only.split(","):
            results[f"{sc}/{name}"] = RUNS[name](sc)
    if args.json:
        print(json.dumps(results, indent=1, default=str))
        return 0
    for key, r in results.items():
        print(f"== {key}")
        for k, v in r.items():
            if k == "events":
                continue
            if k == "legs":
                for leg in v:
                    print(f"   leg seq {leg['seq']}: {leg['leg_s']} s to reached, closest {leg['closest_m']:.3f} m, "
                          f"reached {leg['reached']}")
                continue
            print(f"   {k:32s} {v:.4g}" if isinstance(v, float) else f"   {k:32s} {v}")
    print(f"(wall {time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
