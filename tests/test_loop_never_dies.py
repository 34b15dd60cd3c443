"""A loop that never dies: an exception in any stage gives neutral thrust, FAILSAFE and a STATUSTEXT
naming it, and the loop goes on; a link error reconnects with back-off; recovery re-engages clean; an
operator hold is obeyed with or without the safety monitor. Simulated clock, in-memory link."""
import numpy as np
import pytest

from auv.wire import mavlink as codec
from auv.wire.mavlink import mavlink2
from autopilot.io.mavlink_link import FakeLink, LinkIOError
from autopilot.loop.state import Mode
from autopilot.safety.operator import OperatorGate
from tests.test_autopilot_bad_input import make_runner, sent_controls, step


def texts(link):
    return [m.text for m in link.sent_of("STATUSTEXT")]


class Boom(RuntimeError):
    pass


def _raise_once(obj, name, when):
    """Make ``obj.name`` raise :class:`Boom` on the calls for which ``when(n)`` is true (n counts calls)."""
    real = getattr(obj, name)
    calls = {"n": 0}

    def wrapped(*a, **kw):
        calls["n"] += 1
        if when(calls["n"]):
            raise Boom(f"injected into {name}")
        return real(*a, **kw)

    setattr(obj, name, wrapped)
    return calls


STAGES = [  # (what to break, attribute) — each stage of a cycle, the pipeline's parts outside its own try
    ("pipeline", "step"), ("allocator", "allocate"), ("lag", "step"), ("route", "command"), ("log", "record_step"),
    ("timing", "cycle"), ("hold", "put"),
]


@pytest.mark.parametrize("owner, name", STAGES)
def test_an_exception_in_any_stage_is_neutral_failsafe_and_the_loop_goes_on(owner, name):
    runner, link, clock = make_runner(recover_s=0.2)
    step(runner, link, clock, 10)
    assert runner.mode is Mode.ACTIVE
    target = {"pipeline": runner.pipeline, "allocator": runner.pipeline.allocator, "lag": runner.pipeline.lag,
              "route": runner.route, "log": runner.log, "timing": runner.timing, "hold": runner.hold}[owner]
    if target is None:
        pytest.skip(f"no {owner} in this pipeline")
    calls = _raise_once(target, name, lambda n: n == 1)
    n_sent = len(sent_controls(link))
    step(runner, link, clock, 1)
    assert calls["n"] >= 1
    assert runner.mode is Mode.FAILSAFE, runner.events[-3:]
    assert runner.counters["internal_errors"] == 1
    assert any("internal error" in t and "Boom" in t for t in texts(link))
    new = sent_controls(link)[n_sent:]
    assert new and np.allclose(new[-1].controls[:len(runner.channels)], 0.0) and not new[-1].armed  # neutral went out this cycle
    step(runner, link, clock, 40)  # healthy again for recover_s = 0.2 s: back, re-engaged
    assert runner.mode is Mode.ACTIVE and runner.counters["reengagements"] == 1
    assert any("re-engaging" in t for t in texts(link))


def test_a_repeating_exception_never_ends_the_loop_nor_lets_thrust_out():
    """Each retry (after recover_s of healthy inputs) raises again: one FAILSAFE per retry, each
    announced (a mode change), counted; no thrust ever leaves."""
    runner, link, clock = make_runner()
    step(runner, link, clock, 10)
    _raise_once(runner.pipeline, "step", lambda n: True)
    step(runner, link, clock, 300)  # 3 s
    assert runner.counters["internal_errors"] == 3 and runner.mode is Mode.FAILSAFE
    assert len([t for t in texts(link) if t.startswith("FAILSAFE: internal error in cycle: Boom")]) == 3
    step(runner, link, clock, 800)
    assert runner.counters["internal_errors"] == 11
    assert all(not c.armed for c in sent_controls(link)[-1000:])  # no thrust ever left


def test_an_exception_while_in_failsafe_is_announced_at_most_every_10_s():
    runner, link, clock = make_runner()
    step(runner, link, clock, 10)
    step(runner, link, clock, 5, inject=False)
    assert runner.mode is Mode.FAILSAFE
    _raise_once(runner, "_housekeeping", lambda n: True)
    step(runner, link, clock, 1500, inject=False)  # 15 s, every cycle raises
    assert runner.counters["internal_errors"] == 1500
    assert len([t for t in texts(link) if t.startswith("internal error in cycle")]) == 2


class FlakyLink(FakeLink):
    """Raises LinkIOError on read while ``down``; ``reopen`` fails ``fail_reopens`` times, then works."""

    def __init__(self, clock, fail_reopens=2):
        super().__init__(clock=clock)
        self.down = False
        self.fail_reopens = fail_reopens
        self.reopens = []

    def read(self, max_datagrams=1000):
        if self.down:
            raise LinkIOError("fake: peer closed the connection")
        return super().read(max_datagrams)

    def reopen(self):
        self.reopens.append(self.clock.now_ns() / 1e9)
        if len(self.reopens) <= self.fail_reopens:
            raise LinkIOError("fake: connection refused")
        self.down = False


