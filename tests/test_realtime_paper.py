"""paper-helix through the thrusters and the timing kicks of a real-time link (offline, seeded).

What ``autopilot run`` against ``hil-plant --mode realtime`` does to the loop, reproduced in one process on a
simulated clock (docs/design.md §8.7): the plant sub-steps at 1 kHz, each command acts 2 ms after its sample
(the loopback link), and one of two kicks:

* ``untrimmed``: the lag model starts at 0 N while the plant holds its trimmed thrust (real time, ``autopilot
  run`` tells the pipeline no initial thrust; the plant holds the trim until armed);
* ``stale``: 10 % of the periods (seeded) the law gets the sample one period old (its frame came after the
  cycle's deadline).

The shipped law (the deadbeat lag inverse, the schedule's margin at the measured delay only) falls into a
saturated yaw spin from both and never leaves it (measured, 20 s: 2.3 m and 1.9 m, saturated 93 % and 77 % of
the last half; stale with seeds 1, 2, 3: 1.7, 1.3, 0.11 m): an open defect, a strict xfail here. The candidate of
docs/design.md §8.7 (``[controller] lag_inverse = 0.3``, ``late_sample_s = 0.01``) flies both at 0.080 and
0.081 m, saturated 0 and 5 % (seeds 1-3: 0.080-0.081 m), as without a kick (0.080 m); it is not the shipped
default because it loses a 50 N·m step moment (test_attitude_hold.py: 40° of tilt). The bound, 0.1 m and 20 %
saturated, leaves a margin of 1.2 over the worst measured error.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from auv.config import load_scenario, load_vehicle
from autopilot.pipeline import ControlPipeline
from hil_plant.physics.build import build_plant
from hil_plant.physics.dynamics import rk4_step
from hil_plant.physics.sensors import measure

SUBSTEPS = 10  # the real-time plant's 1 kHz at 100 Hz
COMMAND_AFTER = 2  # sub-steps between the sample and the command acting (2 ms: loopback, measured 1.5-3 ms)
DURATION_S = 20.0
BOUND_M = 0.1
"""Max true position error over the last half (m): measured 0.080 (untrimmed) and 0.081 (stale), margin 1.2."""
BOUND_SATURATED = 0.2
"""Saturated fraction of the last half's periods: measured 0.00 and 0.05."""
CANDIDATE = {"lag_inverse": 0.3, "late_sample_s": 0.01}
"""docs/design.md §8.7: the softer lag inverse and the schedule's margin through one late period."""


def _fly(sc, kick: str, seed: int = 0) -> tuple[float, float]:
    """(max true position error over the last half (m), saturated fraction of the last half's periods)."""
    veh = load_vehicle(sc.vehicle)
    dt = 1.0 / sc.rate_hz
    h = dt / SUBSTEPS
    pipe = ControlPipeline(veh, sc, "mlnn", dt, actuators="thrusters", loop_delay_s=COMMAND_AFTER * h,
                           loop_delay_spread_s=0.001)  # what the real-time loop measures on loopback
    plant = build_plant(sc, veh, sc.rate_hz, thrusters=True)
    bank, x = plant.bank, plant.x
    if kick != "untrimmed":
        pipe.set_thrust_state(bank.thrust_N)  # the plant starts trimmed: the lag model knows (lockstep, offline)
    rng = np.random.default_rng(seed)
    n = int(round(DURATION_S / dt))
    pos_err, sat = np.zeros(n), np.zeros(n, bool)
    prev = x.copy()  # the state one period ago: a stale sample
    for k in range(n):
        t = k * dt
        stale = kick == "stale" and rng.random() < 0.1
        m = measure(prev if stale else x, plant.noise, plant.rng)
        out = pipe.step(t, m.eta1, m.R, m.v1, m.v2)
        pos_err[k] = math.dist(x[0:3], pipe.path(t)[0])
        if out.fault is not None or not pos_err[k] < 50.0:
            pos_err[k:] = math.inf
            break
        sat[k] = bool(out.saturated.any())
        prev = x.copy()
        try:
            for j in range(SUBSTEPS):
                if j == COMMAND_AFTER:
                    bank.set_thrust(out.thrust_N)
                x = rk4_step(x, bank.step(h), t + j * h, h, plant.params, plant.dist)
        except (ValueError, ZeroDivisionError, OverflowError, FloatingPointError):
            pos_err[k:] = math.inf
            break
    half = n // 2
    return float(np.max(pos_err[half:])), float(np.mean(sat[half:]))


@pytest.mark.parametrize("kick", ["untrimmed", "stale"])
def test_the_candidate_survives_the_kick(kick):
    err, saturated = _fly(dataclasses.replace(load_scenario("paper-helix"), **CANDIDATE), kick)
    assert err <= BOUND_M, f"{kick}: {err:.3f} m"
    assert saturated <= BOUND_SATURATED, f"{kick}: saturated {saturated:.2f}"


def test_the_candidate_flies_like_the_shipped_law_without_a_kick():
    """No kick: the candidate's error is the shipped law's (both 0.080 m; 1 % apart allowed)."""
    shipped, _ = _fly(load_scenario("paper-helix"), "none")
    candidate, _ = _fly(dataclasses.replace(load_scenario("paper-helix"), **CANDIDATE), "none")
    assert candidate <= BOUND_M and candidate == pytest.approx(shipped, rel=0.01)


@pytest.mark.xfail(strict=True, reason="open defect: the shipped paper-helix law spins after a timing kick "
                                       "(docs/design.md §8.7)")
@pytest.mark.parametrize("kick", ["untrimmed", "stale"])
def test_the_shipped_law_survives_the_kick(kick):
    err, saturated = _fly(load_scenario("paper-helix"), kick)
    assert err <= BOUND_M and saturated <= BOUND_SATURATED, f"{kick}: {err:.3f} m, saturated {saturated:.2f}"
