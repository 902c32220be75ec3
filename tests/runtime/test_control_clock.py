"""The control clock: the newest control sent at once and again on each tick, zero when it is too old;
the collector settled; the control thread's priority; the loops' figures reset by a status query."""

from __future__ import annotations

import gc
import os
import sys
import threading
from typing import Any

import pytest
import zenoh

from pug_agent.runtime.agent_node import AgentNode
from pug_agent.runtime.board import PerceptSample
from pug_agent.runtime.collector import Collector
from pug_agent.runtime.control_clock import HELD, LATE, ControlClock, raise_priority, realtime_priority
from pug_agent.runtime.loops import FakeClock
from pug_agent.skills import Controls
from pug_agent.transport.codec import ControlMsg, EventMsg
from pug_agent.transport.topics import Topics
from tests import routes
from tests.transport.loopback import Collector as Messages

from .feeding import Feeder, start_node

T = Topics("R1")
KEY = ("robot", "R1")


def moving(rate: float = 0.1) -> Controls:
    return {KEY: {"move-rate": rate, "turn-rate": 1.0}}


def sample(seq: int) -> PerceptSample:
    return PerceptSample([], seq, 0.0, 0.0)


class Wire:
    """What the clock published, in order: (controls, percept seq, note)."""

    def __init__(self) -> None:
        self.sent: list[tuple[Controls, int | None, str]] = []

    def __call__(self, controls: Controls, s: PerceptSample | None, note: str) -> None:
        self.sent.append(({k: dict(v) for k, v in controls.items()}, None if s is None else s.seq, note))


def make(hold_for: float = 0.5) -> tuple[ControlClock, Wire, FakeClock, list[str]]:
    wire, clock, said = Wire(), FakeClock(), []
    return ControlClock(wire, clock.now, hold_for, said.append), wire, clock, said


def test_a_control_goes_out_at_once_and_again_on_each_tick_as_held() -> None:
    cc, wire, clock, _ = make()
    cc.tick()
    assert wire.sent == [] and cc.idle == 1  # nothing computed yet: nothing to send
    cc.send(moving(), sample(7), "")
    assert wire.sent == [(moving(), 7, "")]
    for _ in range(3):
        clock.advance(0.05)
        cc.tick()
    assert wire.sent[1:] == [(moving(), 7, HELD)] * 3  # the same controls, from the same percepts
    cc.send(moving(0.2), sample(8), "")
    clock.advance(0.05)
    cc.tick()
    assert wire.sent[-2:] == [(moving(0.2), 8, ""), (moving(0.2), 8, HELD)]  # always the newest
    assert (cc.computed, cc.held, cc.late) == (2, 4, 0)


def test_a_zero_control_keeps_its_reason_when_held() -> None:
    cc, wire, clock, _ = make()
    zero = {KEY: {"move-rate": 0.0, "turn-rate": 0.0}}
    for note in ("stale-percepts", "awaiting-plan", "agent-failed"):
        cc.send(zero, None, note)
        clock.advance(0.05)
        cc.tick()
        assert wire.sent[-2:] == [(zero, None, note)] * 2  # a final zero control is what the ticks repeat
    assert cc.held == 3


def test_a_control_too_old_is_not_held_the_clock_sends_zero_and_says_so_once() -> None:
    cc, wire, clock, said = make(hold_for=0.5)
    cc.send(moving(), sample(3), "")
    clock.advance(0.5)
    cc.tick()
    assert wire.sent[-1][2] == HELD  # 0.5 s old: still held
    for _ in range(4):  # the state level has stopped computing
        clock.advance(0.05)
        cc.tick()
    zero = {KEY: {"move-rate": 0.0, "turn-rate": 0.0}}
    assert wire.sent[-4:] == [(zero, 3, LATE)] * 4
    assert cc.late == 4 and len(said) == 1 and "no control computed for 0.550 s" in said[0]
    cc.send(moving(), sample(4), "")  # it computes again: held again, and a later lapse is said again
    clock.advance(0.05)
    cc.tick()
    assert wire.sent[-1] == (moving(), 4, HELD)
    clock.advance(1.0)
    cc.tick()
    assert wire.sent[-1][2] == LATE and len(said) == 2


