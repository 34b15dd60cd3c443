"""Safe defaults on a real vehicle (issue 13, hazards 1–3): the reference is anchored at engage time and
place, `run` refuses the paper vehicle, `--output hil` and an endless run on a vehicle that is not a
simulation, and the HIL plant's behaviour is unchanged."""
import math
import json
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from auv.config import load_scenario, load_vehicle
from auv.wire import mavlink as codec
from auv.wire.mavlink import mavlink2
from autopilot.io.mavlink_link import FakeLink
from autopilot.io.vehicle_hello import VehicleHello, wait_for_vehicle
from autopilot.loop.clock import SimulatedClock
from autopilot.loop.runner import Runner
from autopilot.loop.settings import RunnerConfig
from autopilot.loop.state import Mode
from autopilot.pipeline import ControlPipeline
from autopilot.preflight.real_vehicle import decide
from hil_plant.physics.build import build_plant
from hil_plant.physics.dynamics import rk4_step
from hil_plant.physics.sensors import measure
from tests.test_autopilot_bad_input import PERIOD_NS, SC, VEH, feed
from tests.procs import end_processes, free_udp_port as _free_port

ROOT = Path(__file__).resolve().parents[1]

ARDUSUB = VehicleHello(1, 1, mavlink2.MAV_TYPE_SUBMARINE, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                       mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 19)
PLANT = VehicleHello(1, 1, mavlink2.MAV_TYPE_SUBMARINE, mavlink2.MAV_AUTOPILOT_GENERIC,
                     mavlink2.MAV_MODE_FLAG_HIL_ENABLED, 0)


def opts(**kw):
    base = dict(vehicle=None, output=None, duration=None, reference=None, ref_origin=None, max_tracking_error=-1.0,  # not given
                vehicle_is_simulated=False, lockstep=False)
    base.update(kw)
    return SimpleNamespace(**base)


def test_the_plants_heartbeat_is_a_simulation():
    m = codec.vehicle_heartbeat(False)
    assert VehicleHello(1, 1, m.type, m.autopilot, m.base_mode, m.custom_mode).simulated
    assert not ARDUSUB.simulated


def test_a_real_vehicle_needs_vehicle_output_and_duration():
    d = decide(ARDUSUB, opts(), "paper")
    text = " | ".join(d.errors)
    assert len(d.errors) == 3 and "--vehicle is required" in text and "--output is required" in text
    assert "--duration S is required" in text and "'paper'" in text


def test_a_real_vehicle_refuses_hil_output_scenario_path_and_boot_time():
    d = decide(ARDUSUB, opts(vehicle="bluerov", output="hil", duration=60.0, reference="scenario",
                             ref_origin="vehicle", lockstep=True, max_tracking_error=None))
    text = " | ".join(d.errors)
    assert "--output hil" in text and "ignores HIL_ACTUATOR_CONTROLS" in text
    assert "--reference scenario on a real vehicle: refused" in text
    assert "--ref-origin vehicle on a real vehicle: refused" in text and "--lockstep" in text
    assert "--max-tracking-error off on a real vehicle: refused" in text


def test_a_real_vehicle_holds_where_it_engaged_on_the_wall_clock_with_a_tracking_bound():
    d = decide(ARDUSUB, opts(vehicle="bluerov", output="ardusub-lua", duration=float("inf")))
    assert not d.errors and not d.simulated
    assert (d.reference, d.ref_origin, d.duration_clock) == ("hold", "start", "wall")
    assert d.max_tracking_error_m == 2.0
    d = decide(ARDUSUB, opts(vehicle="bluerov", output="ardusub-lua", duration=60.0, reference="path-at-engage",
                             max_tracking_error=0.5))
    assert not d.errors and d.reference == "path-at-engage" and d.max_tracking_error_m == 0.5


def test_the_hil_plant_keeps_its_defaults_and_a_declared_simulation_gets_them():
    d = decide(PLANT, opts())
    assert not d.errors and (d.reference, d.ref_origin, d.duration_clock) == ("scenario", "vehicle", "reference")
    assert d.max_tracking_error_m is None  # off unless given, on a simulation
    assert decide(PLANT, opts(max_tracking_error=1.5)).max_tracking_error_m == 1.5
    d = decide(ARDUSUB, opts(vehicle_is_simulated=True))
    assert not d.errors and d.simulated and d.notes


