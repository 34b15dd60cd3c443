"""``autopilot demo``: the HIL plant as a child process, the autopilot against it over UDP loopback.

The autopilot's socket is bound first (``udpin:127.0.0.1:0``, an ephemeral
port), then ``python -m hil_plant --url udpout:127.0.0.1:<port>`` is started in
its own process group; nothing is ever bound beyond 127.0.0.1. The loop runs in
this process (lockstep by default, ``realtime`` on request) until the duration
is reached, the run diverges, the plant exits, or :meth:`Demo.request_stop`
(SIGINT/SIGTERM). The plant is always ended in ``finally``: SIGTERM to its
group, SIGKILL after a timeout.

Run directory (default ``runs/<UTC timestamp>-<scenario>-<controller>/``), written
by :class:`autopilot.logs.recorder.RunRecorder` (layout in :mod:`autopilot.logs`):
``mavlink.tlog`` (every message in and out), ``autopilot.npz`` (per-cycle log,
:mod:`autopilot.logs.cycle_log`), ``config.json`` (the effective settings, seeds and
the plant's command line) with ``scenario.toml`` and ``vehicle.toml``,
``summary.json`` (the summary printed by ``--json``), and the plant's
``truth.npz`` (:mod:`hil_plant.truth_log`) and ``plant.log`` (its stderr).
``log_rate`` (``--log-rate``) says which cycles get a row in the autopilot's cycle
log and frames in the plant's truth log (:class:`autopilot.logs.cycle_log.LogRate`:
every one of the first 20 s, then 2 a second by default; ``full``: every one).

With ``--output can`` also ``can.blf`` (every CAN frame in and out) and, when the
demo starts its own loopback hub (no ``--can``), ``can_hub.log``; the JSON then has
``can: {frames_tx, frames_rx, esc_status_rx, errors, …, plant: {…}}``.
``autopilot replay RUN_DIR`` re-runs it.

The summary (:func:`autopilot.report.summarize`) says how the run flew: the autopilot's UB and RMSE
of ‖e1‖, ‖e2‖, ‖e3‖, time ACTIVE, FAILSAFEs, the saturated fraction, the true position error from
the plant's truth log, and the verdict ``path`` (on the path, left it, diverged; also when the plant
exits with its "state diverged" status, which the demo reads from the plant's exit status and log).
It comes from the whole per-cycle log and truth log when both hold every cycle (a run shorter
than the head of the logs and the autopilot's ring of rows); otherwise from the recorder's
running statistics of every cycle (:class:`autopilot.logs.cycle_stats.CycleStats`), every
cycle's times and the truth log's per-frame position errors, with the same definitions
(:func:`_long_run_summary`; on a run where both apply they agree bit for bit,
``tests/test_log_size.py``).
"""
from __future__ import annotations

import dataclasses
import datetime as _dt
import os
import signal
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from auv.config import load_scenario, load_vehicle
from autopilot.io.mavlink_link import MavlinkLink
from autopilot.logs.recorder import RunRecorder, run_config
from autopilot.loop.clock import StampingClock
from autopilot.loop.runner import Runner
from autopilot.loop.settings import RunnerConfig
from autopilot.loop.thrust import initial_thrust_of
from autopilot.loop.timing import initial_timing
from autopilot.pipeline import ControlPipeline
from autopilot.logs.cycle_log import load_times
from autopilot.report import DIVERGE_POS_ERR_M, finish_summary, law_floor_m, run_summary, summarize
from autopilot.routes.registry import demo_plan

__all__ = ["DemoOptions", "Demo", "DemoError", "default_run_dir"]

PROJECT_ROOT = Path(__file__).resolve().parents[1]


class DemoError(RuntimeError):
    """The demo could not run (the plant failed to start, wrote no log, …)."""


