"""Vehicle and scenario configuration: TOML files → validated, typed dataclasses.

Built-in files live beside this module (``vehicles/NAME.toml``,
``scenarios/NAME.toml``) and are found by name; any other file by path.
Every error is a :class:`ConfigError` naming the file, the field and the allowed
range. Shared by the autopilot and the HIL plant (no controller code here).
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from auv.config.validate import ConfigError, Table

HERE = Path(__file__).resolve().parent
VEHICLE_DIR = HERE / "vehicles"
SCENARIO_DIR = HERE / "scenarios"

__all__ = [
    "ConfigError", "Vehicle", "DepthEnvelope", "Scenario", "load_vehicle", "load_scenario",
    "builtin_vehicles", "builtin_scenarios", "resolve", "PASSIVE_DOFS", "MAX_DEPTH_LIMIT_M", "GuidanceLimits",
    "CURVE_KINDS",
]


def builtin_vehicles() -> list[str]:
    return sorted(p.stem for p in VEHICLE_DIR.glob("*.toml"))


def builtin_scenarios() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def resolve(name_or_path: str, kind: str) -> Path:
    """A built-in name (``paper``) or a path to a TOML file."""
    directory = VEHICLE_DIR if kind == "vehicle" else SCENARIO_DIR
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise ConfigError(f"{p}: no such {kind} file")
        return p
    cand = directory / f"{name_or_path}.toml"
    if cand.is_file():
        return cand
    known = builtin_vehicles() if kind == "vehicle" else builtin_scenarios()
    raise ConfigError(f"{name_or_path}: unknown {kind} (built-in: {', '.join(known)}; or give a path to a .toml file)")


def _read(path: Path) -> dict[str, Any]:
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror}") from None


# ---------------------------------------------------------------- vehicle


PASSIVE_DOFS = ("roll", "pitch")
"""What ``[vehicle] passive_dofs`` may name: the rotations a vehicle may leave to its restoring moment (the centre
of buoyancy above the centre of gravity). Not surge, heave or yaw: the law tracks position with the surge and
heave forces and the yaw rate (docs/design.md §4), so without them it cannot fly a path. Not sway: the law never
commands it (the design is underactuated in sway and steers with yaw), whatever the thrusters can do."""

MAX_DEPTH_LIMIT_M = 11000.0
"""The deepest ``[envelope] max_depth_m`` accepted (m): deeper than any ocean, so a larger value is a typo."""


@dataclass(frozen=True)
class DepthEnvelope:
    """The depth band the vehicle is allowed in (``[envelope]`` of the vehicle file).

    Depth is the NED ``z`` of the vehicle's origin (its centre of gravity), m, positive down below the surface
    (0 = at the surface): allowed is ``min_depth_m <= depth <= max_depth_m``. The loader checks
    ``0 <= min_depth_m < max_depth_m <= MAX_DEPTH_LIMIT_M``; what happens outside the band is the safety
    monitor's business, not the loader's.
    """

    min_depth_m: float
    max_depth_m: float

    def contains(self, depth_m: float) -> bool:
        """``min_depth_m <= depth_m <= max_depth_m`` (False for NaN)."""
        return self.min_depth_m <= depth_m <= self.max_depth_m


@dataclass(frozen=True)
class GuidanceLimits:
    """What the guidance may ask of the vehicle (``[guidance]`` of the vehicle file; NED, m, s).

    The guidance (:mod:`autopilot.guidance`) plans its references within these: the horizontal motion gets
    √3/2 and the vertical ½ of each of the speed, acceleration and jerk limits, so that the 3-D vector stays
    within them. A vehicle file without ``[guidance]`` gets these defaults (a slow vehicle of the BlueROV's
    kind: the values measured for ``bluerov``, see ``tools/guidance_measure.py``).

    Attributes
    ----------
    speed_mps : cruise speed along a go-to or a mission leg (the gain schedule's linearisation speed).
    max_speed_mps : the largest speed the guidance plans (a ground station's speed is clamped to it).
    max_accel_mps2, max_jerk_mps3 : bounds of ‖η̈_d‖ and ‖d³η_d/dt³‖ of the planned reference.
    loiter_radius_m, loiter_speed_mps : the hold: a circle of this radius at this speed (its centripetal
        acceleration ``v²/r`` must be within ``max_accel_mps2``).
    acceptance_m : a waypoint's default acceptance radius (its ``param2 = 0``).
    turn_radius_m : the smallest radius of a planned turn (the vehicle has no sway: it turns to go sideways).
    """

    speed_mps: float = 0.3
    max_speed_mps: float = 0.5
    max_accel_mps2: float = 0.1
    max_jerk_mps3: float = 0.1
    loiter_radius_m: float = 1.0
    loiter_speed_mps: float = 0.2
    acceptance_m: float = 1.0
    turn_radius_m: float = 1.5


@dataclass(frozen=True)
class Vehicle:
    """A vehicle: rigid body, hydrodynamics and thrusters (SI, body FRD).

    ``M`` and ``I`` are the diagonals of the mass and inertia matrices including
    added mass: ``M = diag(m − X_u̇, m − Y_v̇, m − Z_ẇ)``.
    """

    name: str
    description: str
    source: str
    mass_kg: float
    buoyancy_N: float
    gravity_mps2: float
    inertia_kgm2: tuple[float, float, float]
    added_mass: tuple[float, float, float]
    added_inertia: tuple[float, float, float]
    linear_damping: tuple[float, ...]
    quadratic_damping: tuple[float, ...]
    cob_m: tuple[float, float, float]
    thrusters: tuple = ()
    # [vehicle] passive_dofs: rotations (names of PASSIVE_DOFS) the vehicle leaves to its restoring moment: the
    # law demands no rate and no moment about them and does not adapt on them, the allocation spends no thrust
    # on them (autopilot/core/law.py, "Passive roll or pitch"; docs/ardusub-frames.md, "Vehicle-file keys").
    passive_dofs: tuple[str, ...] = ()
    # [envelope]: the allowed depth band (DepthEnvelope), or None when the file has no [envelope] table.
    envelope: DepthEnvelope | None = None
    # [guidance]: what the guidance may ask of the vehicle (GuidanceLimits; its defaults without the table).
    guidance: GuidanceLimits = GuidanceLimits()
    # [curves.NAME]: the file's own thrust curves, (name, mixers.curves.CurvePoints) in file order; a thruster's
    # `curve` may name one (docs/thrust-curves.md). curve_files: the CSV files they were read from (absolute
    # paths), which a copy of the vehicle file needs beside it (their paths are relative to the file).
    curves: tuple = ()
    curve_files: tuple[str, ...] = ()

    @property
    def M(self) -> tuple[float, float, float]:
        return tuple(self.mass_kg - a for a in self.added_mass)  # type: ignore[return-value]

    @property
    def I(self) -> tuple[float, float, float]:  # noqa: E743 (the paper's symbol)
        return tuple(i - a for i, a in zip(self.inertia_kgm2, self.added_inertia))  # type: ignore[return-value]

    @property
    def weight_N(self) -> float:
        return self.mass_kg * self.gravity_mps2

    @property
    def net_weight_N(self) -> float:
        """``m g − b`` (N): positive = heavy, sinks in NED without thrust."""
        return self.weight_N - self.buoyancy_N


def load_vehicle(name_or_path: str) -> Vehicle:
    """Load and validate a vehicle file (by built-in name or path)."""
    path = resolve(name_or_path, "vehicle")
    src = str(path)
    root = Table(_read(path), src)
    v = root.sub("vehicle", required=True)
    thr_tables = root.raw("thrusters", [])
    env = _envelope(root.sub("envelope")) if root.has("envelope") else None
    guid = _guidance(root.sub("guidance"))
    curves, curve_files = _curves(root.sub("curves"), path) if root.has("curves") else ({}, ())
    root.check_unknown()
    thrusters: tuple = ()
    if thr_tables:
        from mixers.geometry import ThrusterConfigError, parse_thrusters

        try:
            thrusters = parse_thrusters(thr_tables, source=src, curves=curves)
        except ThrusterConfigError as exc:
            raise ConfigError(str(exc)) from None
    veh = Vehicle(
        name=v.str("name"),
        description=v.str("description", ""),
        source=src,
        mass_kg=v.float("mass_kg", lo=0.0, lo_open=True),
        buoyancy_N=v.float("buoyancy_N", lo=0.0),
        gravity_mps2=v.float("gravity_mps2", 9.81, lo=9.7, hi=9.9),
        inertia_kgm2=v.vector("inertia_kgm2", 3, lo=1e-6),
        added_mass=v.vector("added_mass", 3, (0.0, 0.0, 0.0), hi=0.0),
        added_inertia=v.vector("added_inertia", 3, (0.0, 0.0, 0.0), hi=0.0),
        linear_damping=v.vector("linear_damping", 6, (0.0,) * 6, lo=0.0),
        quadratic_damping=v.vector("quadratic_damping", 6, (0.0,) * 6, lo=0.0),
        cob_m=v.vector("cob_m", 3, (0.0, 0.0, 0.0), lo=-1.0, hi=1.0),
        thrusters=thrusters,
        passive_dofs=_passive_dofs(v),
        envelope=env,
        guidance=guid,
        curves=tuple(curves.items()),
        curve_files=curve_files,
    )
    v.check_unknown()
    _check_passive(veh, v)
    return veh


CURVE_KINDS = ("table", "quadratic")
"""``[curves.NAME] kind``: a measured table (``csv = "file.csv"``, PWM µs → thrust N, the path relative to the
vehicle file) or the parametric ``T = k u |u|`` outside a dead band (``k_forward_N``, ``k_reverse_N``,
``deadband_us``), tabulated (mixers.curves.quadratic_points). docs/thrust-curves.md."""


def _curves(t: Table, vehicle_path: Path) -> tuple[dict[str, Any], tuple[str, ...]]:
    """``[curves.NAME]`` tables → {NAME: mixers.curves.CurvePoints}, and the CSV files read (absolute paths)."""
    from mixers.curves import CURVE_NAMES, CurveError, csv_points, quadratic_points

    out: dict[str, Any] = {}
    files: list[str] = []
    for name in list(t.data):
        if name in CURVE_NAMES:
            raise t.error(name, f"{name!r} is a built-in curve ({', '.join(CURVE_NAMES)}): give the file's own curve "
                                "another name, e.g. [curves.my_thruster]")
        c = t.sub(name)
        if c.has("kind"):
            kind = c.str("kind", choices=CURVE_KINDS)
        elif c.has("csv"):
            kind = "table"
        else:
            raise c.error("csv", 'missing: give csv = "my_thruster.csv" (columns pwm_us, thrust_n; the path relative '
                                 'to this file) or kind = "quadratic" with k_forward_N, k_reverse_N, deadband_us')
        try:
            if kind == "table":
                rel = c.str("csv")
                csv_path = (vehicle_path.parent / rel).resolve()
                if not csv_path.is_file():
                    raise c.error("csv", f"{rel!r}: no such file ({csv_path}); the path is relative to this file: put "
                                         "the CSV beside it or correct the path")
                out[name] = csv_points(csv_path, source=f"{t.source}: {c.prefix}.csv ({csv_path})")
                files.append(str(csv_path))
            else:
                k_f = c.float("k_forward_N")
                k_r = c.float("k_reverse_N")
                db = c.float("deadband_us", 0.0)
                out[name] = quadratic_points(k_f, k_r, db, source=f"{t.source}: {c.prefix}")
        except CurveError as exc:
            raise ConfigError(str(exc)) from None
        c.check_unknown()
    t.check_unknown()
    return out, tuple(files)


def _envelope(t: Table) -> DepthEnvelope:
    lo = t.float("min_depth_m", 0.0, lo=0.0, hi=MAX_DEPTH_LIMIT_M)
    hi = t.float("max_depth_m", lo=0.0, lo_open=True, hi=MAX_DEPTH_LIMIT_M)
    if not hi > lo:
        raise t.error("max_depth_m", f"{hi!r} must be deeper than min_depth_m = {lo!r} (depth is positive down, "
                                     "below the surface: e.g. min_depth_m = 0.5, max_depth_m = 50)")
    t.check_unknown()
    return DepthEnvelope(min_depth_m=lo, max_depth_m=hi)


def _guidance(t: Table) -> GuidanceLimits:
    """``[guidance]`` (every field optional: GuidanceLimits' defaults), each > 0, consistent with each other."""
    d = GuidanceLimits()
    names = [f.name for f in dataclasses.fields(GuidanceLimits)]
    vals = {n: t.float(n, getattr(d, n), lo=0.0, lo_open=True, hi=100.0) for n in names}
    t.check_unknown()
    g = GuidanceLimits(**vals)
    for n in ("speed_mps", "loiter_speed_mps"):
        if getattr(g, n) > g.max_speed_mps:
            raise t.error(n, f"{getattr(g, n)!r} is above max_speed_mps = {g.max_speed_mps!r} (lower it, or raise "
                             "max_speed_mps)")
    if g.loiter_speed_mps ** 2 / g.loiter_radius_m > g.max_accel_mps2:
        raise t.error("loiter_radius_m", f"the loiter's centripetal acceleration loiter_speed_mps²/loiter_radius_m = "
                                         f"{g.loiter_speed_mps ** 2 / g.loiter_radius_m:.3g} m/s² is above "
                                         f"max_accel_mps2 = {g.max_accel_mps2!r} (a larger radius or a slower loiter)")
    return g


def _passive_dofs(v: Table) -> tuple[str, ...]:
    raw = v.raw("passive_dofs", [])
    if not isinstance(raw, list) or not all(isinstance(d, str) for d in raw):
        raise v.error("passive_dofs", f"expected a list of names ({', '.join(PASSIVE_DOFS)}), got {raw!r}")
    for d in raw:
        if d not in PASSIVE_DOFS:
            raise v.error("passive_dofs", f"{d!r} cannot be passive (allowed: {', '.join(PASSIVE_DOFS)}): surge, "
                                          "heave and yaw carry the law's path tracking, and sway is never "
                                          "commanded (the law steers with yaw)")
    if len(set(raw)) != len(raw):
        raise v.error("passive_dofs", f"{raw!r} names a DOF twice")
    return tuple(d for d in PASSIVE_DOFS if d in raw)  # canonical order


def _check_passive(veh: Vehicle, v: Table) -> None:
    """A passive rotation needs a restoring moment; a rotation the thrusters cannot produce must be passive."""
    if veh.passive_dofs:
        lever = -veh.cob_m[2]  # height of the centre of buoyancy above the centre of gravity (FRD z is down)
        if not (lever > 0.0 and veh.buoyancy_N > 0.0):
            raise v.error("cob_m", f"{list(veh.cob_m)!r} gives no restoring moment for the passive "
                                   f"{' and '.join(veh.passive_dofs)}: put the centre of buoyancy above the centre "
                                   "of gravity (cob_m[2] < 0, FRD z is down; e.g. [0, 0, -0.02]) with buoyancy_N "
                                   "> 0, or remove the DOF from passive_dofs")
    if veh.thrusters:
        from mixers.geometry import PASSIVE_ROW, unactuated_rows

        missing = [d for d, row in PASSIVE_ROW.items()
                   if d not in veh.passive_dofs and row in unactuated_rows(veh.thrusters, veh.passive_dofs)]
        if missing:
            raise v.error("passive_dofs", f"the thrusters produce no {' and no '.join(missing)} moment (their "
                                          "effectiveness rows are zero): add "
                                          f"{', '.join(repr(d) for d in missing)} to passive_dofs (the vehicle must "
                                          "then be stable in it by itself) or fix the thrusters' positions and axes")
        other = [r for r in unactuated_rows(veh.thrusters, veh.passive_dofs) if r not in PASSIVE_ROW.values()]
        if other:
            raise v.error("thrusters", f"the thrusters cannot produce {', '.join(other)} independently of the other "
                                       "controlled DOFs (rows of [X, Z, K, M, N] the law needs): check their "
                                       "positions and axes (tools/mixer.py prints the effectiveness matrix)")


# ---------------------------------------------------------------- scenario


@dataclass(frozen=True)
class HelixRef:
    radius_m: float = 30.0
    omega_radps: float = math.pi / 300.0
    direction: int = -1
    climb_mps: float = 0.02
    centre_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Initial:
    """Initial state: ``position_ned_m`` None = on the reference; ``yaw_rad`` None = along the reference."""

    position_ned_m: tuple[float, float, float] | None = None
    yaw_rad: float | None = None
    velocity: str = "reference"  # or "rest"
    thrusters: str = "trim"  # "trim": thrusters already hold the net weight at t = 0; "off": start at zero


@dataclass(frozen=True)
class NoiseLevels:
    position_m: float = 0.0
    velocity_mps: float = 0.0
    rate_radps: float = 0.0
    attitude_rad: float = 0.0


@dataclass(frozen=True)
class Scenario:
    """A run: reference, initial state, disturbances, noise, timing, seeds, controller and filter settings.

    A field's default here (and in :class:`HelixRef`, :class:`Initial`, :class:`NoiseLevels`) is the
    value :func:`load_scenario` gives when the file leaves it out: the loader reads these defaults
    rather than repeating them. ``filter`` and ``controller`` hold only what the file sets; the
    defaults of the filter and of the gains are the controller's (``FilterConfig``, ``LawConfig``,
    ``PIDConfig`` in ``autopilot.core``).
    """

    name: str
    description: str
    source: str
    vehicle: str
    duration_s: float
    rate_hz: float
    plant_substeps: int
    seed: int
    reference: HelixRef
    initial: Initial
    disturbance: str  # "table2" | "none"
    disturbance_scale: float
    noise: NoiseLevels
    plant_profile: str
    plant_vehicle: str | None = None  # the plant's own vehicle file (None: the scenario's vehicle)
    plant_mass_scale: float = 1.0  # plant mass and inertia = scale × the file's (model mismatch)
    plant_thruster_gains: dict[str, float] = field(default_factory=dict)  # name → thrust gain (0.7 = 30 % weak)
    plant_command_delay_s: float = 0.0  # transport delay of thruster commands (whole control periods; offline sim)
    # [disturbance] current_ned_mps: a steady, uniform water current (NED, m/s); the plant's damping acts on the
    # velocity relative to the water (hil_plant.physics). Zero: still water (the paper's setting).
    current_ned_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    filter: dict[str, Any] = field(default_factory=dict)
    controller: dict[str, dict[str, Any]] = field(default_factory=dict)
    # [controller] delay_compensation_s: the loop delay (s; whole periods plus a fraction) the pipeline
    # predicts the state over (autopilot.core.predictor), or "auto" (the default): the delay the loop
    # measures (autopilot.timing), and offline the plant's own command delay. 0 = off.
    delay_compensation_s: float = 0.0
    delay_compensation_auto: bool = True
    # [controller] gain_schedule: "auto" (the default) keeps λ2, λ3 within what the loop delay allows
    # (autopilot.core.schedule), "off" flies the configured gains as they are (the paper's, for Table 3).
    gain_schedule: str = "auto"
    # [controller] lag_compensation: invert each thruster's declared lag (autopilot.core.actuator; the
    # default) or not. Without it the gain schedule allows for the lag instead (measured in real time on the
    # paper vehicle: README, "Real time").
    lag_compensation: bool = True
    # [controller] lag_inverse: κ, the fraction of the gap between the modelled and the desired thrust the
    # lag compensation closes per period (autopilot.core.actuator.LagCompensator): 1 (the default) the deadbeat
    # inverse, smaller a softer one that reaches the desired thrust over several periods and multiplies a
    # change of the desired thrust by κ/α instead of 1/α (α = 1 − e^{−dt/τ}). The stability analysis and the
    # gain schedule model it (autopilot.core.stability, LoopTiming.lag_inverse). Thrusters only.
    lag_inverse: float = 1.0
    # [controller] late_sample_s: the gain schedule keeps its margin also at this much more loop delay than the
    # top of the measured range, which the predictor does not know of (a sample one period old, a late cycle:
    # what a real-time link does now and then; autopilot.core.schedule, ScheduleRequest.late_s). 0 = none.
    late_sample_s: float = 0.0

    def with_delay_compensation(self, delay_s: float | None) -> "Scenario":
        """This scenario with a fixed predictor horizon (s; 0 = off), or ``None``: measured (auto)."""
        if delay_s is None:
            return dataclasses.replace(self, delay_compensation_s=0.0, delay_compensation_auto=True)
        return dataclasses.replace(self, delay_compensation_s=float(delay_s), delay_compensation_auto=False)

    def with_paper_law(self) -> "Scenario":
        """This scenario flying the paper's law exactly, as Table 3 does: its gains (``gain_schedule = off``),
        no roll/pitch attitude feedback (``attitude_gain = [0, 0]``) and pure-gradient weight updates (no
        leakage), whatever the scenario's own ``[controller]`` tables say besides; through thrusters, the deadbeat
        lag inverse (``lag_inverse = 1``, no ``late_sample_s``)."""
        over = {k: dict(v) for k, v in self.controller.items()}
        law = over.setdefault("all", {})
        law["attitude_gain"] = [0.0, 0.0]
        for net in ("nn1", "nn2"):
            law[net] = {**dict(law.get(net, {})), "leakage": "none"}
        return dataclasses.replace(self, controller=over, gain_schedule="off", lag_inverse=1.0, late_sample_s=0.0)

    approach: bool = True  # guidance: blend onto the reference when engaging off it (autopilot.guidance.approach.ApproachBlend)
    approach_speed_mps: float = 0.35
    approach_min_m: float = 1.0


def _gains(t: Table) -> dict[str, float]:
    out = {k: t.float(k, lo=0.0, hi=2.0) for k in list(t.data)}
    t.check_unknown()
    return out


_CONTROLLER_SCALARS = ("delay_compensation_s", "gain_schedule", "lag_compensation", "lag_inverse", "late_sample_s")
"""Plain settings of ``[controller]``; every other key is a ``[controller.NAME]`` table of gains."""

_CONTROLLER_SECTIONS = ("all", "mlnn", "slnn-s", "slnn-l", "pid")
"""``[controller.NAME]`` tables: ``all`` and the controllers of ``autopilot.core.controllers.CONTROLLERS``
(this package imports no controller code; tests/test_defaults.py checks the two agree)."""

_FILTER_KEYS = {
    "kind": str, "k_eta1": float, "k_v1": float, "k_v2": float, "r_eta1": float, "r_v1": float,
    "r_v2": float, "q_eta1": float, "q_v1": float, "q_v2": float, "velocity_between_fixes": str,
}
"""``[filter]`` keys and types: the fields of ``autopilot.core.estimator.FilterConfig`` (checked as above)."""

_FILTER_KINDS = ("td", "kalman", "none")
"""``[filter] kind``: ``autopilot.core.estimator.FILTER_KINDS`` (checked as above)."""

_VELOCITY_BETWEEN_FIXES = ("hold", "model")
"""``[filter] velocity_between_fixes``: ``autopilot.core.estimator.VELOCITY_BETWEEN_FIXES``."""


def load_scenario(name_or_path: str) -> Scenario:
    """Load and validate a scenario file (by built-in name or path)."""
    path = resolve(name_or_path, "scenario")
    src = str(path)
    root = Table(_read(path), src)
    s = root.sub("scenario", required=True)
    r = root.sub("reference")
    i = root.sub("initial")
    d = root.sub("disturbance")
    n = root.sub("noise")
    p = root.sub("plant")
    f = root.sub("filter")
    c = root.sub("controller")
    g = root.sub("guidance")
    root.check_unknown()

    rtype = r.str("type", "helix", choices=("helix",))
    ref = HelixRef(
        radius_m=r.float("radius_m", HelixRef.radius_m, lo=0.0),
        omega_radps=r.float("omega_radps", HelixRef.omega_radps, lo=-10.0, hi=10.0),
        direction=r.int("direction", HelixRef.direction, lo=-1, hi=1),
        climb_mps=r.float("climb_mps", HelixRef.climb_mps, lo=-5.0, hi=5.0),
        centre_ned_m=r.vector("centre_ned_m", 3, HelixRef.centre_ned_m),
    )
    if ref.direction == 0:
        raise r.error("direction", "must be +1 or -1")
    del rtype
    r.check_unknown()

    pos = i.raw("position_ned_m", "reference")
    yaw = i.raw("yaw_rad", "reference")
    init = Initial(
        position_ned_m=None if pos == "reference" else i.vector("position_ned_m", 3, lo=-1e5, hi=1e5),
        yaw_rad=None if yaw == "reference" else i.float("yaw_rad", lo=-math.pi, hi=math.pi),
        velocity=i.str("velocity", Initial.velocity, choices=("reference", "rest")),
        thrusters=i.str("thrusters", Initial.thrusters if i.raw("velocity", Initial.velocity) == "reference" else "off",
                        choices=("trim", "off")),
    )
    i.check_unknown()

    filt: dict[str, Any] = {}
    for key, typ in _FILTER_KEYS.items():
        if f.has(key):
            if typ is str:
                filt[key] = f.str(key, choices=_FILTER_KINDS if key == "kind" else _VELOCITY_BETWEEN_FIXES)
            else:
                filt[key] = f.float(key, lo=0.0, lo_open=True)
    f.check_unknown()

    delay_auto = c.raw("delay_compensation_s", "auto") == "auto"
    delay_comp = Scenario.delay_compensation_s if delay_auto else c.float("delay_compensation_s", lo=0.0, hi=2.0)
    schedule = c.str("gain_schedule", Scenario.gain_schedule, choices=("auto", "off"))
    lag_comp = c.bool("lag_compensation", Scenario.lag_compensation)
    lag_inverse = c.float("lag_inverse", Scenario.lag_inverse, lo=0.0, lo_open=True, hi=1.0)
    late_sample = c.float("late_sample_s", Scenario.late_sample_s, lo=0.0, hi=1.0)
    ctrl: dict[str, dict[str, Any]] = {}
    for cname in [k for k in c.data if k not in _CONTROLLER_SCALARS]:
        if cname not in _CONTROLLER_SECTIONS:
            raise c.error(cname, f"unknown controller section (known: {', '.join(_CONTROLLER_SECTIONS)}) "
                                 f"or setting (known: {', '.join(_CONTROLLER_SCALARS)})")
        sub = c.sub(cname)
        ctrl[cname] = dict(sub.data)
    c.check_unknown()

    sc = Scenario(
        name=s.str("name"),
        description=s.str("description", ""),
        source=src,
        vehicle=s.str("vehicle", "paper"),
        duration_s=s.float("duration_s", lo=0.0, lo_open=True, hi=1e6),
        rate_hz=s.float("rate_hz", 100.0, lo=1.0, hi=10000.0),
        plant_substeps=s.int("plant_substeps", 1, lo=1, hi=1000),
        seed=s.int("seed", 0, lo=0),
        reference=ref,
        initial=init,
        disturbance=d.str("type", "table2", choices=("table2", "none")),
        disturbance_scale=d.float("scale", 1.0, lo=0.0, hi=100.0),
        current_ned_mps=d.vector("current_ned_mps", 3, Scenario.current_ned_mps, lo=-5.0, hi=5.0),
        noise=NoiseLevels(
            position_m=n.float("position_m", NoiseLevels.position_m, lo=0.0, hi=100.0),
            velocity_mps=n.float("velocity_mps", NoiseLevels.velocity_mps, lo=0.0, hi=10.0),
            rate_radps=n.float("rate_radps", NoiseLevels.rate_radps, lo=0.0, hi=10.0),
            attitude_rad=n.float("attitude_rad", NoiseLevels.attitude_rad, lo=0.0, hi=1.0),
        ),
        plant_profile=p.str("profile", "paper", choices=("paper", "realistic")),
        plant_vehicle=p.str("vehicle", None) if p.has("vehicle") else None,
        plant_mass_scale=p.float("mass_scale", Scenario.plant_mass_scale, lo=0.1, hi=10.0),
        plant_thruster_gains=_gains(p.sub("thruster_gains")),
        plant_command_delay_s=p.float("command_delay_s", Scenario.plant_command_delay_s, lo=0.0, hi=2.0),
        filter=filt,
        controller=ctrl,
        delay_compensation_s=delay_comp,
        delay_compensation_auto=delay_auto,
        gain_schedule=schedule,
        lag_compensation=lag_comp,
        lag_inverse=lag_inverse,
        late_sample_s=late_sample,
        approach=g.bool("approach", Scenario.approach),
        approach_speed_mps=g.float("approach_speed_mps", Scenario.approach_speed_mps, lo=0.01, hi=10.0),
        approach_min_m=g.float("approach_min_m", Scenario.approach_min_m, lo=0.0, hi=1e4),
    )
    for t in (s, d, n, p, g):
        t.check_unknown()
    return sc