def test_a_link_error_is_failsafe_then_reconnects_with_back_off():
    runner, _, clock = make_runner()
    link = FlakyLink(clock)
    runner.link = link
    step(runner, link, clock, 10)
    assert runner.mode is Mode.ACTIVE
    link.down = True
    t_down = clock.now_ns() / 1e9
    step(runner, link, clock, 400)  # 4 s; inputs keep being queued, unread while down
    assert runner.counters["link_errors"] == 1
    assert len(link.reopens) == 3 and runner.counters["reconnects"] == 1
    gaps = np.diff([t_down] + link.reopens)
    assert np.allclose(gaps, [0.5, 1.0, 2.0], atol=0.011)  # back-off 0.5 s, doubling
    assert any("link error" in t for t in texts(link)) and any("re-established" in t for t in texts(link))
    step(runner, link, clock, 150)
    assert runner.mode is Mode.ACTIVE


def _cmd(command, p1):
    return mavlink2.MAVLink_command_long_message(255, 191, command, 0, p1, 0, 0, 0, 0, 0, 0)


def test_an_operator_hold_is_obeyed_without_a_safety_monitor():
    """Hazard 7: the hold was acknowledged ACCEPTED and ignored when the safety layer was off."""
    runner, link, clock = make_runner()
    runner.operator = OperatorGate(255, 191, (255,))
    assert runner.safety is None
    step(runner, link, clock, 10)
    assert runner.mode is Mode.ACTIVE
    link.inject_msg(_cmd(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0), system=255, component=190)
    step(runner, link, clock, 1)
    assert runner.mode is Mode.FAILSAFE
    step(runner, link, clock, 300)
    assert runner.mode is Mode.FAILSAFE and np.allclose(sent_controls(link)[-1].controls[:6], 0.0)  # latched
    link.inject_msg(_cmd(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1), system=255, component=190)
    step(runner, link, clock, 150)
    assert runner.mode is Mode.ACTIVE


def test_recovery_waits_for_recover_s_of_healthy_inputs():
    runner, link, clock = make_runner()  # recover_s = 1 s (default)
    step(runner, link, clock, 10)
    step(runner, link, clock, 10, inject=False)
    assert runner.mode is Mode.FAILSAFE
    step(runner, link, clock, 99)
    assert runner.mode is Mode.FAILSAFE
    step(runner, link, clock, 2)
    assert runner.mode is Mode.ACTIVE and runner.counters["reengagements"] == 1


class _Pending:
    """A schedule answer that is not ready until ``ready`` is set (a worker still computing)."""

    def __init__(self, res):
        self.res, self.ready = res, False

    def done(self):
        return self.ready

    def result(self):
        assert self.ready, "the loop waited for an answer that was not ready"
        return self.res


def test_the_live_loop_never_waits_for_a_gain_schedule_answer():
    """Found under a flood on a loaded machine: the loop blocked on the worker's answer at its due cycle
    (a schedule at 0.58 s of delay was still computing after 260 s) and sent nothing for 70 s. Live, a
    late answer is applied when it is ready; in lockstep the loop waits (the plant waits for us)."""
    from types import SimpleNamespace

    from autopilot.loop.timing import LoopTimingTracker, _Job
    from autopilot.pipeline import ControlPipeline
    from tests.test_autopilot_bad_input import SC, VEH
    pipe = ControlPipeline(VEH, SC, "mlnn", 0.01, actuators="thrusters")
    tr = LoopTimingTracker(pipe, lockstep=False)
    tr.active = True
    res = SimpleNamespace(k2=0.5, k3=0.5, met=True, reason="")
    fut = _Pending(res)
    tr._job = _Job(100, fut, 0.05, 0.01, 0.05, True)
    before = pipe.gain_target
    for n in range(100, 150):
        assert tr.cycle(n) is None  # due since cycle 100, not ready: nothing applied, nothing waited for
    assert tr.late_cycles == 50 and pipe.gain_target == before
    fut.ready = True
    d = tr.cycle(150)
    assert d is not None and d.cycle == 150 and pipe.gain_target == (0.5, 0.5)


def test_a_tcp_link_reopens_after_the_peer_closes():
    """MavlinkLink.reopen: the vehicle's TCP server (a companion computer's router) drops the connection and
    comes back; the link raises LinkIOError, then reconnects and carries messages again."""
    import socket
    import time

    from auv.wire.mavlink import Parser, new_codec, pack
    from autopilot.io.mavlink_link import MavlinkLink

    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.bind(("127.0.0.1", 0))
    srv.listen(2)
    port = srv.getsockname()[1]
    link = MavlinkLink(f"tcp:127.0.0.1:{port}")
    try:
        conn, _ = srv.accept()
        conn.close()  # the peer goes away
        deadline = time.monotonic() + 5.0
        with pytest.raises(LinkIOError):
            while time.monotonic() < deadline:
                link.poll(0.1)
                link.read()
        link.reopen()
        conn, _ = srv.accept()
        conn.sendall(pack(new_codec(1, 1), codec.vehicle_heartbeat(False)))
        got = []
        while not got and time.monotonic() < deadline + 5.0:
            if link.poll(0.1):
                got = link.read()
        assert got and got[0].get_type() == "HEARTBEAT"
        assert link.send(codec.heartbeat(mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, 0))
        conn.settimeout(2.0)
        assert Parser(datagram=False).feed(conn.recv(4096))[0].get_type() == "HEARTBEAT"
        conn.close()
    finally:
        link.close()
        srv.close()
