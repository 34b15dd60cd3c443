"""Building our ground-station component from a run's options (``autopilot run``, ``demo --mission``, replay).

One function, so that the live run and its replay make the same component from the same recorded options:
the guidance over the vehicle file's ``[guidance]`` limits, the mission server (with ``--mission FILE``
preloaded), the parameter table and server (with ``--params FILE`` loaded and applied before the first cycle),
the operator gate, the telemetry rates, the home (``--home LAT,LON[,ALT]``).
"""
from __future__ import annotations

from pathlib import Path

from autopilot.gcs.component import GroundStationComponent
from autopilot.gcs.telemetry import Telemetry
from autopilot.guidance.modes import Guidance
from autopilot.mission.convert import Home
from autopilot.mission.protocol import MissionServer

__all__ = ["build_component", "parse_home", "guidance_params", "GcsSetupError"]


class GcsSetupError(ValueError):
    """A mission or parameter file that cannot be used (the message names the file, the line and the fix)."""


def parse_home(text: str | None) -> Home | None:
    """``--home LAT,LON[,ALT]`` (degrees, metres above mean sea level) → :class:`Home`; None for None."""
    if text is None:
        return None
    try:
        vals = [float(v) for v in str(text).split(",")]
        if len(vals) not in (2, 3):
            raise ValueError
        return Home(*vals)
    except (ValueError, TypeError) as exc:
        raise GcsSetupError(f"--home {text!r}: expected LAT,LON or LAT,LON,ALT in degrees and metres "
                            f"(e.g. --home 47.3977,8.5456){': ' + str(exc) if str(exc) else ''}") from None


def guidance_params(guidance: Guidance):
    """The guidance's live parameters (:class:`autopilot.params.table.ExternalParam`): the cruise speed."""
    from autopilot.params.table import ExternalParam

    lim = guidance.limits

    def set_speed(v: float) -> None:
        guidance.set_speed(float(v))  # re-plans the current go-to or leg at the next period; raises if out of range

    return (ExternalParam("GUID_SPEED", "m/s", 0.01, float(lim.max_speed_mps),
                          "cruise speed of GUIDED and AUTO (DO_CHANGE_SPEED sets it too)",
                          guidance.speed_mps, set_speed),)


def _resolve(path: str, run_dir: Path | None) -> Path:
    """A file recorded by a run: as given, else by its name in the run directory (a moved run directory)."""
    p = Path(path)
    if not p.is_file() and run_dir is not None and (run_dir / p.name).is_file():
        return run_dir / p.name
    return p


def build_component(options, vehicle, pipeline, safety, operator, ours, *, via_gcs_link: bool = False,
                    run_dir: Path | None = None, version: str = "0", apply: bool = True) -> GroundStationComponent:
    """The component for a run (see the module docstring). ``options``: the run's namespace or dict (``mission``,
    ``params``, ``home``, ``auto``, ``command_sysid``); ``safety``: the :class:`~autopilot.safety.monitor.SafetyMonitor`
    (its config is what the FS_ parameters set); ``ours``: (system id, component id); ``apply``: a parameter file's
    values are applied to the pipeline and the safety config (False: only checked, nothing changed). Raises
    :class:`GcsSetupError` for a bad mission or parameter file."""
    get = options.get if isinstance(options, dict) else (lambda k, d=None: getattr(options, k, d))
    allowed = tuple(get("command_sysid", None) or (255,))
    home = parse_home(get("home", None))
    guidance = Guidance(vehicle.guidance)
    missions = MissionServer(ours[0], ours[1], home=home)
    mission = get("mission", None)
    if mission:
        from autopilot.mission.convert import MissionRefused
        from autopilot.mission.wpl import WplError, load_wpl

        path = _resolve(mission, run_dir)
        try:
            missions.load(load_wpl(path))
        except (WplError, OSError) as exc:
            raise GcsSetupError(f"--mission {path}: {exc}") from None
        except MissionRefused as exc:
            raise GcsSetupError(f"--mission {path}: {exc}") from None
    params = None
    if hasattr(pipeline.law, "cfg") and safety is not None:
        from autopilot.params.protocol import ParamServer
        from autopilot.params.store import store_for

        store = store_for(pipeline, safety.cfg, external=guidance_params(guidance))
        pfile = get("params", None)
        if pfile:
            from autopilot.params.files import ParamFileError, load_into
            from autopilot.params.store import context_of

            path = _resolve(pfile, run_dir)
            try:
                load_into(store, path, context_of(pipeline, engaged=False), component_id=ours[1])
            except ParamFileError as exc:
                raise GcsSetupError("\n".join(exc.errors)) from None
            if apply:
                store.apply(pipeline, safety, 0.0, ramp=False)  # before the first cycle: no ramp
        params = (store, ParamServer(store, ours[0], ours[1], allowed))
    tel = Telemetry(heartbeat_hz=1.0 if via_gcs_link else 0.0)  # the runner's heartbeat covers the vehicle link
    return GroundStationComponent(ours, allowed, pipeline, guidance, missions, params, operator, home, version,
                                  tel, auto_on_engage=bool(get("auto", False)),
                                  vehicle_system=get("vehicle_system_id", None))