@dataclass
class DemoOptions:
    scenario: str = "paper-helix"
    controller: str = "mlnn"
    vehicle: str | None = None
    duration_s: float = 120.0
    realtime: bool = False
    rate_hz: float | None = None
    run_dir: str | None = None
    plant_args: tuple = ()
    output: str = "hil"  # output route (autopilot.routes); the plant runs its personality
    can: str | None = None  # --output can: CAN channel (None: a loopback hub started for the demo)
    delay_compensation_s: float | str | None = "scenario"  # "scenario", None (auto: measured) or seconds
    gain_schedule: str | None = None  # "auto" / "off"; None: the scenario's
    engine: str = "reference"  # the pipeline's (autopilot.pipeline.ENGINES)
    frame_timeout_s: float = 2.0
    terminate_timeout_s: float = 3.0
    log_rate: object = None  # cycle and truth log rows after the head: None/"default", "full", rows a second, a LogRate
    mission: str | None = None  # a WPL mission file flown (AUTO from the engage) instead of the scenario's path
    home: str | None = None  # LAT,LON[,ALT] for a mission's global-frame items


def default_run_dir(scenario: str, controller: str, root: str | Path = "runs") -> Path:
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%S.%fZ")
    return Path(root) / f"{stamp}-{Path(scenario).stem}-{controller}"


