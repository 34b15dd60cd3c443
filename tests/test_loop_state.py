"""Mode machine and sample hold: pure, on explicit times."""
from dataclasses import dataclass

import pytest

from auv.wire.mavlink import SampleRejected
from autopilot.loop.hold import SampleHold
from autopilot.loop.state import Mode, StateMachine


@dataclass
class S:
    time_s: float
    value: float = 0.0


def test_wait_active_failsafe_recover():
    sm = StateMachine(recover=True, recover_cycles=3)
    assert sm.mode is Mode.WAIT_SENSORS
    assert sm.update(["position"]) is None and sm.mode is Mode.WAIT_SENSORS
    tr = sm.update([])
    assert tr.new is Mode.ACTIVE and tr.old is Mode.WAIT_SENSORS
    tr = sm.update(["position", "rates"])
    assert tr.new is Mode.FAILSAFE and "position" in tr.reason and "rates" in tr.reason
    assert sm.update([]) is None and sm.update([]) is None  # hold-off: 3 good cycles
    assert sm.update(["rates"]) is None  # a bad cycle restarts the count
    assert sm.update([]) is None and sm.update([]) is None
    assert sm.update([]).new is Mode.ACTIVE


def test_no_recovery_unless_configured():
    sm = StateMachine(recover=False)
    sm.update([])
    sm.update(["attitude"])
    for _ in range(100):
        assert sm.update([]) is None
    assert sm.mode is Mode.FAILSAFE


def test_fault_forces_failsafe():
    sm = StateMachine()
    sm.update([])
    tr = sm.update([], fault="pipeline fault: nonfinite_output")
    assert tr.new is Mode.FAILSAFE and "nonfinite" in tr.reason
    assert sm.fail("again") is None
    with pytest.raises(ValueError):
        StateMachine(recover_cycles=0)


def _hold(limit=0.025):
    return SampleHold({"attitude": ("Q", "E"), "position": ("P",)}, {"attitude": limit, "position": limit})


def test_hold_staleness_and_preference():
    h = _hold()
    assert h.missing(0.0) == ["attitude", "position"]
    h.put("E", S(1.0), stamp_s=1.0)
    h.put("P", S(1.0), stamp_s=1.0)
    assert h.missing(1.01) == [] and h.best("attitude", 1.01).kind == "E"
    h.put("Q", S(1.0), stamp_s=1.005)
    assert h.best("attitude", 1.01).kind == "Q"  # preferred while fresh
    assert h.best("attitude", 1.029).kind == "Q"
    assert h.missing(1.026) == ["position"]  # 26 ms > 25 ms
    assert h.best("attitude", 1.0301) is None  # Q is 25.1 ms old, E 30.1 ms
    assert h.missing(1.031) == ["attitude", "position"]


def test_hold_rejects_backwards_while_fresh_then_accepts_after_stale():
    h = _hold()
    h.put("P", S(10.0, 1.0), stamp_s=0.0)
    with pytest.raises(SampleRejected) as e:
        h.put("P", S(9.0, 2.0), stamp_s=0.01)
    assert e.value.reason == "time_backwards"
    assert h.get("P").sample.value == 1.0
    h.put("P", S(10.0, 3.0), stamp_s=0.011)  # equal time: accepted (a repeated frame)
    h.put("P", S(0.5, 4.0), stamp_s=0.1)  # held one stale (vehicle rebooted): accepted
    assert h.get("P").sample.value == 4.0


def test_hold_rejects_far_future_timestamps():
    h = _hold()
    with pytest.raises(SampleRejected) as e:
        h.put("P", S(100.0), stamp_s=0.0, vehicle_now_s=10.0)
    assert e.value.reason == "time_future"
    h.put("P", S(10.5), stamp_s=0.0, vehicle_now_s=10.0)


def test_hold_validates_its_configuration():
    with pytest.raises(ValueError):
        SampleHold({"a": ("X",)}, {"b": 1.0})
