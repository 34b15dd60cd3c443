"""The axes a campaign varies, and how one case's values change the scenario and the plant's vehicle.

Every axis is applied with :func:`dataclasses.replace` on the frozen :class:`auv.config.Scenario` and
:class:`auv.config.Vehicle` (never through a temporary file). The model-mismatch axes change the **plant's**
vehicle only (:func:`autopilot.sim.offline.simulate`'s ``plant_vehicle``): the controller keeps the nominal
model. An axis the spec leaves out changes nothing.

=================== ======= ============== ==================================================================
axis                kind    allowed        what one value does
=================== ======= ============== ==================================================================
``mass``            scale   [0.1, 10]      plant ``mass_kg`` × value (so its weight ``m g`` too; buoyancy kept)
``mass_trimmed``    scale   [0.1, 10]      plant ``mass_kg`` × value with the buoyancy changed by the weight added, so the
                                           net weight ``m g − b`` stays the vehicle's (a vehicle re-trimmed for a
                                           payload, as a real ROV is); not with ``mass`` or ``buoyancy``
``buoyancy``        scale   [0.1, 10]      plant ``buoyancy_N`` × value
``inertia``         scale   [0.1, 10]      plant ``inertia_kgm2`` × value
``added_mass``      scale   [0, 10]        plant ``added_mass`` and ``added_inertia`` × value
``damping``         scale   [0, 10]        plant ``linear_damping`` and ``quadratic_damping`` × value
                                           (the realistic plant profile only has damping)
``cob``             scale   [0, 10]        plant ``cob_m`` × value (the restoring moment's lever)
``disturbance``     scale   [0, 100]       ``[disturbance] scale`` × value (Table 2; needs ``type = "table2"``)
``current_mps``     value   [0, 5]         a steady horizontal current of this speed (m/s; realistic profile)
``current_dir_deg`` value   [0, 360]       the direction it flows towards, from north, clockwise (default 0)
``noise``           scale   [0, 100]       every ``[noise]`` level × value (needs a scenario with noise)
``delay_s``         value   [0, 2]         the plant's command delay (s), rounded to whole control periods
``thruster``        choice  names          which plant thruster is weak or dead (``"none"``: none; ``"all"`` in
                                           ``values``: every thruster of the plant's vehicle)
``thruster_gain``   value   [0, 2]         that thruster's thrust gain (0 = dead; with ``thruster`` only)
``start_offset_m``  value   [0, 1e4]       the start moved this far horizontally from the scenario's (m)
``start_bearing_deg`` value [0, 360]       the direction of that move, from north, clockwise (default 0)
``start_depth_m``   value   [-1e3, 1e3]    the start moved this far down (m, NED)
``start_yaw_deg``   value   [-180, 180]    the start's yaw turned by this much from the scenario's (deg)
``seed``            int     [0, 2³²−1]     the scenario's seed (sensor noise and the NNs' initial weights)
=================== ======= ============== ==================================================================
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from auv.config import NoiseLevels, Scenario, Vehicle
from auv.path import reference_of

__all__ = ["AxisDef", "AXES", "NO_THRUSTER", "apply_axes", "round_delay"]

NO_THRUSTER = "none"
"""The ``thruster`` axis value that weakens no thruster."""


@dataclass(frozen=True)
class AxisDef:
    """One axis: its kind (``scale``, ``value``, ``int``, ``choice``), allowed range and what it means."""

    name: str
    kind: str
    lo: float | None
    hi: float | None
    unit: str
    doc: str


AXES: dict[str, AxisDef] = {a.name: a for a in (
    AxisDef("mass", "scale", 0.1, 10.0, "×", "plant mass (and weight) × value"),
    AxisDef("mass_trimmed", "scale", 0.1, 10.0, "×", "plant mass × value, re-trimmed: the net weight kept"),
    AxisDef("buoyancy", "scale", 0.1, 10.0, "×", "plant buoyancy × value"),
    AxisDef("inertia", "scale", 0.1, 10.0, "×", "plant inertia × value"),
    AxisDef("added_mass", "scale", 0.0, 10.0, "×", "plant added mass and added inertia × value"),
    AxisDef("damping", "scale", 0.0, 10.0, "×", "plant linear and quadratic damping × value"),
    AxisDef("cob", "scale", 0.0, 10.0, "×", "plant centre of buoyancy (its offset from the CG) × value"),
    AxisDef("disturbance", "scale", 0.0, 100.0, "×", "Table 2 disturbance scale × value"),
    AxisDef("current_mps", "value", 0.0, 5.0, "m/s", "steady horizontal current speed"),
    AxisDef("current_dir_deg", "value", 0.0, 360.0, "deg", "direction the current flows towards (from north)"),
    AxisDef("noise", "scale", 0.0, 100.0, "×", "sensor noise levels × value"),
    AxisDef("delay_s", "value", 0.0, 2.0, "s", "plant command delay (whole control periods)"),
    AxisDef("thruster", "choice", None, None, "", "the weak or dead plant thruster (none: none)"),
    AxisDef("thruster_gain", "value", 0.0, 2.0, "×", "that thruster's thrust gain (0: dead)"),
    AxisDef("start_offset_m", "value", 0.0, 1e4, "m", "horizontal start offset"),
    AxisDef("start_bearing_deg", "value", 0.0, 360.0, "deg", "direction of the start offset (from north)"),
    AxisDef("start_depth_m", "value", -1e3, 1e3, "m", "vertical start offset (down)"),
    AxisDef("start_yaw_deg", "value", -180.0, 180.0, "deg", "start yaw offset"),
    AxisDef("seed", "int", 0, 2 ** 32 - 1, "", "scenario seed (noise, NN initial weights)"),
)}
"""Every axis, in the canonical order (the order of a grid's product and of the result columns)."""


def round_delay(delay_s: float, rate_hz: float) -> float:
    """A command delay as the simulator applies it: whole control periods (``round(delay · rate) / rate``)."""
    return int(round(delay_s * rate_hz)) / rate_hz


def _scaled(values, k: float) -> tuple[float, ...]:
    return tuple(float(v) * k for v in values)


def _plant_vehicle(pveh: Vehicle, v: dict[str, Any]) -> Vehicle:
    """The plant's vehicle with the model-mismatch axes of ``v`` applied (unchanged without them)."""
    changes: dict[str, Any] = {}
    if "mass" in v:
        changes["mass_kg"] = pveh.mass_kg * v["mass"]
    if "buoyancy" in v:
        changes["buoyancy_N"] = pveh.buoyancy_N * v["buoyancy"]
    if "mass_trimmed" in v:  # the weight added is floated off: m' g − b' = m g − b
        changes["mass_kg"] = pveh.mass_kg * v["mass_trimmed"]
        changes["buoyancy_N"] = pveh.buoyancy_N + (changes["mass_kg"] - pveh.mass_kg) * pveh.gravity_mps2
        if changes["buoyancy_N"] < 0.0:
            raise ValueError(f"mass_trimmed × {v['mass_trimmed']:g}: {pveh.name}'s net weight "
                             f"{pveh.net_weight_N:.4g} N is more than that mass weighs: no buoyancy trims it")
    if "inertia" in v:
        changes["inertia_kgm2"] = _scaled(pveh.inertia_kgm2, v["inertia"])
    if "added_mass" in v:
        changes["added_mass"] = _scaled(pveh.added_mass, v["added_mass"])
        changes["added_inertia"] = _scaled(pveh.added_inertia, v["added_mass"])
    if "damping" in v:
        changes["linear_damping"] = _scaled(pveh.linear_damping, v["damping"])
        changes["quadratic_damping"] = _scaled(pveh.quadratic_damping, v["damping"])
    if "cob" in v:
        changes["cob_m"] = _scaled(pveh.cob_m, v["cob"])
    return dataclasses.replace(pveh, **changes) if changes else pveh


def _initial(sc: Scenario, v: dict[str, Any]):
    """The scenario's ``[initial]`` with the start offsets of ``v`` applied (positions NED, m; yaw rad)."""
    keys = ("start_offset_m", "start_bearing_deg", "start_depth_m", "start_yaw_deg")
    if not any(k in v for k in keys):
        return sc.initial
    eta_d, deta_d, _ = reference_of(sc)(0.0)
    pos = eta_d if sc.initial.position_ned_m is None else sc.initial.position_ned_m
    yaw = math.atan2(deta_d[1], deta_d[0]) if sc.initial.yaw_rad is None else sc.initial.yaw_rad
    d = float(v.get("start_offset_m", 0.0))
    b = math.radians(float(v.get("start_bearing_deg", 0.0)))
    new_pos = (float(pos[0]) + d * math.cos(b), float(pos[1]) + d * math.sin(b),
               float(pos[2]) + float(v.get("start_depth_m", 0.0)))
    new_yaw = yaw + math.radians(float(v.get("start_yaw_deg", 0.0)))
    new_yaw = math.atan2(math.sin(new_yaw), math.cos(new_yaw))  # (−π, π]
    return dataclasses.replace(sc.initial, position_ned_m=new_pos, yaw_rad=new_yaw)


def apply_axes(sc: Scenario, plant_vehicle: Vehicle, v: dict[str, Any]) -> tuple[Scenario, Vehicle]:
    """The scenario and the plant's vehicle of one case.

    Parameters
    ----------
    sc : the campaign's scenario (its ``[controller]`` overrides already merged).
    plant_vehicle : the plant's nominal vehicle (the scenario's ``[plant] vehicle``, else the controller's).
    v : axis name → value (the case's ``axes``; names of :data:`AXES`).

    Returns
    -------
    (Scenario, Vehicle)
        Copies with the axes applied (the same objects where no axis touches them).
    """
    changes: dict[str, Any] = {}
    if "disturbance" in v:
        changes["disturbance_scale"] = sc.disturbance_scale * v["disturbance"]
    if "current_mps" in v:
        s, d = float(v["current_mps"]), math.radians(float(v.get("current_dir_deg", 0.0)))
        changes["current_ned_mps"] = (s * math.cos(d), s * math.sin(d), 0.0)
    if "noise" in v:
        k = float(v["noise"])
        changes["noise"] = NoiseLevels(**{f.name: getattr(sc.noise, f.name) * k
                                          for f in dataclasses.fields(NoiseLevels)})
    if "delay_s" in v:
        changes["plant_command_delay_s"] = float(v["delay_s"])
    name = v.get("thruster", NO_THRUSTER)
    if name != NO_THRUSTER:
        changes["plant_thruster_gains"] = {**sc.plant_thruster_gains, name: float(v["thruster_gain"])}
    init = _initial(sc, v)
    if init is not sc.initial:
        changes["initial"] = init
    if "seed" in v:
        changes["seed"] = int(v["seed"])
    out = dataclasses.replace(sc, **changes) if changes else sc
    return out, _plant_vehicle(plant_vehicle, v)