class Demo:
    """One demo run. ``console(text)`` gets status lines; ``progress(t, duration)`` gets progress."""

    def __init__(self, opts: DemoOptions, console: Callable[[str], None] | None = None,
                 progress: Callable[[float, float], None] | None = None):
        self.opts = opts
        self.console = console or (lambda s: None)
        self.progress = progress
        self.runner: Runner | None = None
        self.recorder: RunRecorder | None = None
        self.plant: subprocess.Popen | None = None
        self.hub = None  # auv.wire.can_hub.HubProcess of --output can
        self._stop = False

    def request_stop(self) -> None:
        self._stop = True
        if self.runner is not None:
            self.runner.request_stop()

    def run(self) -> dict:
        o = self.opts
        sc = load_scenario(o.scenario)
        if o.delay_compensation_s != "scenario":
            sc = sc.with_delay_compensation(o.delay_compensation_s)
        if o.gain_schedule is not None:
            sc = dataclasses.replace(sc, gain_schedule=o.gain_schedule)
        veh = load_vehicle(o.vehicle or sc.vehicle)
        plan = demo_plan(o.output, veh)  # the plant's personality for the route (every route has lockstep)
        o.realtime = o.realtime or plan.realtime
        rate = float(o.rate_hz or sc.rate_hz)
        run_dir = Path(o.run_dir) if o.run_dir else default_run_dir(o.scenario, o.controller)
        if o.mission and o.log_rate is None:  # the true error to the mission's reference: every cycle and frame
            o.log_rate = "full"
        recorder = RunRecorder(run_dir, lockstep=not o.realtime, clock=StampingClock(), log_rate=o.log_rate)
        self.recorder = recorder
        pipe_args = {"controller": o.controller, "dt": 1.0 / rate, "actuators": "thrusters", "thrust_scale": 1.0,
                     "lag_compensation": sc.lag_compensation, "anti_windup": "compensate",
                     "delay_compensation_s": None if sc.delay_compensation_auto else sc.delay_compensation_s,
                     "gain_schedule": sc.gain_schedule, "engine": o.engine}
        cfg = RunnerConfig(rate_hz=rate, lockstep=not o.realtime, duration_s=o.duration_s,
                           diverge_limit_m=DIVERGE_POS_ERR_M, stop_on_fault=True, exit_on_peer_loss=True,
                           frame_timeout_s=o.frame_timeout_s, arm=plan.route.arms)
        pipe = ControlPipeline(veh, sc, pipe_args["controller"], pipe_args["dt"], actuators=pipe_args["actuators"],
                               check_gains=True, engine=o.engine, **initial_timing(cfg, sc))
        link = MavlinkLink("udpin:127.0.0.1:0", peer_system=1)
        port = link.local_address[1]
        plant_duration = o.duration_s if not o.realtime else o.duration_s + 2.0
        cmd = [sys.executable, "-m", "hil_plant", "--scenario", sc.source, "--vehicle", veh.source,
               "--url", f"udpout:127.0.0.1:{port}", "--mode", "realtime" if o.realtime else "lockstep",
               "--duration", repr(plant_duration), "--rate", repr(rate), "--run-dir", str(run_dir),
               "--on-peer-loss", "exit", "--peer-timeout", "5", "--exit-with-parent", *plan.plant_args, *o.plant_args]
        init = initial_thrust_of(sc, veh)
        can_channel = None
        if plan.route.name == "can":
            try:
                can_channel = self._open_can(plan.route, veh, run_dir, recorder)
            except DemoError:
                link.close()
                raise
            cmd += ["--can", can_channel]
        recorder.write_config(run_config(
            "demo", options=asdict(o), scenario=sc, vehicle=veh, pipeline=pipe_args, runner_config=cfg,
            initial_thrust_N=init, route={"output": o.output, "can": can_channel}, link={"url": "udpin:127.0.0.1:0", "system_id": 255,
                                                                     "component_id": 191},
            extra={"demo": asdict(o), "plant_command": cmd, "scenario_source": sc.source,
                   "vehicle_source": veh.source}), sc.source, veh.source)
        gcs = self._mission_component(o, veh, pipe, run_dir) if o.mission else None
        self.runner = Runner(recorder.wrap(link), pipe, veh, cfg, console=self.console, initial_thrust_N=init,
                             route=plan.route, gcs=gcs, **recorder.runner_clocks())
        recorder.attach(self.runner)
        if self._stop:
            self.runner.request_stop()
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (str(PROJECT_ROOT), env.get("PYTHONPATH")) if p)
        env["HIL_TRUTH_LOG_RATE"] = recorder.log_rate.plant_text()  # the plant's truth log (hil_plant.server)
        wall0 = time.perf_counter()
        try:
            with open(run_dir / "plant.log", "w") as plant_log:
                self.plant = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=plant_log, stderr=plant_log,
                                              env=env, start_new_session=True)
            self.console(f"plant pid {self.plant.pid} ({'realtime' if o.realtime else 'lockstep'}), "
                         f"autopilot on udpin:127.0.0.1:{port}")
            prog = None if self.progress is None else (lambda t: self.progress(t or 0.0, o.duration_s))
            self.runner.run(progress=prog, stop_when=lambda: self.plant.poll() is not None)
            wall = time.perf_counter() - wall0
            finished = not self._stop and self.runner.diverged_at_s is None
            plant_rc = self._end_plant(wait_first=finished and not o.realtime)  # lockstep: it ends by itself
        finally:
            self._end_plant(wait_first=False)
            self.runner.shutdown()  # idempotent: closes the route's transport also if the loop never ran
            link.close()
            if self.hub is not None:
                self.hub.stop()
            recorder.close_streams()
        return self._finish(run_dir, sc, rate, wall, plant_rc)

    def _mission_component(self, o: DemoOptions, veh, pipe, run_dir: Path):
        """``--mission``: our ground-station component with the mission loaded, AUTO from the engage (the file is
        copied into the run directory first, and the options name the copy, so that replay flies the same)."""
        import shutil

        from autopilot.gcs.build import GcsSetupError, build_component

        src = Path(o.mission)
        if not src.is_file():
            raise DemoError(f"--mission {src}: no such file")
        dst = run_dir / "mission.waypoints"
        if src.resolve() != dst.resolve():
            shutil.copyfile(src, dst)
        o.mission = str(dst)
        try:
            comp = build_component({"mission": o.mission, "home": o.home, "auto": True}, veh, pipe, None, None,
                                   (255, 191), run_dir=run_dir)
        except GcsSetupError as exc:
            raise DemoError(str(exc)) from None
        self.console(f"mission {src}: {len(comp.missions.items)} items, {len(comp.missions.legs)} legs; "
                     "AUTO from the engage, then HOLD at its last point")
        return comp

    def _open_can(self, route, veh, run_dir: Path, recorder) -> str:
        """``--output can``: the bus (a loopback hub unless ``--can`` names one), our adapter on it, its log."""
        from auv.wire.can_hub import HubProcess
        from autopilot.routes.options import open_can_output

        channel = self.opts.can
        if channel is None:
            with open(run_dir / "can_hub.log", "w") as hub_log:
                self.hub = HubProcess(stderr=hub_log)
            channel = self.hub.channel
            self.console(f"CAN hub pid {self.hub.proc.pid} on {channel}")
        try:
            open_can_output(route, veh, channel)
        except ValueError as exc:
            if self.hub is not None:
                self.hub.stop()
            raise DemoError(str(exc)) from None
        route.log_frames(recorder.can_log)
        return channel

    def _end_plant(self, wait_first: bool) -> int | None:
        """End the plant (SIGTERM to its group, SIGKILL after the timeout); its exit status."""
        p = self.plant
        if p is None:
            return None
        if p.poll() is None and wait_first:
            try:
                p.wait(timeout=self.opts.terminate_timeout_s)
            except subprocess.TimeoutExpired:
                pass
        if p.poll() is None:
            _signal_group(p.pid, signal.SIGTERM)
            try:
                p.wait(timeout=self.opts.terminate_timeout_s)
            except subprocess.TimeoutExpired:
                _signal_group(p.pid, signal.SIGKILL)
                p.wait()
        return p.returncode

    def _finish(self, run_dir: Path, sc, rate: float, wall: float, plant_rc: int | None) -> dict:
        from hil_plant.truth_log import ROWS_NAME, load_truth

        r = self.runner
        meta = {"scenario": sc.name, "controller": self.opts.controller, "rate_hz": rate,
                "runner": r.summary(), "plant_returncode": plant_rc}
        if not ((run_dir / "truth.npz").exists() or (run_dir / ROWS_NAME).exists()):
            self.recorder.finish(meta, None)
            raise DemoError(f"the plant wrote no truth log (exit status {plant_rc}; see {run_dir / 'plant.log'})")
        truth, truth_meta = load_truth(run_dir)  # truth.npz, or the journals of a plant that was killed
        if self.opts.mission:
            from autopilot.logs.cycle_log import load_cycles

            truth = _mission_truth(truth, r.log.arrays() if r.log.complete else load_cycles(run_dir)[0])
        rs = r.summary()
        kw = dict(scenario=sc.name, controller=self.opts.controller, rate_hz=rate, duration_s=self.opts.duration_s,
                  wall_s=wall, weights_within_bounds=r.pipeline.law.weights_within_bounds(), loop=rs["loop"],
                  messages_in=rs["messages_in"], messages_out=rs["messages_out"], diverged_at_s=r.diverged_at_s,
                  run_dir=str(run_dir), floor_m=law_floor_m(r.pipeline.law),
                  plant_diverged=_plant_divergence(plant_rc, run_dir / "plant.log"))
        if r.log.complete and truth_meta.get("complete", True):
            s = summarize(r.log.arrays(), truth, **kw)  # every cycle and frame at hand
        else:
            s = _long_run_summary(self.recorder.stats.figures(), load_times(run_dir), truth, truth_meta, **kw)
        s["mode"] = "realtime" if self.opts.realtime else "lockstep"
        s["plant_returncode"] = plant_rc
        s["counters"] = rs["counters"]
        s["timing"] = rs["timing"]  # the loop delay measured, the predictor's horizon, the gain schedule
        if "can" in rs:  # --output can: our adapter's counters, and the plant ESCs' (hil_plant.link.can_bus)
            plant_counters = (truth_meta or {}).get("counters", {})
            s["can"] = {**rs["can"], "plant": {k: v for k, v in plant_counters.items()
                                              if k.startswith(("can_", "esc_"))}}
        self.recorder.finish(meta, s)
        return s


