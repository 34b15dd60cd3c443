"""Dead gyros: a rate sensor whose three axes read exactly zero for a stated time. Pure (the samples' own times).

A live gyro never reads exactly zero on all three axes for long: its noise alone moves
the last digit (float messages), and even an int16 mrad/s message of a vehicle still on
a bench reads 0 on all three axes at once only now and then (the ArduSub bench log in
``tests/data/real-logs``: RAW_IMU has x = 0 in 13 % of its samples, y and z never, all
three never; ATTITUDE's float rates are never exactly 0). A sensor that is off, unplugged
or absent does: ArduSub streams SCALED_IMU2 as all zeros on a vehicle without a second
IMU (both real ArduSub logs).

:class:`LivenessCheck` watches the kinds of :data:`GYRO_KINDS`. A kind whose gyro has
been exactly (0, 0, 0) for at least ``stuck_s`` of its own time (``sample.time_s``) and
``min_samples`` samples in a row is *dead*: from then on :meth:`LivenessCheck.check`
raises :class:`~auv.wire.mavlink.SampleRejected` (``"dead_sensor"``) for each of its
samples until one is non-zero (it is live again at once). The runner counts these as
``rejected_dead_sensor`` and never holds them, so the rates group falls back to its next
provider or, with none fresh, goes stale (FAILSAFE by the staleness path).

Dead after alive is a fault, dead from the start is an absence. A kind that has given a
non-zero reading and then dies is in :meth:`LivenessCheck.missing` (the runner adds it
to the missing inputs: FAILSAFE while it is dead, even if another kind still provides
rates: a sensor failed in flight). A kind that has never read anything but zero (the
SCALED_IMU2 above) is only rejected and counted: it never was an input.

``stuck_s`` = 0.5 s: long enough that a live int16 gyro at rest is not taken for dead
(it would need 50 all-zero readings in a row at 100 Hz, three at 2 Hz with
``min_samples``), short enough that the law has flown on zero rates for at most half a
second, well inside the slowest attitude dynamics of a BlueROV2-class vehicle (seconds).
``min_samples`` = 3: a slow stream (ArduSub sends RAW_IMU at 2 Hz by default) is not
declared dead on two readings.

Not checked: ATTITUDE and ATTITUDE_QUATERNION. Their rates are the vehicle estimator's
output, not a sensor's, and the message also carries the attitude, which would be lost
with it; a noise-free simulator holding a vehicle still (the HIL plant with a scenario
without disturbances, before the first command) reports exactly zero there, as it does in
HIGHRES_IMU: that one is then rejected as dead-from-the-start, and the rates come from
the attitude messages (the same values) until the vehicle moves.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable

from auv.wire.mavlink import SampleRejected

__all__ = ["GYRO_KINDS", "STUCK_S", "MIN_SAMPLES", "LivenessCheck", "KindLiveness"]

GYRO_KINDS = ("HIGHRES_IMU", "RAW_IMU", "SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3")
"""The messages whose ``rate_body_radps`` is a gyro's reading (see the module docstring for the others)."""
STUCK_S = 0.5  #: all-zero time (s, the samples' own clock) after which a gyro is dead
MIN_SAMPLES = 3  #: and at least this many all-zero samples in a row


@dataclass
class KindLiveness:
    """One kind: the current run of all-zero readings and what it has been."""

    zero_since_s: float | None = None  # time of the first all-zero sample of the current run
    zero_samples: int = 0
    alive_once: bool = False  # has given a non-zero reading
    dead: bool = False


class LivenessCheck:
    """Parameters
    ----------
    kinds : the message kinds to watch (default :data:`GYRO_KINDS`); others pass unchecked.
    stuck_s, min_samples : the dead rule (see the module docstring).
    """

    def __init__(self, kinds: Iterable[str] = GYRO_KINDS, stuck_s: float = STUCK_S, min_samples: int = MIN_SAMPLES):
        if not stuck_s >= 0.0 or min_samples < 1:
            raise ValueError(f"stuck_s must be >= 0 and min_samples >= 1 (got {stuck_s}, {min_samples})")
        self.stuck_s = float(stuck_s)
        self.min_samples = int(min_samples)
        self.kinds: dict[str, KindLiveness] = {k: KindLiveness() for k in kinds}

    def check(self, kind: str, sample: Any) -> None:
        """Take one decoded sample (with ``time_s`` and ``rate_body_radps``) of ``kind``.

        Raises
        ------
        SampleRejected
            ``reason`` ``"dead_sensor"`` while ``kind`` is dead (this sample included, when it is the one that
            completes the rule).
        """
        st = self.kinds.get(kind)
        if st is None:
            return
        r = sample.rate_body_radps
        t = sample.time_s
        if r[0] != 0.0 or r[1] != 0.0 or r[2] != 0.0:
            st.zero_since_s, st.zero_samples, st.alive_once, st.dead = None, 0, True, False
            return
        if st.zero_since_s is None or t < st.zero_since_s:  # a new run (or the vehicle's clock restarted)
            st.zero_since_s, st.zero_samples = t, 0
        st.zero_samples += 1
        if st.zero_samples >= self.min_samples and t - st.zero_since_s >= self.stuck_s:
            st.dead = True
        if st.dead:
            raise SampleRejected("dead_sensor", f"{kind}: gyro exactly 0 on all three axes for "
                                 f"{t - st.zero_since_s:.3g} s ({st.zero_samples} samples; dead after "
                                 f"{self.stuck_s:g} s)")

    def dead(self) -> list[str]:
        """The kinds dead now (never-alive ones included)."""
        return [k for k, st in self.kinds.items() if st.dead]

    def missing(self) -> list[str]:
        """The kinds that have read non-zero and are dead now, as the runner's missing inputs (FAILSAFE)."""
        return [f"{k} (gyro dead: exactly 0 for >= {self.stuck_s:g} s)" for k, st in self.kinds.items()
                if st.dead and st.alive_once]
