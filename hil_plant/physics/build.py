"""Build the emulated vehicle from a scenario: the one place both the offline simulator and the
HIL plant process construct the plant (initial state, physical parameters, thrusters, disturbances,
sensor noise with its seeded generator), so the two are the same plant by construction.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from auv.config.validate import ConfigError
from auv.config import Scenario, Vehicle, load_vehicle
from auv.frames import rot_zyx
from auv.path import Helix, reference_of
from hil_plant.physics.disturbances import Table2Disturbance
from hil_plant.physics.dynamics import PlantParams, make_state
from hil_plant.physics.sensors import NoiseModel
from hil_plant.physics.thrusters import ThrusterBank
from mixers.allocation import hover_wrench

__all__ = ["Plant", "build_plant", "initial_state", "plant_params_of", "thruster_gains_of"]


def initial_state(sc: Scenario, ref: Helix) -> np.ndarray:
    """Plant state at t = 0 from the scenario's ``[initial]`` table (level, at rest or at the reference's velocity)."""
    eta_d, deta_d, _ = ref(0.0)
    pos = eta_d if sc.initial.position_ned_m is None else np.array(sc.initial.position_ned_m)
    yaw = math.atan2(deta_d[1], deta_d[0]) if sc.initial.yaw_rad is None else sc.initial.yaw_rad
    R = rot_zyx(0.0, 0.0, yaw)
    v1 = R.T @ deta_d if sc.initial.velocity == "reference" else np.zeros(3)
    return make_state(pos, R, v1, np.zeros(3))


def plant_params_of(veh: Vehicle, profile: str, mass_scale: float = 1.0,
                    current_ned_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> PlantParams:
    k = mass_scale
    return PlantParams(M=tuple(k * m for m in veh.M), I=tuple(k * i for i in veh.I), weight_N=k * veh.weight_N,
                       buoyancy_N=veh.buoyancy_N, profile=profile, linear_damping=veh.linear_damping,
                       quadratic_damping=veh.quadratic_damping, cob_m=veh.cob_m,
                       current_ned_mps=tuple(float(c) for c in current_ned_mps))


def thruster_gains_of(sc: Scenario, veh: Vehicle) -> list[float]:
    names = [t.name for t in veh.thrusters]
    for name in sc.plant_thruster_gains:
        if name not in names:
            raise ConfigError(f"{sc.source}: plant.thruster_gains.{name}: no such thruster in {veh.source} "
                              f"(known: {', '.join(names)})")
    return [sc.plant_thruster_gains.get(n, 1.0) for n in names]


@dataclass
class Plant:
    """Everything the plant integrates (explicit state ``x``)."""

    sc: Scenario
    veh: Vehicle
    params: PlantParams
    bank: ThrusterBank | None  # None: ideal actuators (the plant takes the law's wrench)
    dist: Table2Disturbance | None
    noise: NoiseModel
    rng: np.random.Generator
    ref: Helix
    x: np.ndarray
    dt: float


def build_plant(sc: Scenario, vehicle: Vehicle | None = None, rate_hz: float | None = None,
                thrusters: bool = True, plant_vehicle: Vehicle | None = None) -> Plant:
    """The plant of scenario ``sc`` (its own vehicle file if ``[plant] vehicle`` names one).

    ``thrusters=False`` gives ideal actuators (no bank), as the paper assumes. ``plant_vehicle``: the plant's
    vehicle as an object (a campaign's perturbed model), instead of ``[plant] vehicle`` or ``vehicle``.
    """
    veh = vehicle or load_vehicle(sc.vehicle)
    if plant_vehicle is not None:
        pveh = plant_vehicle
    else:
        pveh = load_vehicle(sc.plant_vehicle) if sc.plant_vehicle else veh
    ref = reference_of(sc)
    if any(sc.current_ned_mps) and sc.plant_profile != "realistic":
        raise ConfigError(f"{sc.source}: disturbance.current_ned_mps: a current needs the plant's damping "
                          f"([plant] profile = \"realistic\"; the paper profile has none)")
    params = plant_params_of(pveh, sc.plant_profile, sc.plant_mass_scale, sc.current_ned_mps)
    bank = None
    if thrusters:
        if not pveh.thrusters:
            raise ConfigError(f"{pveh.source}: a plant with thrusters needs [[thrusters]] tables")
        bank = ThrusterBank(pveh.thrusters, thruster_gains_of(sc, pveh))
    if bank is not None and sc.initial.thrusters == "trim":
        # Already flying: the heave thrusters hold the net weight (level attitude at t = 0).
        bank.trim(hover_wrench(params.net_weight_N))
    return Plant(sc=sc, veh=pveh, params=params, bank=bank,
                 dist=Table2Disturbance(sc.disturbance_scale) if sc.disturbance == "table2" else None,
                 noise=NoiseModel(**vars(sc.noise)), rng=np.random.default_rng(sc.seed), ref=ref,
                 x=initial_state(sc, ref), dt=1.0 / float(rate_hz or sc.rate_hz))
