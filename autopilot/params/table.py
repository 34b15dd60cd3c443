"""The parameter table: every setting a ground station may read or change, with its unit, range and default.

A parameter is a named number (MAVLink's parameter protocol carries a 16-character name and a float32). Each
:class:`ParamDef` says where it lives in the configuration (``path``: the :class:`~autopilot.core.law.LawConfig`
field, one of its networks' :class:`~autopilot.core.nn.NNConfig`, :class:`~autopilot.core.pid.PIDConfig`,
:class:`~autopilot.safety.config.SafetyConfig`, or an external owner's callbacks), its unit, its range, its
default (read from the configuration the run loaded, not written here: a scenario's gains are the defaults of
that run), a one-line description, and when it may change:

* ``live``: any time; gains that would step the command are ramped (:mod:`autopilot.params.store`);
* ``idle``: only while the loop is not ACTIVE (``FS_TAKEOVER``: switching the pilot-takeover watch off
  in the middle of a dive would leave nobody able to take over);
* ``readonly``: never over the link (network sizes, the control rate, the command-filter form, the thrust
  scale): a PARAM_SET is answered with the unchanged value and the reason, as ArduPilot answers a read-only
  parameter.

Names: upper case, at most 16 characters, a prefix per group: ``NNB_`` the backstepping law (λ1, λ2, λ3, ρ1,
ν_k, the attitude feedback, the command filter's limits), ``NN1_`` / ``NN2_`` its two networks (adaptation
gains, leakage, projection bounds), ``PID_`` the cascaded PID (when the controller is ``pid``), ``FS_`` the
failsafes, ``CTL_`` the loop, and whatever prefix an external owner registers (the guidance's ``GUID_``,
through :class:`ExternalParam`).

Types: every parameter is ``MAV_PARAM_TYPE_REAL32`` on the wire, the switches (0/1) too. Why: the value field
of PARAM_SET / PARAM_VALUE is a float32 either way; for an integer type ArduPilot's ground stations (MAVProxy,
Mission Planner) send the integer's value as a float (a C cast) while PX4's and QGroundControl's send its bytes
in the float (``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``), and a component must pick one. With REAL32
there is nothing to pick: every GCS sends the number. A switch is a REAL32 that must be exactly 0 or 1 (any
integer up to 2²⁴ is exact in float32).

"Off" (a failsafe the configuration turns off with ``None``) is the value 0, outside the parameter's range,
as ArduPilot's ``FS_*``/``BATT_*`` parameters use 0 for disabled.

Ranges are absolute sanity bounds that hold every shipped vehicle's and scenario's values with room (the
stability check of :mod:`autopilot.params.gain_check` is the real bound on the gains). A loaded value outside
its range widens the range to it (the configuration is the user's: the range must not make it unsettable
back).

Pure: no I/O; the MAVLink constant is written as its number (``MAV_PARAM_TYPE_REAL32 = 9``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

from autopilot.core.law import LawConfig
from autopilot.core.pid import PIDConfig
from autopilot.safety.config import SafetyConfig

__all__ = ["ParamDef", "ParamTable", "ExternalParam", "build_table", "table_for", "MAV_PARAM_TYPE_REAL32",
           "NAME_MAX", "CHANGES"]

MAV_PARAM_TYPE_REAL32 = 9
"""MAVLink's ``MAV_PARAM_TYPE_REAL32`` (the one type this component uses; module docstring)."""
NAME_MAX = 16
"""MAVLink's ``param_id`` is 16 bytes, NUL-padded when shorter."""
CHANGES = ("live", "idle", "readonly")