def test_wait_for_vehicle_sends_our_heartbeat_and_returns_what_it_read():
    clock = SimulatedClock()
    link = FakeLink(clock=clock)
    link.inject_msg(codec.heartbeat(mavlink2.MAV_TYPE_GCS, 0), system=1, component=190)  # not the autopilot
    feed(link, 0.0)
    link.inject_msg(codec.vehicle_heartbeat(False))
    hello, read = wait_for_vehicle(link, 1, 1, timeout_s=5.0, now=lambda: clock.now_ns() / 1e9)
    assert hello is not None and hello.simulated and hello.component == 1
    assert [m.get_type() for m in read][-1] == "HEARTBEAT" and len(read) == 5
    assert link.sent_of("HEARTBEAT")
    hello, _ = wait_for_vehicle(FakeLink(clock=clock), 1, 1, timeout_s=1.0, now=lambda: clock.now_ns() / 1e9)
    assert hello is None


def test_the_reference_is_where_the_loop_engaged_not_the_helix_at_boot_time():
    """Hazard 1: ten minutes after boot the old default (the scenario's helix on the vehicle's clock) put
    the target 12 m above the origin. With the real-vehicle defaults the law's reference is the position
    found at engage and the reference time starts at 0."""
    clock = SimulatedClock(600 * 10**9)  # the vehicle booted 10 minutes ago; its messages say so
    link = FakeLink(clock=clock)
    old = ControlPipeline(VEH, SC, "pid", 0.01, actuators="thrusters")
    eta_boot = old.path(600.0)[0]
    pipe = ControlPipeline(VEH, SC, "pid", 0.01, actuators="thrusters", reference="station")
    runner = Runner(link, pipe, VEH, RunnerConfig(ref_origin="start", duration_clock="wall", duration_s=60.0),
                    clock=clock, watchdog=clock)
    for _ in range(20):
        feed(link, clock.now_ns() / 1e9)
        runner.cycle()
        clock.advance_ns(PERIOD_NS)
    assert runner.mode is Mode.ACTIVE
    here = runner.hold.best("position", clock.now_ns() / 1e9).sample.pos_ned_m
    eta_d = pipe.ref(runner.log.last("t_ref"))[0]
    assert np.linalg.norm(eta_d - here) < 0.3  # the vehicle moved ~0.2 m along its path since it engaged
    assert 0.0 <= runner.log.last("t_ref") < 0.2
    assert abs(eta_boot[2] - (-12.0)) < 1e-9 and np.linalg.norm(eta_d - eta_boot) < 0.3  # here = helix(600)
    assert np.linalg.norm(pipe.path(0.0)[0] - pipe.path(1e4)[0]) == 0.0  # it holds: it does not climb


def test_duration_is_wall_time_on_a_real_vehicle():
    """Hazard 10: `--duration 60` stopped after one cycle when counted on a clock 36 minutes since boot."""
    clock = SimulatedClock(36 * 60 * 10**9)
    link = FakeLink(clock=clock)
    pipe = ControlPipeline(VEH, SC, "pid", 0.01, actuators="thrusters", reference="hold")
    runner = Runner(link, pipe, VEH, RunnerConfig(ref_origin="start", duration_clock="wall", duration_s=2.0),
                    clock=clock, watchdog=clock)
    n = _cycles_until_done(runner, link, clock, 1000)
    assert 199 <= n <= 201


def _cycles_until_done(runner, link, clock, limit: int, feed_cycles: int | None = None) -> int:
    """Cycle a runner on a simulated clock, the vehicle sending for ``feed_cycles`` cycles (None: always), until
    it says it is done; the number of cycles."""
    n = 0
    while not runner._done(runner._vehicle_time(clock.now_ns() / 1e9)) and n < limit:
        if feed_cycles is None or n < feed_cycles:
            feed(link, clock.now_ns() / 1e9)
        runner.cycle()
        clock.advance_ns(PERIOD_NS)
        n += 1
    return n


