"""The loop's settings (:class:`RunnerConfig`) and its inputs: which messages provide what.

Used by the runner (:mod:`autopilot.loop.runner`), ``autopilot check`` (which
streams to look for) and replay (the recorded settings).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from auv.wire.mavlink import mavlink2
from autopilot.loop.hold import INTERVAL_WINDOW, SampleHold

__all__ = ["RunnerConfig", "GROUPS", "REQUIRED", "STREAMS", "DATA_STREAMS", "DEFAULT_STALE_PERIODS",
           "STALENESS_RULE"]

GROUPS = {
    "attitude": ("ATTITUDE_QUATERNION", "ATTITUDE"),
    "position": ("LOCAL_POSITION_NED",),
    "rates": ("HIGHRES_IMU", "ATTITUDE_QUATERNION", "ATTITUDE", "SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3", "RAW_IMU"),
    "depth": ("SCALED_PRESSURE2", "SCALED_PRESSURE"),
}
"""Input groups and the messages that provide them, most preferred first. Depth: a BlueROV2's external depth
sensor (Bar30) is ArduSub's second barometer, SCALED_PRESSURE2; SCALED_PRESSURE is then the one inside the
enclosure (about 1 atm: 0 m). The HIL plant sends SCALED_PRESSURE."""
REQUIRED = ("attitude", "position", "rates")
STREAMS = ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "HIGHRES_IMU")
"""What the loop asks the vehicle for (at the loop rate)."""
DATA_STREAMS = (mavlink2.MAV_DATA_STREAM_EXTRA1, mavlink2.MAV_DATA_STREAM_POSITION, mavlink2.MAV_DATA_STREAM_RAW_SENSORS)
"""REQUEST_DATA_STREAM fallback: attitude, local position, IMU (ArduSub's grouping)."""
DEFAULT_STALE_PERIODS = 1.5
"""The floor of every measured staleness limit, in loop periods (depth: at least 1 s)."""


@dataclass
class RunnerConfig:
    """Loop settings (SI; ids are MAVLink system/component ids).

    Attributes
    ----------
    rate_hz : control rate.
    lockstep : one cycle per plant frame on a simulated clock (else realtime).
    stale_periods : None (default) or a number. None: each input's staleness limit comes from its
        stream's measured interval (:data:`STALENESS_RULE`, :mod:`autopilot.loop.hold`). A number: the
        explicit override, a fixed limit of that many loop periods for every input (the rule before the
        measured one: 1.5 periods declares a dead stream stale at the third cycle after its last message,
        and flaps the loop on any stream slower than the loop rate). Live, a sample is stamped when it
        arrives; in lockstep with its own time.
    stale_intervals : ``k`` of the measured rule: an input is stale ``k`` median intervals after its
        newest sample. 2.5: one lost message and half an interval of arrival jitter pass; a stream that
        stops gives FAILSAFE 2.5 intervals after its last sample, at the next cycle (at the loop rate:
        the third cycle without it, neutral commands within three periods, as with the fixed limit);
        the same factor as the input audit's for slow inputs (:mod:`autopilot.logs.audit`).
    stale_max_s : the most a measured limit may be (s): a stream slower than ``stale_intervals /
        stale_max_s`` Hz is stale between its samples (not one to fly on).
    stale_spread_floor_s, stale_spread_max_s : live, the measured limit is ``k`` intervals plus the stream's
        arrival spread ``J`` (the longest arrival gap beyond the median interval in the last minute;
        :mod:`autopilot.loop.hold`), at least the floor and at most the max (s). Measured: through MAVProxy
        1.8.75, with the HIL plant and the loop on the same 2-core machine, the 100 Hz streams went quiet for
        up to 83 ms every 15 s, messages lost in the gap: with the limit of 2.5 intervals alone, 7 FAILSAFEs
        in 60 s of bluerov-helix; with ``J`` learnt (the arrivals of that run replayed into the hold), the
        first gap only. No floor by default: until a link has shown a gap, a stream that stops is stale
        2.5 intervals after its last sample (neutral commands within three periods at the loop rate), and
        the most a link's own gaps can add is 250 ms: a second run through MAVProxy went quiet for 175–188 ms
        every 15 s, and autopilots hold an input that long themselves (PX4 flies the last manual setpoint for
        COM_RC_LOSS_T = 0.5 s by default). A floor of 50 ms would have avoided the first FAILSAFE too, at the
        cost of a 100 Hz stream that stops being stale after 75 ms on every link. A cycle flown through such
        a gap (its sample older than ``stale_intervals`` intervals) is counted (``coast_cycles``) and its age
        is not fed to the delay estimate: fed, those ages raised the measured delay through MAVProxy from
        56 to 197 ms, and the gain schedule's work for it (seconds of CPU at 0.3 s) took the CPU the router
        needed. In lockstep (samples stamped with their own time) neither applies.
    interval_guess_s : a stream's interval until its first one is measured (s; 0.25 s, a 4 Hz DVL: the
        loop can go ACTIVE on the first sample of every input, as the offline simulator starts).
    staleness_s : per-group overrides (s), groups of :data:`GROUPS`: fixed limits, under either rule.
    recover, recover_s, recover_cycles : FAILSAFE → ACTIVE when the inputs are healthy again, after
        ``recover_s`` of consecutive good cycles (1 s: a DVL that regains bottom lock for one fix, or a link
        that hiccups, does not re-engage and drop out again; ``recover_cycles`` overrides it in cycles). The
        re-engage starts clean (:meth:`autopilot.pipeline.ControlPipeline.reengage`).
    frame_timeout_s : lockstep: wall time without a new frame before FAILSAFE.
    exit_on_peer_loss : lockstep: stop the run after a frame timeout (once frames have come).
    duration_s : stop after this much time (None: until stopped), counted on ``duration_clock``:
        ``"reference"`` (the reference time: the HIL plant's clock or since the first ACTIVE cycle) or
        ``"wall"`` (the loop clock since the run started: a real vehicle, whose clock since boot says nothing).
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
    stale_periods: float | None = None
    stale_intervals: float = 2.5
    stale_max_s: float = 1.0
    stale_spread_floor_s: float = 0.0
    stale_spread_max_s: float = 0.25
    interval_guess_s: float = 0.25
    staleness_s: dict = field(default_factory=dict)
    recover: bool = True
    recover_cycles: int | None = None
    recover_s: float = 1.0
    arm: bool = True
    duration_s: float | None = None
    duration_clock: str = "reference"
    frame_timeout_s: float = 1.0
    exit_on_peer_loss: bool = False
    max_datagrams_per_cycle: int = 2000
    request_retry_s: float = 2.0
    diverge_limit_m: float | None = None
    stop_on_fault: bool = False
    ref_origin: str = "vehicle"
    align_to_frames: bool = True
    align_margin_s: float = 0.001
    command_delay_prior_s: float = 0.01
    allow_unstable_gains: bool = False
    schedule_apply_cycles: int = 100
    timesync_interval_s: float = 0.5

    def __post_init__(self) -> None:
        if not 1.0 <= self.rate_hz <= 10000.0:
            raise ValueError(f"rate_hz must be in [1, 10000] (got {self.rate_hz})")
        if self.duration_clock not in ("reference", "wall"):
            raise ValueError(f"duration_clock must be 'reference' or 'wall' (got {self.duration_clock!r})")
        if not self.recover_s > 0.0 or (self.recover_cycles is not None and self.recover_cycles < 1):
            raise ValueError(f"recover_s must be > 0 and recover_cycles >= 1 (got {self.recover_s}, "
                             f"{self.recover_cycles})")
        if self.ref_origin not in ("vehicle", "start"):
            raise ValueError(f"ref_origin must be 'vehicle' or 'start' (got {self.ref_origin!r})")
        if self.stale_periods is not None and not self.stale_periods > 0.0:
            raise ValueError(f"stale_periods must be > 0 or None (got {self.stale_periods})")
        if not (self.stale_intervals >= 1.0 and self.stale_max_s > 0.0 and self.interval_guess_s > 0.0):
            raise ValueError(f"stale_intervals must be >= 1, stale_max_s and interval_guess_s > 0 "
                             f"(got {self.stale_intervals}, {self.stale_max_s}, {self.interval_guess_s})")
        if not 0.0 <= self.stale_spread_floor_s <= self.stale_spread_max_s:
            raise ValueError(f"need 0 <= stale_spread_floor_s <= stale_spread_max_s (got {self.stale_spread_floor_s}, "
                             f"{self.stale_spread_max_s})")
        unknown = set(self.staleness_s) - set(GROUPS)
        if unknown:
            raise ValueError(f"staleness_s: unknown inputs {sorted(unknown)} (known: {', '.join(GROUPS)})")

    def recover_cycles_at_rate(self) -> int:
        """Good cycles before FAILSAFE → ACTIVE: ``recover_cycles``, else ``recover_s`` at the loop rate."""
        if self.recover_cycles is not None:
            return int(self.recover_cycles)
        return max(1, math.ceil(self.recover_s * self.rate_hz - 1e-9))

    def staleness(self) -> dict[str, float]:
        """Group → fixed limit (s) or, for the groups of :meth:`stale_intervals_of`, the floor of the measured one."""
        d = {g: (DEFAULT_STALE_PERIODS if self.stale_periods is None else self.stale_periods) / self.rate_hz
             for g in GROUPS}
        d["depth"] = max(d["depth"], 1.0)
        d.update(self.staleness_s)
        return d

    def stale_intervals_of(self) -> dict[str, float]:
        """Group → ``k`` for the groups whose limit is ``k`` measured intervals (none with ``stale_periods`` set)."""
        if self.stale_periods is not None:
            return {}
        return {g: self.stale_intervals for g in GROUPS if g not in self.staleness_s}

    def sample_hold(self) -> SampleHold:
        """The loop's :class:`~autopilot.loop.hold.SampleHold` for these settings."""
        live = not self.lockstep  # in lockstep a sample is stamped with its own time: no spread to measure
        return SampleHold(GROUPS, self.staleness(), required=REQUIRED, stale_intervals=self.stale_intervals_of(),
                          interval_guess_s=self.interval_guess_s, max_stale_s=self.stale_max_s,
                          spread_floor_s=self.stale_spread_floor_s if live else 0.0,
                          max_spread_s=self.stale_spread_max_s if live else 0.0)


_D = RunnerConfig()
STALENESS_RULE = (f"an input is stale when its newest sample is older than {_D.stale_intervals:g} of its stream's "
                  f"intervals (the median of the last {INTERVAL_WINDOW}, in the vehicle's timestamps; "
                  f"{_D.interval_guess_s:g} s until the first is measured), at least {DEFAULT_STALE_PERIODS:g} loop "
                  f"periods and at most {_D.stale_max_s:g} s (depth: 1 s); live, plus the stream's arrival spread "
                  f"(its longest gap beyond the median interval in the last minute, at most "
                  f"{1e3 * _D.stale_spread_max_s:g} ms); "
                  f"--stale-periods N fixes every limit at N loop periods instead")
"""The staleness rule in words, with the defaults of :class:`RunnerConfig` (``autopilot run --help``, the docs)."""
del _D