@dataclass(frozen=True)
class ParamDef:
    """One parameter (module docstring).

    Attributes
    ----------
    name : ≤ 16 characters, upper case.
    unit : SI unit (``""`` for a switch or a pure number).
    min, max : the range (inclusive).
    default : the value in the loaded configuration (``off`` when the configuration has None).
    description : one line.
    change : ``live``, ``idle`` or ``readonly``.
    path : where it lives: ``("law", field[, index])``, ``("nn1" | "nn2", field)``, ``("pid", field)``,
        ``("safety", field[, index])``, ``("ext", name)``, ``("const", name)`` (read-only facts of the run).
    kind : ``float`` or ``bool`` (exactly 0 or 1).
    off : the value that means None in the configuration (a failsafe off), or None if it has none.
    ramp : a step would step the command: the store ramps it.
    stability : it enters the sampled loops of :mod:`autopilot.core.stability`: checked before it is accepted.
    reason : why it is read-only (or idle-only).
    """

    name: str
    unit: str
    min: float
    max: float
    default: float
    description: str
    change: str
    path: tuple
    kind: str = "float"
    off: float | None = None
    ramp: bool = False
    stability: bool = False
    reason: str = ""
    param_type: int = MAV_PARAM_TYPE_REAL32

    def __post_init__(self) -> None:
        if not (0 < len(self.name) <= NAME_MAX and self.name == self.name.upper() and self.name.isascii()):
            raise ValueError(f"parameter name {self.name!r}: 1 to {NAME_MAX} upper-case ASCII characters")
        if self.change not in CHANGES:
            raise ValueError(f"{self.name}: change must be one of {CHANGES} (got {self.change!r})")
        if self.kind not in ("float", "bool"):
            raise ValueError(f"{self.name}: kind must be float or bool (got {self.kind!r})")
        if not (math.isfinite(self.min) and math.isfinite(self.max) and self.min <= self.max):
            raise ValueError(f"{self.name}: range [{self.min}, {self.max}] must be finite and ordered")

    def range_text(self) -> str:
        r = "0 or 1" if self.kind == "bool" else f"{self.min:g} … {self.max:g}"
        return r + (f" (or {self.off:g}: off)" if self.off is not None else "")


@dataclass(frozen=True)
class ExternalParam:
    """A parameter whose value another part of the autopilot owns (the guidance's speed limits): the lead wires
    ``get`` and ``set`` to it. ``set`` is called between cycles by :meth:`ParamStore.apply
    <autopilot.params.store.ParamStore.apply>` with a value already checked against ``min``/``max``; it may
    raise ``ValueError`` to refuse (the store then keeps the old value and says why)."""

    name: str
    unit: str
    min: float
    max: float
    description: str
    get: Callable[[], float]
    set: Callable[[float], None]
    change: str = "live"


@dataclass
class ParamTable:
    """The ordered parameters (the order is the protocol's ``param_index``), by name, and the external
    parameters' callbacks."""

    defs: list[ParamDef]
    external: dict[str, ExternalParam] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.by_name = {d.name: d for d in self.defs}
        if len(self.by_name) != len(self.defs):
            seen: set[str] = set()
            dup = [d.name for d in self.defs if d.name in seen or seen.add(d.name)]
            raise ValueError(f"duplicate parameter names: {', '.join(dup)}")
        self.index = {d.name: i for i, d in enumerate(self.defs)}

    def __len__(self) -> int:
        return len(self.defs)

    def __iter__(self):
        return iter(self.defs)

    def __contains__(self, name: str) -> bool:
        return name in self.by_name

    def __getitem__(self, name: str) -> ParamDef:
        return self.by_name[name]


# ----------------------------------------------------------------------------- the definitions

_RO_SIZE = "network sizes fix the law's state: set them in the scenario ([controller.*]) and restart"