def _hold_against_the_plant(reference, seconds=60.0):
    """``reference`` flown against the plant (bluerov-helix's vehicle, gains, Table 2 disturbances, noise,
    thrusters) from rest at a pose the law did not choose. (true distance to the engage point per period,
    saturated flags, yaw per period (rad, unwrapped), the pipeline)."""
    import dataclasses
    sc = load_scenario("bluerov-helix")
    sc = dataclasses.replace(sc, initial=dataclasses.replace(sc.initial, position_ned_m=(3.0, -2.0, 1.5), yaw_rad=0.5,
                                                             velocity="rest", thrusters="off"))
    veh = load_vehicle(sc.vehicle)
    dt = 1.0 / sc.rate_hz
    pipe = ControlPipeline(veh, sc, "mlnn", dt, actuators="thrusters", reference=reference)
    plant = build_plant(sc, veh, sc.rate_hz, thrusters=True)
    pp, bank, dist, noise, rng, x = plant.params, plant.bank, plant.dist, plant.noise, plant.rng, plant.x
    x0 = np.array(x[0:3])
    hdt = dt / sc.plant_substeps
    err, sat, yaw, path_err = [], [], [], []
    for k in range(round(seconds * sc.rate_hz)):
        t = k * dt
        m = measure(x, noise, rng)
        out = pipe.step(t, m.eta1, m.R, m.v1, m.v2)
        bank.set_thrust(out.thrust_N)
        sat.append(bool(out.saturated.any()))
        for j in range(sc.plant_substeps):
            x = rk4_step(x, bank.step(hdt), t + j * hdt, hdt, pp, dist)
        err.append(float(np.linalg.norm(x[0:3] - x0)))
        path_err.append(float(np.linalg.norm(x[0:3] - pipe.path(t + dt)[0])))
        q = x[3:7]
        yaw.append(math.atan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2)))
    return np.array(err), np.array(sat), np.unwrap(yaw), np.array(path_err), pipe


def test_hold_loiters_on_a_circle_through_the_engage_pose():
    """The default hold on a real vehicle: a 1 m circle at 0.2 m/s through the pose found at engage, tangent to
    the heading. Measured (60 s): within 2.011 m of the engage point (the circle's diameter and the floor),
    0.068 m from the circle over the last 30 s, saturated 1.1 % of the periods, 1.48 turns (the circle is
    1.91 turns in 60 s; the blend from rest takes the first seconds). Bounds: the diameter + 0.15 m;
    1.5 × the measured path error; 5 %; 1.2–2.0 turns."""
    err, sat, yaw, path_err, pipe = _hold_against_the_plant("hold")
    c = np.array(pipe.path.centre_ned_m)
    p0 = np.array(pipe.path(0.0)[0])
    assert abs(np.linalg.norm(p0[:2] - c[:2]) - 1.0) < 1e-9
    assert err.max() < 2.0 + 0.15, err.max()
    assert path_err[-3000:].max() < 1.5 * 0.068, path_err[-3000:].max()
    assert sat.mean() < 0.05
    turns = (yaw[-1] - yaw[0]) / (2 * math.pi)
    assert 1.2 < turns < 2.0  # it turns with the circle (to starboard), no faster


def test_station_keeps_the_point_but_spins():
    """``--reference station``: measured 0.086 m from the point over the last 30 s, saturated 0.65 %, but the
    vehicle spins in place (8.6 turns in 60 s): why it is not the default. Bounds: 1.5 × the error; the spin
    is more than 5 turns (the reason, asserted so that a law that stops it would show up here)."""
    err, sat, yaw, _, _ = _hold_against_the_plant("station")
    assert err[-3000:].max() < 1.5 * 0.086, err[-3000:].max()
    assert np.mean(sat) < 0.05
    assert abs(yaw[-1] - yaw[0]) / (2 * math.pi) > 5