def test_sends_and_ticks_from_two_threads_never_overlap() -> None:
    # one lock for both: a message's seq is taken and put in one piece, so they go out in seq order
    inside = threading.Lock()
    overlaps = []

    def publish(_c: Controls, _s: PerceptSample | None, _n: str) -> None:
        if not inside.acquire(blocking=False):
            overlaps.append(1)
            return
        try:
            for _ in range(200):  # long enough for another thread to come in, were it let in
                pass
        finally:
            inside.release()

    clock = FakeClock()
    cc = ControlClock(publish, clock.now, 1e9)
    cc.send(moving(), sample(0), "")
    ticker = threading.Thread(target=lambda: [cc.tick() for _ in range(3000)])
    ticker.start()
    for k in range(3000):
        cc.send(moving(), sample(k), "")
    ticker.join(60.0)
    assert not ticker.is_alive() and overlaps == []
    assert cc.held == 3000 and cc.computed == 3001


def test_the_control_clock_goes_on_while_the_state_level_is_stuck(sessions: Any, robot_kb: Any) -> None:
    agent_session, test_session = sessions
    controls = Messages(test_session, T.control)
    events = Messages(test_session, T.events)
    for key in (T.control, T.events):  # the agent's session knows both subscriptions before it starts
        routes.matched(agent_session.declare_publisher(key)).undeclare()
    node = start_node(agent_session, robot_kb, stale_after=0.5)
    feeder = Feeder(test_session)
    release = threading.Event()
    stuck = threading.Event()
    try:
        assert controls.wait_for(lambda c: any(m.note == "" for m in c.messages(ControlMsg)))
        control = node.cascade.control

        def blocked(now: float) -> Any:  # the state step hangs (bounded: the test must not)
            stuck.set()
            release.wait(20.0)
            return control(now)

        node.cascade.control = blocked  # type: ignore[method-assign]  # a state step that hangs
        assert stuck.wait(10.0)
        mark = len(controls.messages(ControlMsg))
        # held controls go on while the state step hangs, then zero controls once they are too old
        assert controls.wait_for(
            lambda c: any(m.note == LATE for m in c.messages(ControlMsg)[mark:]), timeout=20.0
        )
        after = controls.messages(ControlMsg)[mark:]
        held = [m for m in after if m.note == HELD]
        late = [m for m in after if m.note == LATE]
        assert held and all(any(m.controls.values()) for m in held)  # the last moving control
        assert after.index(late[0]) > after.index(held[0])
        assert set(late[0].controls.values()) == {0.0}
        assert late[0].percept_seq == held[-1].percept_seq
        assert events.wait_for(lambda c: any(m.kind == LATE for m in c.messages(EventMsg)))
        node.cascade.control = control  # type: ignore[method-assign]
        release.set()
        mark = len(controls.messages(ControlMsg))
        assert controls.wait_for(lambda c: any(m.note == "" for m in c.messages(ControlMsg)[mark:]))
        status = routes.status(test_session, "R1", "agent")
        assert status.values["late_controls"] >= 1 and status.values["held_controls"] >= len(held)
        assert "control" in status.loops
    finally:
        release.set()
        feeder.close()
        node.stop()
    # the last control is the final zero, and no tick came after it
    assert controls.wait_for(lambda c: c.messages(ControlMsg)[-1].note == "agent-stopping")


class Query:
    """A status query as the handler sees it: its parameters, and the replies it got."""

    def __init__(self, parameters: str) -> None:
        self.parameters = zenoh.Parameters(parameters)
        self.replies: list[bytes] = []

    def reply(self, _key: str, payload: bytes) -> None:
        self.replies.append(payload)


