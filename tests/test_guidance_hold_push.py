"""HOLD after a disturbance step: the vehicle pushed at 0.3 m/s in surge comes back onto its loiter and stays
within the loiter's diameter of where it engaged (offline, bluerov-helix's vehicle, gains, disturbances and noise,
through the thrusters; seeded).

Measured (this test's run, 80 s): true error to the reference 0.082 m before the push (the engage transient),
0.109 m at most after it, 0.067 m at most from 20 s after it; at most 1.993 m from the engage point (the loiter's
diameter is 2 m). Bounds: those values plus the margins stated at each assert. The oracle of the radius is the
plant's true position against the first true position, not the guidance's reference.
"""
from __future__ import annotations

import numpy as np

from auv.config import load_scenario, load_vehicle
from autopilot.guidance.modes import Guidance, Mode
from autopilot.sim.offline import simulate

PUSH_AT_S, SURGE_MPS = 20.0, 0.3


def test_hold_after_a_surge_push_comes_back_and_stays_within_the_loiter():
    veh = load_vehicle(load_scenario("bluerov-helix").vehicle)
    g = Guidance(veh.guidance)
    st: dict = {}

    def hook(t, x, pipe):
        if "p0" not in st:
            st["p0"] = x[0:3].copy()
        if "push" not in st and t >= PUSH_AT_S:
            x[7] += SURGE_MPS  # body surge velocity of the true state
            st["push"] = t

    res = simulate("bluerov-helix", actuators="thrusters", guidance=g, hook=hook, duration_s=80.0)
    assert res.diverged_at_s is None
    assert g.mode is Mode.HOLD
    a = res.arrays
    after = a["t"] >= st["push"]
    late = a["t"] >= st["push"] + 20.0
    assert a["pos_err"][after].max() < 0.15  # measured 0.109 m; +0.04 m
    assert a["pos_err"][late].max() < 0.085  # measured 0.067 m; +0.018 m (the law's floor is 0.066 m)
    dist = np.linalg.norm(a["eta1"] - st["p0"], axis=1)
    assert dist.max() < 2.0 * veh.guidance.loiter_radius_m + 0.1  # measured 1.993 m: the diameter + tracking