@pytest.mark.realtime
def test_run_against_an_ardusub_heartbeat_refuses_the_unsafe_defaults(tmp_path):
    """The plant with its ArduSub personality (a HEARTBEAT as ArduSub's): `run` with no --vehicle,
    --output or --duration exits 2 naming all three, having commanded nothing."""
    port = _free_port()
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    plant = subprocess.Popen([sys.executable, "-m", "hil_plant", "--url", f"udpout:127.0.0.1:{port}", "--mode",
                              "realtime", "--personality", "ardusub", "--duration", "20", "--run-dir",
                              str(tmp_path / "plant"), "--exit-with-parent"], env=env, stdin=subprocess.DEVNULL,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        r = subprocess.run([sys.executable, "-m", "autopilot", "run", "--connect", f"udpin:127.0.0.1:{port}",
                            "--log-dir", str(tmp_path / "ap"), "--vehicle-timeout", "15"], env=env, cwd=ROOT,
                           capture_output=True, text=True, timeout=60)
    finally:
        end_processes(plant)
    assert r.returncode == 2, r.stderr
    for says in ("--vehicle is required", "--output is required", "--duration S is required", "nothing was commanded"):
        assert says in r.stderr, r.stderr
    # The run directory says why (it held only the tlog of the wait before): the stage, each reason, the vehicle.
    run_dir = tmp_path / "ap"  # --log-dir: the run directory itself
    refused = json.loads((run_dir / "refused.json").read_text())
    assert refused["stage"] == "defaults" and "SUBMARINE" in refused["vehicle"], refused
    assert [any(k in reason for reason in refused["reasons"]) for k in ("--vehicle", "--output", "--duration")] == [True] * 3
    assert str(run_dir) in r.stderr and not (run_dir / "summary.json").exists()


def test_depth_prefers_the_external_sensor_scaled_pressure2():
    """On a BlueROV2 SCALED_PRESSURE is the barometer inside the enclosure (about 1 atm: depth 0, which would
    trip the depth envelope at once); the Bar30 is ArduSub's second barometer, SCALED_PRESSURE2."""
    from autopilot.loop.settings import GROUPS
    inside = mavlink2.MAVLink_scaled_pressure_message(1000, 1013.25, 0.0, 2500)
    bar30 = mavlink2.MAVLink_scaled_pressure2_message(1000, 1013.25 + 1025 * 9.81 * 5.0 / 100.0, 0.0, 1200)
    d_in, d_out = codec.decode_sensor(inside), codec.decode_sensor(bar30)
    assert abs(d_in.depth_m) < 0.01 and abs(d_out.depth_m - 5.0) < 0.05
    runner = Runner(FakeLink(clock=SimulatedClock()), ControlPipeline(VEH, SC, "pid", 0.01), VEH, RunnerConfig(),
                    clock=SimulatedClock(), watchdog=SimulatedClock())
    runner.hold.put("SCALED_PRESSURE", d_in, 0.0)
    runner.hold.put("SCALED_PRESSURE2", d_out, 0.0)
    assert GROUPS["depth"][0] == "SCALED_PRESSURE2"
    assert abs(runner.hold.best("depth", 0.1).sample.depth_m - 5.0) < 0.05


def test_a_live_run_on_the_plants_clock_ends_when_that_clock_stops():
    """Seen by hand: the HIL plant diverged and stopped at 11.9 s of a `--duration 40` real-time run; the
    duration was counted on the plant's clock, which no longer ran, and the run sat in FAILSAFE for ten minutes
    until killed. Now it ends WALL_BACKSTOP_S (10 s) after the duration in wall time, and says so."""
    from autopilot.loop.runner import WALL_BACKSTOP_S

    clock = SimulatedClock(0)
    link = FakeLink(clock=clock)
    pipe = ControlPipeline(VEH, SC, "pid", 0.01, actuators="thrusters")
    runner = Runner(link, pipe, VEH, RunnerConfig(duration_s=5.0), clock=clock, watchdog=clock)
    assert runner.cfg.duration_clock == "reference" and not runner.cfg.lockstep
    n = _cycles_until_done(runner, link, clock, 10_000, feed_cycles=200)  # the plant sends for 2 s, then is gone
    assert runner.mode is Mode.FAILSAFE  # its inputs went stale: neutral
    assert n == pytest.approx((5.0 + WALL_BACKSTOP_S) * 100, abs=2)  # 1500 cycles, not 10 000
    assert any("ended on wall time" in text for _, text in runner.events)


def test_a_live_run_on_the_plants_clock_ends_on_that_clock_while_it_runs():
    clock = SimulatedClock(0)
    link = FakeLink(clock=clock)
    pipe = ControlPipeline(VEH, SC, "pid", 0.01, actuators="thrusters")
    runner = Runner(link, pipe, VEH, RunnerConfig(duration_s=2.0), clock=clock, watchdog=clock)
    n = _cycles_until_done(runner, link, clock, 1000)
    assert 198 <= n <= 201 and not any("wall time" in text for _, text in runner.events)