# (name, path, unit, min, max, description, change, flags); flags: r = ramp, s = stability check
_LAW = [
    ("NNB_LAM1", ("law", "lambda1"), "kg/s", 0.1, 1000.0, "λ1: position error gain; floor e1 ≈ M ρ1/λ1", "rs"),
    ("NNB_LAM2", ("law", "lambda2"), "kg²/s", 1.0, 1.0e6, "λ2: velocity error gain (before the gain schedule)", "rs"),
    ("NNB_LAM3", ("law", "lambda3"), "N·m·s/rad", 0.1, 1.0e5, "λ3: rate error gain (before the gain schedule)", "rs"),
    ("NNB_RHO1", ("law", "rho", 0), "m/s", 0.005, 2.0, "ρ1: surge offset keeping Θ invertible; floor M ρ1/λ1", "rs"),
    ("NNB_NUK", ("law", "nu_k"), "rad/s", 1.0, 1000.0, "ν_k: bandwidth of the command filter on v2d", "rs"),
    ("NNB_ATT_KR", ("law", "attitude_gain", 0), "1/s", 0.0, 10.0, "k_φ: roll attitude feedback (0: the paper's law)", "rs"),
    ("NNB_ATT_KP", ("law", "attitude_gain", 1), "1/s", 0.0, 10.0, "k_θ: pitch attitude feedback (0: the paper's law)", "rs"),
    ("NNB_V2D_P", ("law", "v2d_max", 0), "rad/s", 0.05, 20.0, "command filter: roll-rate demand limit", "r"),
    ("NNB_V2D_Q", ("law", "v2d_max", 1), "rad/s", 0.05, 20.0, "command filter: pitch-rate demand limit", "r"),
    ("NNB_V2D_R", ("law", "v2d_max", 2), "rad/s", 0.05, 20.0, "command filter: yaw-rate demand limit", "r"),
    ("NNB_V2DA_P", ("law", "v2d_rate_max", 0), "rad/s²", 0.1, 100.0, "command filter: roll-rate demand rate limit", "r"),
    ("NNB_V2DA_Q", ("law", "v2d_rate_max", 1), "rad/s²", 0.1, 100.0, "command filter: pitch-rate demand rate limit", "r"),
    ("NNB_V2DA_R", ("law", "v2d_rate_max", 2), "rad/s²", 0.1, 100.0, "command filter: yaw-rate demand rate limit", "r"),
]
_NN = [  # per network n = 1, 2; adaptation gains and leakage act on the weights' rates: no ramp needed
    ("GAM_W", "gamma_w", "", 0.0, 1000.0, "Γ_W: output-layer adaptation gain (0 freezes Ŵ)"),
    ("GAM_V", "gamma_v", "", 0.0, 100.0, "Γ_V: hidden-layer adaptation gain (0 freezes V̂)"),
    ("LEAK", "leakage_gain", "1/s", 0.0, 0.1, "σ (or κ): weight leakage, the forgetting rate"),
    ("W_MAX", "w_max", "", 1.0, 1.0e7, "W_m: projection bound on tr(ŴᵀŴ); not below the weights now"),
    ("V_MAX", "v_max", "", 1.0, 1.0e5, "V_m: projection bound on tr(V̂ᵀV̂); not below the weights now"),
]
_PID = [
    ("PID_POS_P", "kp_pos", "1/s", 0.0, 10.0, "horizontal position P: velocity set-point per metre"),
    ("PID_POS_D", "kd_pos", "1/s", 0.0, 20.0, "horizontal velocity P: acceleration per m/s of error"),
    ("PID_POS_I", "ki_pos", "1/s²", 0.0, 5.0, "horizontal velocity I"),
    ("PID_STEER_F", "min_steer_force_N", "N", 0.0, 1000.0, "horizontal force below which the heading holds"),
    ("PID_DEP_P", "kp_depth", "1/s", 0.0, 20.0, "depth P: vertical speed demand per metre"),
    ("PID_DEP_V", "kv_depth", "1/s", 0.0, 50.0, "vertical velocity P: acceleration per m/s of error"),
    ("PID_DEP_I", "ki_depth", "1/s²", 0.0, 20.0, "vertical velocity I"),
    ("PID_ATT_P", "kp_att", "1/s", 0.0, 50.0, "attitude P: rate demand per radian"),
    ("PID_RATE_P", "kp_rate", "1/s", 0.0, 500.0, "rate P (moment = I kp Δω)"),
    ("PID_RATE_I", "ki_rate", "1/s²", 0.0, 1000.0, "rate I"),
    ("PID_RATE_D", "kd_rate", "", 0.0, 10.0, "rate D"),
    ("PID_RATE_MAX", "max_rate_radps", "rad/s", 0.01, 10.0, "upper bound of the rate limits the thrusters allow"),
    ("PID_I_MAX", "i_limit", "N", 0.0, 1.0e4, "upper bound of the integrator clamps the thrusters allow (N or N·m)"),
]
# (name, field, index, unit, min, max, off, kind, change, description)
_FS = [
    ("FS_HB_TMO", "heartbeat_timeout_s", None, "s", 0.5, 60.0, 0.0, "float", "live",
     "vehicle HEARTBEAT silence before FAILSAFE"),
    ("FS_TRK_ERR", "max_tracking_error_m", None, "m", 0.1, 100.0, 0.0, "float", "live",
     "‖η1 − η_d‖ above which FAILSAFE latches"),
    ("FS_BATT_V", "battery_min_v", None, "V", 5.0, 60.0, 0.0, "float", "live",
     "pack voltage below which (debounced) FAILSAFE latches"),
    ("FS_BATT_PCT", "battery_min_pct", None, "%", 1.0, 100.0, 0.0, "float", "live",
     "remaining capacity below which (debounced) FAILSAFE latches"),
    ("FS_BATT_TMR", "battery_debounce_s", None, "s", 0.0, 120.0, None, "float", "live",
     "how long the battery must stay low"),
    ("FS_LEAK", "leak", None, "", 0.0, 1.0, None, "bool", "live", "latch FAILSAFE on the vehicle's leak report"),
    ("FS_EKF", "ekf", None, "", 0.0, 1.0, None, "bool", "live", "FAILSAFE while the vehicle's EKF is unusable"),
    ("FS_EKF_VAR", "ekf_max_variance", None, "", 0.1, 10.0, 0.0, "float", "live",
     "EKF variance at or above which it is unusable (0: flags only)"),
    ("FS_EKF_TMR", "ekf_debounce_s", None, "s", 0.0, 60.0, None, "float", "live", "how long a variance must stay high"),
    ("FS_TAKEOVER", "takeover", None, "", 0.0, 1.0, None, "bool", "idle",
     "latch FAILSAFE when the pilot disarms or changes mode"),
    ("FS_FENCE_N", "fence_half_m", 0, "m", 1.0, 1.0e4, 0.0, "float", "live", "fence half-width north of the engage point"),
    ("FS_FENCE_E", "fence_half_m", 1, "m", 1.0, 1.0e4, 0.0, "float", "live", "fence half-width east of the engage point"),
    ("FS_FENCE_D", "fence_half_m", 2, "m", 1.0, 1.0e4, 0.0, "float", "live", "fence half-height down of the engage point"),
    ("FS_DEPTH_MAX", "max_depth_m", None, "m", 0.1, 6000.0, 0.0, "float", "live", "depth below which FAILSAFE latches"),
]