def test_a_status_query_with_reset_starts_the_figures_afresh(sessions: Any, robot_kb: Any) -> None:
    agent_session, _ = sessions
    node = AgentNode(robot_kb, "R1", agent_session, planner_kind="goals")  # not started: no loop runs
    try:
        for loop in node.loops.values():
            for k in range(5):
                loop.stats.record(k * 0.05, k * 0.05 + 0.001)
        plain, reset = Query(""), Query("reset")
        node._on_status(plain)
        assert all(len(loop.stats.periods) == 4 for loop in node.loops.values())
        node._on_status(reset)
        assert len(plain.replies) == len(reset.replies) == 1  # answered first, with the figures so far
        assert all(len(loop.stats.periods) == 0 for loop in node.loops.values())
        assert all(loop.stats.runs == 5 for loop in node.loops.values())  # the counts go on
    finally:
        node.stop()


def test_settling_freezes_what_is_loaded_and_a_reload_frees_the_old() -> None:
    loaded = [[k] for k in range(10)]  # long-lived objects, as the compiled knowledge is
    c = Collector()
    try:
        c.settle()
        assert gc.get_freeze_count() > 0
        assert not any(o is loaded for o in gc.get_objects())  # collections no longer walk it
        old: list[Any] = []
        old.append(old)  # a cycle that only a collection frees: the old knowledge after a reload
        held = [old]
        c.settle()
        assert not any(o is old for o in gc.get_objects())
        del held, old
        assert c.settle(again=True) >= 1  # unfrozen first, so the cycle was found and freed
        assert c.settled == 3 and c.values()["gc_settle_ms"] >= 0.0
        junk = []
        for _ in range(5):  # garbage enough for collections of the young generation
            junk = [[j] for j in range(2000)]
            gc.collect(0)
        del junk
        values = c.values()
        assert values["gc_collections_gen0"] >= 5 and values["gc_pause_max_ms"] >= 0.0
    finally:
        c.close()
        gc.unfreeze()  # this process is the test run: leave its collector as it was


def test_a_collector_as_is_freezes_nothing() -> None:
    c = Collector(freeze=False)
    try:
        before = gc.get_freeze_count()
        assert c.settle() == 0 and gc.get_freeze_count() == before and "gc_settle_ms" not in c.values()
    finally:
        c.close()


def test_reading_the_figures_while_collections_start_at_any_allocation_never_hangs() -> None:
    # a collection may start inside values() itself, on the thread reading: its callback must not
    # wait for anything that thread holds (it once waited for the collector's own lock, for good)
    c = Collector(freeze=False)
    done = threading.Event()
    seen: list[float] = []

    def read() -> None:
        for _ in range(2000):
            seen.append(c.values().get("gc_collections_gen0", 0.0))
        done.set()

    thresholds = gc.get_threshold()
    gc.set_threshold(1, 1_000_000, 1_000_000)  # a young collection at nearly every allocation
    try:
        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        assert done.wait(60.0), "values() hung under a collection that started inside it"
    finally:
        gc.set_threshold(*thresholds)
        c.close()
    assert len(seen) == 2000 and seen[-1] > seen[0]  # collections did come meanwhile


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="a thread's own priority is Linux's")
def test_the_control_thread_takes_its_own_priority() -> None:
    got: list[tuple[float, str]] = []
    # a higher nice value (a lower priority) is always allowed; a lower one needs the right to it
    t = threading.Thread(target=lambda: got.append(raise_priority(5)))
    t.start()
    t.join(10.0)
    assert got == [(5.0, "nice 5")]
    assert os.getpriority(os.PRIO_PROCESS, 0) != 5  # the thread's, not the process's
    nice, done = raise_priority(0)
    assert done == "left as it is" and nice == float(os.getpriority(os.PRIO_PROCESS, 0))


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="a thread's own policy is Linux's")
def test_the_control_thread_may_take_the_real_time_policy_where_the_process_may() -> None:
    got: list[tuple[str, int]] = []

    def run() -> None:
        _, done = raise_priority(-10, realtime=7)
        got.append((done, realtime_priority()))

    t = threading.Thread(target=run)
    t.start()
    t.join(10.0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))  # may this process at all?
        allowed = True
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except OSError:
        allowed = False
    if allowed:
        assert got == [("SCHED_FIFO 7", 7)]
    else:
        assert got[0][0].startswith("left as it is: SCHED_FIFO 7 refused") and got[0][1] == 0
    assert realtime_priority() == 0  # the thread's policy, not the process's
