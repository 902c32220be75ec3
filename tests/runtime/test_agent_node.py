"""The agent daemon in-process, over loopback Zenoh: controls, status, rejects, staleness, timing."""

from __future__ import annotations

import sys
import threading
import time
from typing import Any

import msgpack
import pytest
import zenoh

from pug_agent.cycle import Interpreter
from pug_agent.knowledge import read_percepts
from pug_agent.memory import Entity
from pug_agent.motives import Ledger
from pug_agent.runtime.agent_node import AgentNode, Rates
from pug_agent.runtime.board import Segment
from pug_agent.runtime.levels.task import goal_agenda
from pug_agent.skills import Intention
from pug_agent.transport.codec import ControlMsg, EventMsg, PerceptsMsg, StatusMsg, encode
from pug_agent.transport.order import new_publisher_id
from pug_agent.transport.session import wait_matched
from pug_agent.transport.topics import Topics
from tests import routes
from tests.conftest import TABLE1
from tests.transport.loopback import Collector

from .feeding import Feeder, fixed_plan, start_node

T = Topics("R1")


def query_status(session: zenoh.Session, process: str = "agent", **kw: Any) -> StatusMsg:
    return routes.status(session, "R1", process, **kw)


def test_controls_follow_percepts_and_status_counts(sessions: Any, robot_kb: Any) -> None:
    agent_session, test_session = sessions
    controls = Collector(test_session, T.control)
    node = start_node(agent_session, robot_kb)
    feeder = Feeder(test_session)
    try:
        assert controls.wait_for(
            lambda c: sum(1 for m in c.messages(ControlMsg) if m.percept_seq is not None) >= 10
        )
        fresh = [m for m in controls.messages(ControlMsg) if m.percept_seq is not None]
        assert all(m.robot == "R1" for m in fresh)
        assert fresh[-1].controls["move-rate"] == pytest.approx(0.3 * 0.545)
        status = query_status(test_session)
        assert status.counters[T.percepts].accepted > 0
        assert status.counters[T.percepts].rejected == 0
        assert set(status.loops) >= {"state", "monitor", "motion", "task", "belief"}
        # the plan in force: the motion planner's (two intentions) or the task plan's segment (four),
        # whichever came last; status says which size it has
        assert status.values["plan_size"] == float(len(node.board.plan.intentions)) >= 2.0
    finally:
        feeder.close()
        node.stop()


def test_malformed_percepts_are_dropped_and_counted(sessions: Any, robot_kb: Any) -> None:
    agent_session, test_session = sessions
    controls = Collector(test_session, T.control)
    node = start_node(agent_session, robot_kb)
    pid = new_publisher_id("test")
    good = msgpack.unpackb(encode(PerceptsMsg.of(0, 1.0, read_percepts(TABLE1), publisher=pid)))
    nan = dict(good, entities=[dict(good["entities"][1], attributes={"distance": float("nan")})])
    wrong = dict(good, entities=[dict(good["entities"][1], attributes={"distance": [1, 2]})])
    bad = [
        encode(PerceptsMsg.of(0, 1.0, read_percepts(TABLE1), publisher=pid))[:-3],  # truncated
        msgpack.packb(nan),
        msgpack.packb(wrong),
        msgpack.packb(dict(good, schema="pug.nonsense")),
        b"\x00" * 70_000,  # oversized
        msgpack.packb(good) + b"\x01",  # trailing bytes
    ]
    pub = routes.matched(test_session.declare_publisher(T.percepts))
    try:
        # one bad payload at a time, each counted before the next is sent: none can be replaced unread
        for n, payload in enumerate(bad, 1):
            pub.put(payload)
            counts = query_status(
                test_session,
                until=lambda s, n=n: T.percepts in s.counters and s.counters[T.percepts].rejected >= n,
            )  # a reply from before the payload was counted has no count of the topic yet
            assert counts.counters[T.percepts].rejected == n
            assert counts.counters[T.percepts].accepted == 0
            assert counts.counters[T.percepts].last_reject
        # the belief loop still reads: good percepts after the bad ones give controls from them
        feeder = Feeder(test_session, rate=20.0)
        try:
            assert controls.wait_for(lambda c: any(m.percept_seq is not None for m in c.messages(ControlMsg)))
        finally:
            feeder.close()
        assert all(m.robot == "R1" for m in controls.messages(ControlMsg))
        assert node.supervisor.guards["belief"].errors == 0  # rejected at the boundary, not raised
    finally:
        pub.undeclare()
        node.stop()