def _mission_truth(truth: dict, cycles: dict) -> dict:
    """The true error of a mission demo: the plant's true position against the reference the autopilot flew
    (the plant's own ``eta_d`` is the scenario's path), at the frames the plant logged, the reference
    interpolated at their times from the cycles that stepped (lockstep: the same instants)."""
    x, t = truth.get("x"), truth.get("t")
    if x is None or t is None or len(t) == 0:
        return truth
    st = cycles["stepped"].ravel() == 1
    tr, ed = cycles["t_ref"].ravel()[st], cycles["eta_d"][st]
    if tr.size < 2:
        return truth
    keep = (t >= tr[0]) & (t <= tr[-1])
    ref = np.stack([np.interp(t[keep], tr, ed[:, i]) for i in range(3)], axis=1)
    out = dict(truth)
    out["all_t"], out["all_pos_err_m"] = t[keep], np.linalg.norm(x[keep, 0:3] - ref, axis=1)
    return out


def _long_run_summary(fig: dict, times: dict, truth: dict, truth_meta: dict, *, scenario: str, controller: str,
                      rate_hz: float, duration_s: float, wall_s: float, weights_within_bounds: bool, loop: dict,
                      messages_in: int, messages_out: int, diverged_at_s: float | None = None,
                      run_dir: str | None = None, floor_m: float | None = None,
                      plant_diverged: str | None = None) -> dict:
    """:func:`autopilot.report.summarize`'s summary of a run whose logs do not hold every row: the same keys, the
    same definitions, built from what covers every cycle and frame.

    ``fig``: the recorder's running statistics (:meth:`autopilot.logs.cycle_stats.CycleStats.figures`): UB, RMSE,
    max |T|, max |τ| and the saturated fraction over every cycle in which the law ran; ``times``: every cycle's
    ``all_*`` (:func:`autopilot.logs.cycle_log.load_times`) for :func:`autopilot.report.flight_figures`;
    ``truth``: every frame's time and true position error (``all_t``, ``all_pos_err_m``) and, in its ``meta``,
    max |thrust| over every frame. Step for step as ``summarize`` (keep the two in step:
    ``tests/test_log_size.py`` compares them on a run where both apply).
    """
    t_all, pe_all = truth["all_t"], truth["all_pos_err_m"]
    pe, t_truth = np.zeros(0), np.zeros(0)
    if fig["cycles_stepped"]:
        keep = t_all <= fig["t_last_stepped_s"] + 0.5 / rate_hz
        t_truth, pe = t_all[keep], pe_all[keep]
        bad = np.nonzero(~(pe < DIVERGE_POS_ERR_M))[0]
        if bad.size and diverged_at_s is None:
            diverged_at_s = float(t_truth[bad[0]])
    if plant_diverged is not None and diverged_at_s is None and t_all.size:
        diverged_at_s = float(t_all[-1])
    out = run_summary(scenario=scenario, controller=controller, rate_hz=rate_hz, duration_s=duration_s,
                      wall_s=wall_s, weights_within_bounds=weights_within_bounds, actuators="thrusters",
                      e_norms=np.zeros((0, 3)), wrench=np.zeros((0, 5)), t_s=t_truth, pos_err_m=pe,
                      diverged_at_s=diverged_at_s)
    for k in ("ub", "rmse", "max_abs_T_N", "max_abs_tau_Nm"):  # over every cycle the law ran
        out[k] = fig[k]
    if fig["cycles_stepped"]:
        out["thruster_saturation_fraction"] = fig["thruster_saturation_fraction"]
    if truth_meta.get("max_abs_thrust_N") is not None and truth_meta.get("frames", 0):
        out["max_abs_thrust_N"] = [float(v) for v in truth_meta["max_abs_thrust_N"]]
    elif truth["thrust_N"].shape[0]:  # a killed plant's journals: over the rows it logged
        out["max_abs_thrust_N"] = [float(v) for v in np.abs(truth["thrust_N"]).max(axis=0)]
    return finish_summary(out, times, pe, rate_hz=rate_hz, loop=loop, messages_in=messages_in,
                          messages_out=messages_out, run_dir=run_dir, floor_m=floor_m, plant_diverged=plant_diverged)


def _plant_divergence(plant_rc: int | None, plant_log: Path) -> str | None:
    """None, or (the plant exited with its "state diverged" status) the plant's own words from its log."""
    from hil_plant.server import EXIT_DIVERGED

    if plant_rc != EXIT_DIVERGED:
        return None
    try:
        said = [ln.strip() for ln in plant_log.read_text(errors="replace").splitlines() if "diverged" in ln]
    except OSError:
        said = []
    words = said[-1].removeprefix("hil-plant:").strip() if said else None
    return f"hil-plant exited with status {plant_rc}" + (f': "{words}"' if words else "")


def _signal_group(pid: int, sig: int) -> None:
    try:
        os.killpg(pid, sig)  # the plant leads its own session (start_new_session=True)
    except ProcessLookupError:
        pass
