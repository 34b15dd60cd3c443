"""The guidance in the offline closed loop (real plant, thrusters with their limits, disturbances, noise;
seeded), one short GUIDED run per vehicle: a go-to, a new target at 75° before the first is reached, arrival
within the acceptance radius and no saturation spike at the switch. Longer runs: tools/guidance_measure.py."""
import math

import numpy as np
import pytest

from auv.config import load_scenario, load_vehicle
from autopilot.guidance.modes import Guidance
from autopilot.sim.offline import simulate

# Measured (this test, seeded): arrival error (m), saturated fraction in the 2 s after the switch, overall, max true
# error to the reference (m): bluerov-helix 0.032, 0.0, 0.034, 0.083; paper-helix 0.031, 0.0, 0.0, 0.080.
MEASURED = {"bluerov-helix": (0.032, 0.0, 0.034, 0.083), "paper-helix": (0.031, 0.0, 0.0, 0.080)}


def run(scenario):
    veh = load_vehicle(load_scenario(scenario).vehicle)
    g = Guidance(veh.guidance)
    st = {}

    def hook(t, x, pipe):
        if "a" not in st and t >= 1.0:
            v = g(t)[1]
            psi = math.atan2(v[1], v[0])  # along the motion (the law does not regulate the heading)
            st["a"] = x[0:3] + 6.0 * np.array([math.cos(psi), math.sin(psi), 0.0])
            g.goto(t, st["a"])
        elif "a" in st and "b" not in st and t >= 8.0:
            v = g(t)[1]
            psi = math.atan2(v[1], v[0]) + math.radians(75.0)
            st["b"] = x[0:3] + 4.0 * np.array([math.cos(psi), math.sin(psi), 0.0])
            st["ts"] = t
            g.goto(t, st["b"])
            st["t_arrive"] = g._ref.t_arrive_s

    res = simulate(scenario, actuators="thrusters", guidance=g, hook=hook, duration_s=st.get("dur", 45.0))
    a = res.arrays
    assert res.diverged_at_s is None
    win = (a["t"] >= st["ts"]) & (a["t"] < st["ts"] + 2.0)
    near = (a["t"] >= st["t_arrive"] - 10.0) & (a["t"] <= st["t_arrive"] + 10.0)
    d = np.linalg.norm(a["eta1"][near] - st["b"], axis=1).min()
    return veh, st, float(d), float(a["saturated_any"][win].mean()), float(a["saturated_any"].mean()), \
        float(a["pos_err"].max())


@pytest.mark.parametrize("scenario", sorted(MEASURED))
def test_guided_switch_arrives_within_acceptance_without_a_saturation_spike(scenario):
    veh, st, d, sat_switch, sat_all, err = run(scenario)
    m_d, m_sw, m_all, m_err = MEASURED[scenario]
    assert st["t_arrive"] is not None and st["t_arrive"] < 35.0  # measured 28.4 s and 27.4 s
    assert d <= veh.guidance.acceptance_m and d <= 3 * m_d  # within the acceptance radius, and ×3 the measured
    assert sat_switch <= m_sw + 0.05  # no spike at the switch: at most 10 of its 200 periods (measured none)
    assert sat_all <= m_all + 0.05
    assert err <= m_err + 0.07  # about twice the law's floor M ρ1 / λ1 = 0.066 m (bluerov) above the measured