def test_stale_percepts_give_zero_control_and_an_event(sessions: Any, robot_kb: Any) -> None:
    agent_session, test_session = sessions
    controls = Collector(test_session, T.control)
    events = Collector(test_session, T.events)
    for key in (T.control, T.events):  # the agent's session knows both subscriptions before it starts
        routes.matched(agent_session.declare_publisher(key)).undeclare()
    node = start_node(agent_session, robot_kb, stale_after=0.3)
    feeder = Feeder(test_session)
    try:
        assert controls.wait_for(lambda c: any(m.percept_seq is not None for m in c.messages(ControlMsg)))
        feeder.close()
        assert events.wait_for(
            lambda c: sum(1 for m in c.messages(EventMsg) if m.kind == "stale-percepts") >= 2, timeout=10.0
        )
        stale = [m for m in events.messages(EventMsg) if m.kind == "stale-percepts"][-1]
        assert stale.data["stale_after_s"] == 0.3 and "s old (limit 0.3 s)" in stale.text
        # controls and events are separate subscriptions: wait on the controls' own condition
        assert controls.wait_for(lambda c: c.messages(ControlMsg)[-1].note == "stale-percepts")
        last = controls.messages(ControlMsg)[-1]
        assert set(last.controls.values()) == {0.0} and last.robot == "R1"
    finally:
        node.stop()


class BusyPlanner:
    """A planner that computes in pure Python (holding the GIL in slices) until the control loop has run
    ``cycles`` more state cycles, or a bound passes: the control loop must not wait for planning."""

    def __init__(self, cycles: int) -> None:
        self.cycles = cycles
        self.node: Any = None
        self.calls: list[tuple[int, int]] = []  # (state cycles at the start, at the end) per call

    def __call__(
        self, percepts: Any, interpreter: Interpreter, ledger: Ledger, goals: Any = None
    ) -> list[Intention]:
        runs = self.node.loops["state"].stats  # every state step, waiting for a plan or not
        start = runs.runs
        bound = time.monotonic() + 20.0  # fails the test rather than hang it
        x = 0
        while runs.runs < start + self.cycles and time.monotonic() < bound:
            for i in range(1000):
                x += i * i
        self.calls.append((start, runs.runs))
        return fixed_plan()


def test_the_control_loop_runs_while_the_planner_computes(sessions: Any, robot_kb: Any) -> None:
    agent_session, test_session = sessions
    old = sys.getswitchinterval()
    sys.setswitchinterval(0.001)  # as `pug agent` does
    controls = Collector(test_session, T.control)
    planner = BusyPlanner(cycles=20)
    node = AgentNode(robot_kb, "R1", agent_session, planner=planner, rates=Rates(motion=2.0))
    planner.node = node
    node.start()
    feeder = Feeder(test_session)
    try:
        assert controls.wait_for(lambda c: len(planner.calls) >= 3, timeout=60.0)
        # during each planning call the state loop ran its 20 cycles (about a second at 20 Hz), and
        # went on publishing controls; the rate and jitter are measured by bench/latency.py
        assert all(end - start >= 20 for start, end in planner.calls), planner.calls
        assert node.loops["state"].guard.errors == 0
    finally:
        feeder.close()
        node.stop()
        sys.setswitchinterval(old)


def test_percepts_of_another_robot_entity_do_not_crash(sessions: Any, robot_kb: Any) -> None:
    agent_session, test_session = sessions
    controls = Collector(test_session, T.control)
    node = start_node(agent_session, robot_kb)
    pub = test_session.declare_publisher(T.percepts)
    assert wait_matched(pub)
    try:
        strange = [Entity("robot", "Z9", {"radius": 0.1}), Entity("thing", "X", {"colour": "red"})]
        pub.put(encode(PerceptsMsg.of(0, time.time(), strange, publisher=new_publisher_id("test"))))
        assert controls.wait_for(lambda c: any(m.percept_seq == 0 for m in c.messages(ControlMsg)))
        assert node.belief_errors == 0
    finally:
        node.stop()


