#!/usr/bin/env python3
"""Flood benchmark: the loop's period, its rejections and the true error under 10,000 bad datagrams/s.

Three processes on 127.0.0.1, on the wall clock: ``hil-plant --mode realtime`` (``--scenario``, default
bluerov-helix), ``autopilot run``,
and between them a relay that is also the flooder (this file, ``--flooder``): it forwards the plant's datagrams to
the autopilot and back (as a companion computer's router would), and, from one second after the autopilot first
answers, sends ``--rate`` bad datagrams/s for ``--flood-s`` seconds, an even mix of:

* ``garbage``: random bytes, 1–280 long, a third starting with a MAVLink 2 marker (from another port; each one
  that the link's parser counts exactly once, as a bad frame, a truncated one or an unknown message);
* ``wrong_sysid``: valid MAVLink from system 2 (LOCAL_POSITION_NED 9 km away, armed HEARTBEAT) (another port);
* ``spoofed``: valid MAVLink claiming the vehicle's system id 1 (position 9 km away, zero gyros) (another port);
* ``nonfinite``: the vehicle's own id from the vehicle's address (the relay's port): NaN position, attitude, gyro.

The same run without the flood (the relay only) is the reference. Reported, for the cycles during the flood and
for the whole run: the longest interval between cycles (from the run's cycle log, ``t_clock_ns``), intervals
longer than two periods (a period skipped), overruns and skipped periods (the loop's own counters), jitter p99;
every rejection (the autopilot's counters and its link's), beside what the flooder sent; the true position error
(the plant's truth log: max over the flood window, and bench_realtime's max over the last half) with and without
the flood.

    python tools/bench_flood.py            # 10,000/s for 10 s, and the reference run (about 40 s)
    python tools/bench_flood.py --quick    # 10,000/s for 4 s, no reference run (about 12 s)
    python tools/bench_flood.py --json

Exit status 0 (whatever the runs did); 2 bad arguments.
"""
from __future__ import annotations

import argparse
import json
import os
import random
import select
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from _bench import ROOT, machine, machine_line  # first: this checkout on sys.path (tools/_bench.py)
from bench_realtime import _env, _free_port, _measures, _stop

PERIOD_NS = 10_000_000  # the loop period of the scenarios used (100 Hz)
CATEGORIES = ("garbage", "wrong_sysid", "spoofed", "nonfinite")
REJECTION_COUNTERS = ("foreign_system", "rejected_nonfinite", "rejected_out_of_range", "rejected_time_backwards",
                      "rejected_time_future", "rejected_dead_sensor", "ignored")
LINK_COUNTERS = ("bad_frames", "truncated", "unknown", "spoofed_dropped", "overload_dropped", "peer_changes")


# ---------------------------------------------------------------- the relay and flooder (its own process)


def _bad_datagrams(seed: int) -> dict[str, list[bytes]]:
    """Pre-packed datagrams of each category (packing is not what is measured)."""
    from auv.wire import mavlink as codec
    from auv.wire.mavlink import Parser, mavlink2

    rng = random.Random(seed)
    nan = float("nan")
    intruder, spoofer, vehicle = codec.new_codec(2, 1), codec.new_codec(1, 1), codec.new_codec(1, 1)
    out: dict[str, list[bytes]] = {c: [] for c in CATEGORIES}
    while len(out["garbage"]) < 200:  # random bytes that the link's parser counts exactly once (for the accounting)
        head = b"\xfd" if len(out["garbage"]) % 3 == 0 else b""
        g = head + bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 280)))
        p = Parser(datagram=True)
        if not p.feed(g) and sum(vars(p.stats).values()) == 1:
            out["garbage"].append(g)
    for i in range(200):
        ms = 1_000 * i
        out["wrong_sysid"].append(codec.pack(intruder, mavlink2.MAVLink_local_position_ned_message(
            ms, 9e3, 9e3, 9e3, 0, 0, 0) if i % 2 else codec.vehicle_heartbeat(True)))
        out["spoofed"].append(codec.pack(spoofer, mavlink2.MAVLink_local_position_ned_message(
            ms, 9e3, 0, 0, 0, 0, 0) if i % 2 else mavlink2.MAVLink_highres_imu_message(
            1000 * ms, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0b111000, 0)))
        kind = i % 3
        msg = (mavlink2.MAVLink_local_position_ned_message(ms, nan, 0, 0, 0, 0, 0) if kind == 0 else
               mavlink2.MAVLink_attitude_quaternion_message(ms, nan, 0, 0, 0, 0, 0, 0, [0, 0, 0, 0]) if kind == 1 else
               mavlink2.MAVLink_highres_imu_message(1000 * ms, 0, 0, 0, nan, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0b111000, 0))
        out["nonfinite"].append(codec.pack(vehicle, msg))
    return out


