"""Flights from a ground station, end to end: ``autopilot run --gcs`` and the HIL plant as processes in lockstep,
a pymavlink ground station on the ``--gcs`` endpoint (tests/test_gcs_harness.py), the plant's truth log as the
oracle (the true state at every frame, not what the autopilot believes), thrusters with their limits.

* A mission on the bluerov and the paper vehicles: two waypoints with their own acceptance radii (0.5 m with a
  1 s hold, then 1 m after a turn), flown to the end. Each waypoint gets one MISSION_ITEM_REACHED, in order;
  when it arrives the vehicle (truth, at the last frame the plant sent before it) is within the acceptance
  radius plus what the measurement noise allows (the executor judges the *measured* position: see
  ``REACH_NOISE_SIGMAS``); the next leg starts no earlier than the hold; at the end we announce HOLD.
  bluerov gets the mission from ``--mission FILE --auto`` (a QGC WPL 110 file, flown from the engage), paper
  over the mission protocol once ACTIVE, then AUTO by DO_SET_MODE.
* GUIDED 20 m ahead, and a new target 10 m away at 75° to starboard when the reference is half-way: the
  fraction of frames with a thruster at its limit, and the largest command, in the 2 s after the switch.

Plant time is placed by the ground station's arrival times against the plant's ``sent_ns`` (both
CLOCK_MONOTONIC): :func:`tests.test_gcs_harness.frame_at`.
"""
from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from auv.wire.mavlink import mavlink2 as M
from tests.test_gcs_harness import (AUTO, HOLD, ROOT, Flight, closest, distance, frame_at, guided_switch, saturated,
                                    switch_figures, wpl_text)

L = M.MAV_FRAME_LOCAL_NED
NAN = float("nan")
START = {"bluerov-helix": (10.0, 0.0, 0.0), "paper-helix": (30.0, 0.0, 0.0)}
"""Where each scenario's helix starts (its TOML: radius about the origin, phase 0), the vehicle on it, going
west (direction −1) at 0.2 m/s (bluerov) and 0.31 m/s (paper)."""
REACH_NOISE_SIGMAS = 3.0
"""A waypoint is reached when the *measured* position first comes within its radius: with position noise σ per
axis, the first such sample is the most favourable one, so the true distance then exceeds the radius by about
a σ. Measured on bluerov-helix (σ 0.02 m): +0.014 m and +0.026 m beyond the radius (0.5 m, 1 m); paper-helix (no
noise): 0.005 and 0.003 m inside; in two more runs bluerov +0.019 and +0.007 m, paper 0.000 m. Allowed: 3 σ
(0.06 m), plus LAG_M."""
LAG_M = 0.01
"""The ground station hears MISSION_ITEM_REACHED at most a few frames after the frame it was decided on (the
plant may already have sent the next one): 2 frames × 0.5 m/s × 0.01 s."""
MISSION_SAT_MAX = 0.02
"""Fraction of the mission's frames with a thruster command at its limit. Measured: bluerov 0.0 %, paper
0.28–0.33 % (the engage transient). Allowed: 2 % (6× paper's)."""


def _noise_sigma(scenario: str) -> float:
    sc = tomllib.loads((ROOT / "auv" / "config" / "scenarios" / f"{scenario}.toml").read_text())
    return float(sc.get("noise", {}).get("position_m", 0.0))


def _mission(scenario: str):
    n, e, d = START[scenario]
    return [(0, L, 16, 0, 0, 0, 0, 0, 0, 0),
            (1, L, 178, 1, 0.5, -1, 0, 0, 0, 0),  # DO_CHANGE_SPEED 0.5 m/s (the vehicles' maximum)
            (2, L, 16, 1.0, 0.5, 0, NAN, n, e - 4.0, d + 0.5),  # 4 m ahead, 0.5 m deeper; hold 1 s, radius 0.5 m
            (3, L, 16, 0.0, 1.0, 0, NAN, n - 2.5, e - 6.5, d + 1.0)]  # a turn to port; radius 1 m