def _value_at(obj: Any, path_rest: tuple) -> Any:
    v = getattr(obj, path_rest[0])
    if len(path_rest) > 1:
        v = None if v is None else v[path_rest[1]]
    return v


def _number(v: Any, off: float | None) -> float:
    if v is None:
        if off is None:
            raise ValueError("None without an off value")
        return off
    return float(v)


def _def(name, path, unit, lo, hi, default, description, change, **kw) -> ParamDef:
    off = kw.get("off")
    if default != off and math.isfinite(default):  # module docstring: a loaded value widens its range
        lo, hi = min(lo, default), max(hi, default)
    return ParamDef(name, unit, float(lo), float(hi), float(default), description, change, path, **kw)


def build_table(law_cfg: LawConfig | None, pid_cfg: PIDConfig | None, safety: SafetyConfig, *, rate_hz: float,
                thrust_scale: float = 1.0, external: Sequence[ExternalParam] = ()) -> ParamTable:
    """The table for a run: the NN law's parameters (``law_cfg``, the configuration it flies) or the PID's
    (``pid_cfg``), the failsafes' (``safety``), the loop's read-only facts, then ``external``'s."""
    defs: list[ParamDef] = []
    if law_cfg is not None:
        for name, path, unit, lo, hi, desc, flags in _LAW:
            defs.append(_def(name, path, unit, lo, hi, float(_value_at(law_cfg, path[1:])), desc, "live",
                             ramp="r" in flags, stability="s" in flags))
        for n in (1, 2):
            nn = getattr(law_cfg, f"nn{n}")
            for suffix, fld, unit, lo, hi, desc in _NN:
                v = float(getattr(nn, fld))
                change, reason = "live", ""
                if fld == "gamma_v" and v == 0.0:
                    change, reason = "readonly", "V̂ is fixed in this controller (a single-layer network)"
                if fld == "leakage_gain" and nn.leakage == "none":
                    change, reason = "readonly", "this network has no leakage (leakage = none)"
                defs.append(_def(f"NN{n}_{suffix}", (f"nn{n}", fld), unit, lo, hi, v, desc, change, reason=reason))
            defs.append(_def(f"NN{n}_HIDDEN", ("const", f"nn{n}.n_hidden"), "", 1, 1000, float(nn.n_hidden),
                             f"NN{n} hidden units N2", "readonly", reason=_RO_SIZE))
        defs.append(_def("NNB_CMDFILT", ("const", "command_filter"), "", 0, 1, float(law_cfg.command_filter),
                         "command-filtered form of the law (1) or the paper's (0)", "readonly", kind="bool",
                         reason="the law's form fixes its state (ξ2, ξ3): set it in the scenario and restart"))
        for name, fld, desc in (("NNB_TREF", "t_ref_N", "right-inverse weight of the thrusts"),
                                ("NNB_WREF", "w_ref_radps", "right-inverse weight of the rates")):
            defs.append(_def(name, ("const", fld), "N" if fld == "t_ref_N" else "rad/s", 1e-6, 1e6,
                             float(getattr(law_cfg, fld)), desc, "readonly",
                             reason="a change moves the allocation of the demand at once (a step): restart"))
    if pid_cfg is not None:
        for name, fld, unit, lo, hi, desc in _PID:
            defs.append(_def(name, ("pid", fld), unit, lo, hi, float(getattr(pid_cfg, fld)), desc, "live",
                             ramp=True))
    for name, fld, idx, unit, lo, hi, off, kind, change, desc in _FS:
        path = ("safety", fld) if idx is None else ("safety", fld, idx)
        v = _value_at(safety, path[1:])
        reason = "switching the pilot's takeover off while ACTIVE: only while the loop is not" if change == "idle" else ""
        defs.append(_def(name, path, unit, lo, hi, _number(v, off), desc, change, kind=kind, off=off, reason=reason))
    defs.append(_def("CTL_RATE_HZ", ("const", "rate_hz"), "Hz", 1.0, 10000.0, float(rate_hz), "control rate",
                     "readonly", reason="the rate fixes every discretisation: --rate at start"))
    defs.append(_def("CTL_THR_SCALE", ("const", "thrust_scale"), "", 0.01, 1.0, float(thrust_scale),
                     "fraction of the thrusters' limits the controller commands", "readonly",
                     reason="the allocator's limits are built once: --thrust-scale at start"))
    ext: dict[str, ExternalParam] = {}
    for e in external:
        defs.append(_def(e.name, ("ext", e.name), e.unit, e.min, e.max, float(e.get()), e.description, e.change))
        ext[e.name] = e
    return ParamTable(defs, ext)


def table_for(pipeline, safety: SafetyConfig, external: Sequence[ExternalParam] = (),
              thrust_scale: float = 1.0) -> ParamTable:
    """:func:`build_table` for a :class:`~autopilot.pipeline.ControlPipeline`'s controller (its law's
    configuration as loaded: the scenario's overrides are the defaults)."""
    cfg = pipeline.law.cfg
    law_cfg = cfg if isinstance(cfg, LawConfig) else None
    pid_cfg = cfg if isinstance(cfg, PIDConfig) else None
    return build_table(law_cfg, pid_cfg, safety, rate_hz=1.0 / pipeline.dt, thrust_scale=thrust_scale,
                       external=external)
