"""The loop's settings (:class:`RunnerConfig`) and its inputs: which messages provide what.

Used by the runner (:mod:`autopilot.loop.runner`), ``autopilot check`` (which
streams to look for) and replay (the recorded settings).
"""
from __future__ import annotations

from dataclasses import dataclass, field

from auv.wire.mavlink import mavlink2

__all__ = ["RunnerConfig", "GROUPS", "REQUIRED", "STREAMS", "DATA_STREAMS"]

GROUPS = {
    "attitude": ("ATTITUDE_QUATERNION", "ATTITUDE"),
    "position": ("LOCAL_POSITION_NED",),
    "rates": ("HIGHRES_IMU", "ATTITUDE_QUATERNION", "ATTITUDE", "SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3", "RAW_IMU"),
    "depth": ("SCALED_PRESSURE",),
}
"""Input groups and the messages that provide them, most preferred first."""
REQUIRED = ("attitude", "position", "rates")
STREAMS = ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "HIGHRES_IMU")
"""What the loop asks the vehicle for (at the loop rate)."""
DATA_STREAMS = (mavlink2.MAV_DATA_STREAM_EXTRA1, mavlink2.MAV_DATA_STREAM_POSITION, mavlink2.MAV_DATA_STREAM_RAW_SENSORS)
"""REQUEST_DATA_STREAM fallback: attitude, local position, IMU (ArduSub's grouping)."""


@dataclass
class RunnerConfig:
    """Loop settings (SI; ids are MAVLink system/component ids).

    Attributes
    ----------
    rate_hz : control rate.
    lockstep : one cycle per plant frame on a simulated clock (else realtime).
    stale_periods : default staleness limit of every input, in loop periods. Live, a sample is stamped
        when it arrives; 1.5 periods declares a dead stream stale at the latest at the third cycle after
        its last message, and tolerates one lost message when the deadlines are aligned to the frames.
        Raise it for a vehicle that streams slower than the loop rate.
    staleness_s : per-group overrides (s), groups of :data:`GROUPS`.
    recover, recover_cycles : FAILSAFE → ACTIVE when inputs resume, after this many good cycles.
    frame_timeout_s : lockstep: wall time without a new frame before FAILSAFE.
    exit_on_peer_loss : lockstep: stop the run after a frame timeout (once frames have come).
    duration_s : stop after this much reference time (None: until stopped).
    diverge_limit_m : stop when ‖η1 − η_path‖ exceeds this (None: never), as the offline simulator does.
    stop_on_fault : stop (counted as divergence) when the pipeline reports a fault, as the offline simulator does;
        otherwise a fault means FAILSAFE.
    command_delay_prior_s : live, the command-to-output delay assumed until the vehicle's output reports are
        matched (autopilot/loop/timing.py); lockstep assumes 0 (the plant steps on the answer).
    allow_unstable_gains : with ``gain_schedule = off``, fly gains the stability analysis calls unstable at the
        measured delay (else FAILSAFE, saying which gain to lower to what).
    schedule_apply_cycles : cycles from a schedule request to its application (the same in replay).
    timesync_interval_s : live, time between TIMESYNC requests.
    """

    rate_hz: float = 100.0
    lockstep: bool = False
    system_id: int = 255
    component_id: int = mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER
    vehicle_system: int = 1
    vehicle_component: int = 1
    stale_periods: float = 1.5
    staleness_s: dict = field(default_factory=dict)
    recover: bool = True
    recover_cycles: int = 5
    arm: bool = True
    duration_s: float | None = None
    frame_timeout_s: float = 1.0
    exit_on_peer_loss: bool = False
    max_datagrams_per_cycle: int = 2000
    request_retry_s: float = 2.0
    diverge_limit_m: float | None = None
    stop_on_fault: bool = False
    ref_origin: str = "vehicle"
    align_to_frames: bool = True
    align_margin_s: float = 0.001
    command_delay_prior_s: float = 0.02
    allow_unstable_gains: bool = False
    schedule_apply_cycles: int = 100
    timesync_interval_s: float = 0.5

    def __post_init__(self) -> None:
        if not 1.0 <= self.rate_hz <= 10000.0:
            raise ValueError(f"rate_hz must be in [1, 10000] (got {self.rate_hz})")
        if self.ref_origin not in ("vehicle", "start"):
            raise ValueError(f"ref_origin must be 'vehicle' or 'start' (got {self.ref_origin!r})")
        unknown = set(self.staleness_s) - set(GROUPS)
        if unknown:
            raise ValueError(f"staleness_s: unknown inputs {sorted(unknown)} (known: {', '.join(GROUPS)})")

    def staleness(self) -> dict[str, float]:
        d = {g: self.stale_periods / self.rate_hz for g in GROUPS}
        d["depth"] = max(d["depth"], 1.0)
        d.update(self.staleness_s)
        return d