def flooder(relay_port: int, ap_port: int, rate: float, flood_s: float, counts_path: str, seed: int) -> int:
    """Relay plant ↔ autopilot through ``relay_port``; flood as described in the module docstring."""
    relay = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    relay.bind(("127.0.0.1", relay_port))
    relay.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
    relay.setblocking(False)
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    attacker.bind(("127.0.0.1", 0))
    ap = ("127.0.0.1", ap_port)
    bufs = _bad_datagrams(seed)
    sent = {c: 0 for c in CATEGORIES}
    plant_addr = None
    flood_t0 = flood_t1 = None
    n_due = 0
    saved = False

    def save():
        Path(counts_path).write_text(json.dumps({"sent": sent, "flood_start_ns": flood_t0, "flood_end_ns": flood_t1,
                                                 "rate": rate, "flood_s": flood_s}))

    try:
        while True:
            r, _, _ = select.select([relay], [], [], 0.001)
            if r:
                for _ in range(64):
                    try:
                        data, addr = relay.recvfrom(65535)
                    except BlockingIOError:
                        break
                    if addr == ap:
                        if plant_addr is not None:
                            relay.sendto(data, plant_addr)
                        if flood_t0 is None:  # the window (also without a flood: the reference's)
                            flood_t0 = time.monotonic_ns() + 1_000_000_000
                    else:
                        plant_addr = addr
                        try:
                            relay.sendto(data, ap)
                        except OSError:
                            pass
            now = time.monotonic_ns()
            if rate <= 0 and flood_t0 is not None and now >= flood_t0 + flood_s * 1e9 and not saved:
                flood_t1 = now
                save()
                saved = True
            if rate > 0 and flood_t0 is not None and now >= flood_t0 and not saved:
                due = min(int((now - flood_t0) * rate / 1e9), int(rate * flood_s))
                while n_due < due:
                    c = CATEGORIES[n_due % len(CATEGORIES)]
                    b = bufs[c][(n_due // len(CATEGORIES)) % len(bufs[c])]
                    try:
                        (relay if c == "nonfinite" else attacker).sendto(b, ap)
                        sent[c] += 1
                    except OSError:
                        pass
                    n_due += 1
                if n_due >= int(rate * flood_s):
                    flood_t1 = time.monotonic_ns()
                    save()
                    saved = True
    except KeyboardInterrupt:
        pass
    finally:
        if not saved:
            save()
        relay.close()
        attacker.close()
    return 0


# ---------------------------------------------------------------- one run


def run(flood: bool, rate: float, flood_s: float, workdir: Path, seed: int = 1, profile: str | None = None,
        scenario: str = "bluerov-helix", rt_priority: int | None = None) -> dict:
    """One run (with the flood, or the relay alone); ``profile``: write the autopilot's cProfile there;
    ``rt_priority``: the autopilot (``--rt-priority``), the plant and the relay (``chrt -f``) under SCHED_FIFO."""
    env = _env()
    ap_port, relay_port = _free_port(), _free_port()
    counts = workdir / "flood.json"
    duration = flood_s + 7.0  # vehicle time: the autopilot joins ~2 s in, the flood starts ~1 s later
    procs: list[subprocess.Popen] = []
    chrt = ["chrt", "-f", str(rt_priority)] if rt_priority else []
    rt = ["--rt-priority", str(rt_priority)] if rt_priority else []
    try:
        relay = subprocess.Popen([*chrt, sys.executable, __file__, "--flooder", str(relay_port), str(ap_port),
                                  repr(rate if flood else 0.0), repr(flood_s), str(counts), str(seed)],
                                 cwd=ROOT, env=env, stdin=subprocess.DEVNULL)
        procs.append(relay)
        time.sleep(0.3)
        plant = subprocess.Popen([*chrt, sys.executable, "-m", "hil_plant", "--scenario", scenario, "--mode", "realtime",
                                  "--url", f"udpout:127.0.0.1:{relay_port}", "--duration", repr(duration + 3.0),
                                  "--run-dir", str(workdir)], cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                                 stderr=open(workdir / "plant.log", "w"), stdin=subprocess.DEVNULL)
        procs.append(plant)
        prof = ["-m", "cProfile", "-o", profile] if profile else []
        ap = subprocess.Popen([sys.executable, *prof, "-m", "autopilot", "run", "--connect", f"udpin:127.0.0.1:{ap_port}",
                               "--scenario", scenario, "--duration", repr(duration), "--json", "--quiet", *rt,
                               "--log-dir", str(workdir / "ap")], cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                              stderr=open(workdir / "ap.log", "w"), stdin=subprocess.DEVNULL)
        procs.append(ap)
        out: dict = {"flood": flood}
        cpu = {"autopilot": ap.pid, "plant": plant.pid, "relay_flooder": relay.pid}
        last = {k: 0.0 for k in cpu}
        drops = 0
        t_start, deadline = time.monotonic(), time.monotonic() + duration + 60.0
        while ap.poll() is None and time.monotonic() < deadline:  # CPU time of each process, read while it runs
            for k, pid in cpu.items():
                last[k] = _cpu_s(pid) or last[k]
            drops = max(drops, _udp_drops(ap_port) or 0)
            time.sleep(0.2)
        wall = time.monotonic() - t_start
        if ap.poll() is None:
            out["stopped"] = True
            _stop(ap, 15.0)
        out["cpu_percent"] = {k: round(100.0 * v / wall, 1) for k, v in last.items()}
        out["kernel_drops"] = drops  # datagrams the autopilot's socket buffer overflowed with (/proc/net/udp)
        out["autopilot_returncode"] = ap.returncode
        _stop(plant)
        _stop(relay)
        try:
            summary = json.loads((workdir / "ap" / "summary.json").read_text())
        except (OSError, ValueError):
            return {**out, "error": f"autopilot exited {ap.returncode} without a summary"}
        fl = json.loads(counts.read_text()) if counts.exists() else {}
        truth = workdir / "truth.npz"
        out.update(_measures(summary, truth if truth.exists() else None, plant.returncode))
        out.update(_window(workdir, summary, fl))
        return out
    finally:
        for p in reversed(procs):
            _stop(p)


def _cpu_s(pid: int) -> float | None:
    """User + system CPU time (s) of a running process (Linux /proc; None elsewhere or once it has exited)."""
    try:
        f = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
    except OSError:
        return None
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def _udp_drops(port: int) -> int | None:
    """The ``drops`` of the UDP socket bound to 127.0.0.1:``port`` (Linux /proc/net/udp; None if not found)."""
    try:
        lines = Path("/proc/net/udp").read_text().splitlines()[1:]
    except OSError:
        return None
    want = f"0100007F:{port:04X}"
    for ln in lines:
        f = ln.split()
        if len(f) > 12 and f[1] == want:
            return int(f[12])
    return None


def _window(workdir: Path, summary: dict, fl: dict) -> dict:
    """Cycle intervals and true error during the flood (whole run when there was none), rejections, what was sent."""
    from autopilot.logs.cycle_log import load_times

    times = load_times(workdir / "ap")
    t_ns = times["t_clock_ns"].astype(np.int64)
    t0, t1 = fl.get("flood_start_ns"), fl.get("flood_end_ns")
    dt = np.diff(t_ns)
    out: dict = {"cycles": int(t_ns.size), "max_interval_ms_run": float(dt.max() / 1e6) if dt.size else None,
                 "intervals_over_2_periods_run": int(np.sum(dt > 2 * PERIOD_NS))}
    if dt.size:  # where the longest one was: seconds after the first cycle, relative to the flood, mode before it
        k = int(np.argmax(dt))
        out["max_interval_at"] = {"cycle": k, "s_after_first_cycle": round(float(t_ns[k] - t_ns[0]) / 1e9, 3),
                                  "s_after_flood_start": None if t0 is None else round(float(t_ns[k] - t0) / 1e9, 3),
                                  "mode": int(times["mode"][k])}
    if t0 is not None and t1 is not None:
        sel = (t_ns[1:] >= t0) & (t_ns[1:] <= t1)
        d = dt[sel]
        out.update(flood_window_s=(t1 - t0) / 1e9, cycles_in_flood=int(d.size),
                   expected_cycles_in_flood=int((t1 - t0) // PERIOD_NS),
                   max_interval_ms_flood=float(d.max() / 1e6) if d.size else None,
                   intervals_over_2_periods_flood=int(np.sum(d > 2 * PERIOD_NS)),
                   interval_p99_ms_flood=float(np.percentile(d, 99) / 1e6) if d.size else None)
        truth = workdir / "truth.npz"
        if truth.exists():
            tr = np.load(truth)
            w = (tr["sent_ns"] >= t0) & (tr["sent_ns"] <= t1)
            if w.any():
                pe = np.linalg.norm(tr["x"][w, 0:3] - tr["eta_d"][w], axis=1)
                out["true_err_max_in_flood_m"] = float(np.max(pe))
    c = summary.get("counters", {})
    link = summary.get("link", {})
    loop = summary.get("loop", {})
    out["rejections"] = {**{k: int(c.get(k, 0)) for k in REJECTION_COUNTERS},
                         **{k: int(link.get(k, 0)) for k in LINK_COUNTERS}}
    out["sent"] = fl.get("sent", {})
    rj = out["rejections"]
    attacker = sum(v for k, v in out["sent"].items() if k != "nonfinite")
    out["accounted"] = {  # every bad datagram in exactly one counter (each garbage one is counted once when parsed)
        "from_another_port_sent": attacker,
        "from_another_port_counted": sum(rj[k] for k in ("overload_dropped", "foreign_system", "spoofed_dropped",
                                                         "bad_frames", "truncated", "unknown")),
        "from_the_vehicle_port_sent": out["sent"].get("nonfinite", 0), "nonfinite_counted": rj["rejected_nonfinite"]}
    out["datagrams_in"] = link.get("datagrams_in")
    out["loop"] = {k: loop.get(k) for k in ("overruns", "skipped_periods", "jitter_p99_us", "jitter_max_us",
                                            "shifts")}
    out["failsafes"] = sum(1 for _, e in summary.get("events", []) if "FAILSAFE" in e)
    out["final_mode"] = summary.get("mode")
    return out


def _fmt(v, spec=".3g") -> str:
    return "-" if v is None else (format(v, spec) if isinstance(v, float) else str(v))


def report(res: dict) -> str:
    prio = f", SCHED_FIFO {res['rt_priority']}" if res.get("rt_priority") else ", normal priority"
    lines = [machine_line(res["machine"]) + prio, f"flood {res['rate']:g} datagrams/s for {res['flood_s']:g} s "
             f"({', '.join(CATEGORIES)} in equal parts); {res['scenario']} at 100 Hz"]
    for r in res["runs"]:
        name = "flood" if r["flood"] else "no flood (reference)"
        if "error" in r:
            lines.append(f"{name}: {r['error']}")
            continue
        lines.append(f"{name}: max cycle interval {_fmt(r.get('max_interval_ms_flood', r.get('max_interval_ms_run')))} "
                     f"ms in the flood window ({_fmt(r.get('max_interval_ms_run'))} ms over the run), intervals > 2 "
                     f"periods {r.get('intervals_over_2_periods_flood', r.get('intervals_over_2_periods_run'))}, "
                     f"overruns {r['loop']['overruns']}, skipped periods {r['loop']['skipped_periods']}, jitter p99 "
                     f"{_fmt(r['loop']['jitter_p99_us'], '.0f')} µs; cycles {r.get('cycles_in_flood', '-')} of "
                     f"{r.get('expected_cycles_in_flood', '-')} in the window; FAILSAFE {r['failsafes']}, "
                     f"final {r['final_mode']}")
        lines.append(f"  CPU % (of one core, over the run): {r.get('cpu_percent')}")
        lines.append(f"  true error: max in the {'flood ' if r['flood'] else ''}window {_fmt(r.get('true_err_max_in_flood_m'))} m, max over "
                     f"the last half {_fmt(r.get('true_err_last_half_m'))} m, diverged {r.get('diverged')}")
        if r["flood"]:
            lines.append(f"  sent {r['sent']}; received {r['datagrams_in']} datagrams")
            lines.append(f"  rejected {r['rejections']}")
            lines.append(f"  accounted {r['accounted']}; kernel drops {r.get('kernel_drops')}")
    return "\n".join(lines)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--flooder"]:
        a = argv[1:]
        return flooder(int(a[0]), int(a[1]), float(a[2]), float(a[3]), a[4], int(a[5]))
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rate", type=float, default=10_000.0, help="bad datagrams/s (default 10000)")
    ap.add_argument("--flood-s", type=float, default=10.0, help="how long (default 10 s)")
    ap.add_argument("--scenario", default="bluerov-helix", help="a 100 Hz scenario (default bluerov-helix: the "
                    "BlueROV-class vehicle, the one that flies well in real time; README, Real time)")
    ap.add_argument("--quick", action="store_true", help="4 s of flood, no reference run")
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    ap.add_argument("--no-reference", action="store_true", help="the flood run only")
    ap.add_argument("--rt-priority", type=int, metavar="N", help="the three processes under SCHED_FIFO priority N "
                    "(needs CAP_SYS_NICE and chrt): the loop's own cost, apart from the machine's other load")
    ap.add_argument("--profile", metavar="FILE", help="run the flooded autopilot under cProfile, stats to FILE")
    args = ap.parse_args(argv)
    if args.quick:
        args.flood_s = min(args.flood_s, 4.0)
    if args.rt_priority and shutil.which("chrt") is None:
        ap.error("--rt-priority needs chrt (util-linux)")
    res = {"machine": machine(), "rt_priority": args.rt_priority, "scenario": args.scenario, "rate": args.rate, "flood_s": args.flood_s, "runs": []}
    for flood in ((True,) if args.quick or args.no_reference else (True, False)):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.monotonic()
            r = run(flood, args.rate, args.flood_s, Path(tmp), profile=args.profile if flood else None,
                    scenario=args.scenario, rt_priority=args.rt_priority)
            r["wall_s"] = round(time.monotonic() - t0, 1)
        res["runs"].append(r)
    print(json.dumps(res, default=str) if args.json else report(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
