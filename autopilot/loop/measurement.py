"""The measurement the law uses, from the held samples: ``(η1, R, v1 = Rᵀ v_ned, v2)`` at one instant.

A slower attitude (ATTITUDE at 50 Hz, rates at 100 Hz) is brought forward from its own time to the newest
rate sample's time ``t_w`` with the mean of its rates and the newest ones (``attitude_at``); the NED velocity
is rotated into the body frame with that same attitude, so that ``R v1`` is the measured NED velocity. The
law needs that pairing: rotating the velocity with the attitude of the position sample's own time instead (a
body-frame hold) diverged at 25 Hz position on paper-helix (sample-and-hold of the offline simulator's
sensors), its yaw-rate demand moving ~200 rad/s per m/s of mismatch. Bringing the attitude forward, measured
in lockstep on paper-helix with ATTITUDE at 50 Hz: true error 0.0828 → 0.0807 m with position at 25 Hz,
0.0835 → 0.0855 m at 10 Hz (full rate 0.0808 m). The filter is told the position sample's time and
propagates it between samples (:mod:`autopilot.core.estimator`). Timestamps that differ by less than half a
millisecond (ATTITUDE's resolution) count as the same instant.
"""
from __future__ import annotations

from auv.wire import mavlink as codec
from autopilot.core.estimator import attitude_at

__all__ = ["measurement"]


def measurement(hold, pipeline, now_s: float):
    """``(η1, R, v1, v2)`` from ``hold`` (:class:`autopilot.loop.hold.SampleHold`) at loop time ``now_s``;
    tells ``pipeline.filter`` (if any) the position sample's time."""
    att = hold.best("attitude", now_s)
    pos = hold.best("position", now_s).sample
    rate = hold.best("rates", now_s).sample
    R = att.sample.R
    lead_s = rate.time_s - att.time_s
    if lead_s >= 5e-4:
        w = 0.5 * (att.sample.rate_body_radps + rate.rate_body_radps)
        R = attitude_at(R, w, min(lead_s, hold.limit_s("attitude", att.kind)))
    f = getattr(pipeline, "filter", None)
    if f is not None:
        f.eta1_time_s = pos.time_s
    return pos.pos_ned_m, R, codec.body_velocity(R, pos.vel_ned_mps), rate.rate_body_radps