def test_replayed_old_and_far_stamped_percepts_are_dropped_and_a_restart_is_accepted(
    sessions: Any, robot_kb: Any
) -> None:
    agent_session, test_session = sessions
    controls = Collector(test_session, T.control)
    node = start_node(agent_session, robot_kb)
    pub = test_session.declare_publisher(T.percepts, congestion_control=zenoh.CongestionControl.BLOCK)
    assert wait_matched(pub)
    percepts = read_percepts(TABLE1)
    first, restarted = new_publisher_id("sensor"), new_publisher_id("sensor")

    def send(seq: int, publisher: str, stamp_offset: float = 0.0) -> None:
        stamp = time.time() + stamp_offset
        pub.put(encode(PerceptsMsg.of(seq, stamp, percepts, publisher=publisher)))

    def used(seq: int) -> bool:
        return controls.wait_for(lambda c: any(m.percept_seq == seq for m in c.messages(ControlMsg)))

    try:
        send(1000, first)
        assert used(1000)
        dropped = [(1000, 0.0), (5, 0.0), (1001, -3600.0), (1002, 86400.0)]  # replay, old, far stamps
        for i, (seq, offset) in enumerate(dropped, 1):
            send(seq, first, offset)
            assert node.counters.wait(T.percepts, rejected=i)  # one at a time: the mailbox holds one
        send(0, restarted)  # the sensor again, restarted: a new id, seq from 0
        assert used(0)
        status = query_status(test_session).counters[T.percepts]
        assert (status.accepted, status.rejected, status.restarts) == (2, 4, 1)
        assert status.reasons == {"stale": 2, "stamp-old": 1, "stamp-future": 1}
        assert node.order.current(T.percepts) == (restarted, 0)
        assert not any(m.percept_seq in (5, 1001, 1002) for m in controls.messages(ControlMsg))
    finally:
        node.stop()


def test_state_processing_runs_at_once_on_new_beliefs_not_on_its_deadline(
    sessions: Any, robot_kb: Any
) -> None:
    # a state period of 50 s: the only run before its deadline is the one at start (no percepts yet);
    # a control computed from the percepts can then only come from a run the new beliefs woke
    agent_session, test_session = sessions
    controls = Collector(test_session, T.control)
    node = start_node(agent_session, robot_kb, rates=Rates(state=0.02, monitor=0.02, motion=0.02))
    pub = routes.matched(test_session.declare_publisher(T.percepts))
    try:
        assert controls.wait_for(lambda c: any(m.note == "stale-percepts" for m in c.messages(ControlMsg)))
        sensor = new_publisher_id("sensor")
        pub.put(encode(PerceptsMsg.of(7, time.time(), read_percepts(TABLE1), publisher=sensor)))
        assert controls.wait_for(lambda c: any(m.percept_seq == 7 for m in c.messages(ControlMsg)))
        # the run's figures are recorded once its control is out: ask until they are
        state = query_status(test_session, until=lambda s: s.loops["state"]["runs"] >= 2).loops["state"]
        assert state["runs"] == 2 and state["woken"] == 1, state
    finally:
        pub.undeclare()
        node.stop()


def test_the_agent_acts_on_its_first_percepts_before_the_searched_plan_comes(
    sessions: Any, robot_kb: Any
) -> None:
    agent_session, test_session = sessions
    controls = Collector(test_session, T.control)
    events = Collector(test_session, T.events)
    for key in (T.control, T.events):  # the agent's session knows both subscriptions before it starts
        routes.matched(agent_session.declare_publisher(key)).undeclare()
    release = threading.Event()

    def slow_planner(*_: Any, **__: Any) -> list[Intention]:  # thinks until the test lets it answer
        assert release.wait(30.0), "never released"
        return fixed_plan()

    def slow_task(*args: Any) -> list[Segment]:  # the task planner searches too: as slow
        assert release.wait(30.0), "never released"
        return goal_agenda(*args)

    node = start_node(agent_session, robot_kb, planner=slow_planner, task_planner=slow_task)
    feeder = Feeder(test_session)
    try:

        def moving(c: Collector) -> list[ControlMsg]:
            return [m for m in c.messages(ControlMsg) if m.note == "" and m.controls.get("move-rate", 0) > 0]

        assert controls.wait_for(lambda c: bool(moving(c)))  # while the planner is still thinking
        first = moving(controls)[0]
        assert first.percept_seq is not None
        # the plan's event is on another key: it may arrive after the control it led to
        assert events.wait_for(lambda c: any(m.kind == "new-plan" for m in c.messages(EventMsg)))
        plans = [m.text for m in events.messages(EventMsg) if m.kind == "new-plan"]
        assert plans and "by fallback (provisional" in plans[0] and "(move-to R1 O3)" in plans[0]
        assert all("by fallback (provisional" in p for p in plans)  # nothing searched yet
        release.set()
        assert events.wait_for(  # the searched plan: the motion planner's or the task plan's segment
            lambda c: any(
                m.kind == "new-plan" and "by fallback" not in m.text for m in c.messages(EventMsg)
            )
        )
        assert query_status(test_session).values["provisional_plans"] == 1.0
    finally:
        release.set()
        feeder.close()
        node.stop()