@pytest.mark.parametrize("scenario, duration_s, by_protocol, realtime", [
    ("bluerov-helix", 28.0, False, False),
    ("paper-helix", 33.0, True, False),
    pytest.param("bluerov-helix", 30.0, True, True, marks=[pytest.mark.slow, pytest.mark.realtime]),
])
def test_a_mission_is_flown_through_its_waypoints(tmp_path, scenario, duration_s, by_protocol, realtime):
    """Measured (lockstep, plant time): bluerov (AUTO at the engage) reached item 2 at 10.5 s and item 3 at
    21.3 s, done (HOLD) at 24.4 s; paper (AUTO by the protocol at 3.9 s: the upload waits for ACTIVE and the
    ground station's turn) at 11.7 s and 23.4 s, done at 27.1 s. The durations leave 3.6 s and 5.9 s after
    that. Wall: 5–13 s each on 2 shared cores. Real time (slow): both paced by the wall clock, the plant's
    sensors 20 ms late (``--latency-ms 20``), AUTO by the protocol; the same bounds."""
    items = _mission(scenario)
    ap_args = ()
    if not by_protocol:
        (tmp_path / "m.waypoints").write_text(wpl_text(items))
        ap_args = ("--mission", tmp_path / "m.waypoints", "--auto")
    f = Flight(tmp_path, scenario, duration_s, ap_args=ap_args, realtime=realtime, latency_ms=20.0 if realtime else 0)
    try:
        st = f.station
        st.connect()
        t_auto_ns = None
        if by_protocol:
            ack, _ = st.upload(items)
            assert ack.type == M.MAV_MISSION_ACCEPTED
            assert st.set_mode(AUTO).result == M.MAV_RESULT_ACCEPTED
            t_auto_ns = st.log[-1][0]  # the ACK's arrival
        rc = f.finish()
    finally:
        f.close()
    assert rc == 0, f.stderr()[-2000:]
    truth, _ = f.truth()

    # AUTO tells which item it flies at once (MISSION_CURRENT of the first waypoint): measured 0.01 s of plant
    # time after the engage (--auto) and after the ACK; allowed 0.1 s
    (t_cur, cur), = st.of("MISSION_CURRENT")[:1]
    t0 = 0.0 if t_auto_ns is None else truth["t"][frame_at(truth, t_auto_ns)]
    assert cur.seq == 2 and truth["t"][frame_at(truth, t_cur)] - t0 <= 0.1
    reached = st.of("MISSION_ITEM_REACHED")
    assert [m.seq for _, m in reached] == [2, 3], f.stderr()[-2000:]
    allow = REACH_NOISE_SIGMAS * _noise_sigma(scenario) + LAG_M
    frames = []
    for t_ns, m in reached:
        it = items[m.seq]
        k = frame_at(truth, t_ns)
        frames.append(k)
        radius, point = it[4], it[7:10]
        assert distance(truth, k, point) <= radius + allow, (m.seq, distance(truth, k, point), radius)
        assert closest(truth, point)[1] <= radius  # and the vehicle does go inside the sphere
    # the hold: the next leg begins (MISSION_CURRENT 3) no earlier than 1 s of plant time after reaching item 2
    t_reach2 = truth["t"][frames[0]]
    cur3 = [t for t, m in st.of("MISSION_CURRENT") if m.seq == 3]
    assert cur3 and truth["t"][frame_at(truth, cur3[0])] >= t_reach2 + items[2][3] - 0.02
    # at the end: HOLD, told in our HEARTBEAT
    last_hb = [m for t, m in st.of("HEARTBEAT") if m.get_srcComponent() == 191][-1]
    assert last_hb.custom_mode == HOLD
    assert saturated(truth).mean() <= MISSION_SAT_MAX


SWITCH_SAT_MAX = 0.05
"""Fraction of the 200 frames after the mid-way switch with a thruster at its limit. Measured (bluerov-helix):
0 % in 6 lockstep runs and 1 real-time run (20 ms sensor latency), and 0 % in the 2 s before
(``python tools/gcs_figures.py --only bluerov-lockstep --what guided --repeat 4``). Allowed: 5 % (10 frames):
a spike that long would be a step in the reference."""
SWITCH_PEAK_RISE_MAX = 0.15
"""The largest |command| (normalised) in the 2 s after the switch minus that in the 2 s before. Measured:
+0.038 … +0.039 in lockstep (0.792 → 0.830/0.831, 6 runs), +0.034 in real time (0.825 → 0.859). Allowed: +0.15
(about 4×)."""


def test_guided_to_a_target_and_a_new_one_half_way_without_a_saturation_spike(tmp_path):
    f = Flight(tmp_path, "bluerov-helix", 29.0)
    try:
        st = f.station
        st.connect()
        g = guided_switch(st)
        rc = f.finish()
    finally:
        f.close()
    assert rc == 0, f.stderr()[-2000:]
    truth, _ = f.truth()
    fig = switch_figures(truth, g["t_ns"][1])
    assert fig["complete"], "the run ended before 2 s after the switch"
    assert fig["sat_after"] <= SWITCH_SAT_MAX, fig
    assert fig["peak_after"] - fig["peak_before"] <= SWITCH_PEAK_RISE_MAX, fig
    # the new target is flown: the reference heads more towards it at the end than at the switch (measured: the
    # cosine of the angle between its velocity and the bearing to the target 0.26 → 0.43 in the ~3 s left, the
    # turn limited by the 0.1 m/s² acceleration at 0.5 m/s; allowed: a rise of 0.05)
    b = g["b"]

    def towards(m):
        to = b[:2] - np.array([m.x, m.y])
        return float(np.dot([m.vx, m.vy], to) / (np.linalg.norm(to) * math.hypot(m.vx, m.vy)))
    refs = st.of("POSITION_TARGET_LOCAL_NED")
    at_switch = [m for t, m in refs if t <= g["t_ns"][1]][-1]
    assert towards(refs[-1][1]) > towards(at_switch) + 0.05, (towards(at_switch), towards(refs[-1][1]))
