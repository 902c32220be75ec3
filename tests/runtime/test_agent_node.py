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
from pug_agent.runtime.agent_node import Rates
from pug_agent.skills import Intention
from pug_agent.transport.codec import ControlMsg, EventMsg, PerceptsMsg, StatusMsg, decode, encode
from pug_agent.transport.session import wait_matched
from pug_agent.transport.topics import Topics
from tests.conftest import TABLE1
from tests.transport.loopback import Collector

from .feeding import Feeder, fixed_plan, start_node

T = Topics("R1")


def query_status(session: zenoh.Session, process: str = "agent") -> StatusMsg:
    for reply in session.get(T.status(process), timeout=3.0):
        if reply.ok is not None:
            msg = decode("status", reply.ok.payload.to_bytes())
            assert isinstance(msg, StatusMsg)
            return msg
    raise AssertionError("no status reply")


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
        assert status.values["plan_size"] == 2.0
    finally:
        feeder.close()
        node.stop()


def test_malformed_percepts_are_dropped_and_counted(sessions: Any, robot_kb: Any) -> None:
    agent_session, test_session = sessions
    controls = Collector(test_session, T.control)
    node = start_node(agent_session, robot_kb)
    pub = test_session.declare_publisher(T.percepts)
    assert wait_matched(pub)
    percepts = read_percepts(TABLE1)
    good = msgpack.unpackb(encode(PerceptsMsg.of(0, 1.0, percepts)))
    nan = dict(good, entities=[dict(good["entities"][1], attributes={"distance": float("nan")})])
    wrong = dict(good, entities=[dict(good["entities"][1], attributes={"distance": [1, 2]})])
    bad = [
        encode(PerceptsMsg.of(0, 1.0, percepts))[:-3],  # truncated
        msgpack.packb(nan),
        msgpack.packb(wrong),
        msgpack.packb(dict(good, schema="pug.nonsense")),
        b"\x00" * 70_000,  # oversized
        msgpack.packb(good) + b"\x01",  # trailing bytes
    ]
    try:
        # in lockstep: each payload is the only one in flight until the agent has counted it
        for i, payload in enumerate(bad):
            pub.put(encode(PerceptsMsg.of(i, time.time(), percepts)))
            assert node.counters.wait(T.percepts, accepted=i + 1, rejected=i, timeout=10.0)
            pub.put(payload)
            assert node.counters.wait(T.percepts, accepted=i + 1, rejected=i + 1, timeout=10.0)
        pub.put(encode(PerceptsMsg.of(len(bad), time.time(), percepts)))
        assert controls.wait_for(lambda c: any(m.percept_seq == len(bad) for m in c.messages(ControlMsg)))
        counts = query_status(test_session).counters[T.percepts]
        assert (counts.accepted, counts.rejected) == (len(bad) + 1, len(bad)), counts
        assert "trailing" in counts.last_reject or "extra data" in counts.last_reject
        assert all(m.robot == "R1" for m in controls.messages(ControlMsg))
        assert node.supervisor.guards["belief"].errors == 0  # rejected at the boundary, not raised
    finally:
        pub.undeclare()
        node.stop()


def test_stale_percepts_give_zero_control_and_an_event(sessions: Any, robot_kb: Any) -> None:
    agent_session, test_session = sessions
    controls = Collector(test_session, T.control)
    events = Collector(test_session, T.events)
    node = start_node(agent_session, robot_kb, stale_after=0.3)
    feeder = Feeder(test_session)
    try:
        assert controls.wait_for(lambda c: any(m.percept_seq is not None for m in c.messages(ControlMsg)))
        feeder.close()
        stopped = time.monotonic()
        assert events.wait_for(
            lambda c: sum(1 for m in c.messages(EventMsg) if m.kind == "stale-percepts") >= 2, timeout=3.0
        )
        assert time.monotonic() - stopped < 1.5
        # controls and events are separate subscriptions: wait on the controls' own condition
        assert controls.wait_for(lambda c: c.messages(ControlMsg)[-1].note == "stale-percepts", timeout=2.0)
        last = controls.messages(ControlMsg)[-1]
        assert set(last.controls.values()) == {0.0} and last.robot == "R1"
    finally:
        node.stop()


def slow_planner(
    percepts: Any, interpreter: Interpreter, ledger: Ledger, goals: Any = None
) -> list[Intention]:
    """A planner that computes for 300 ms in pure Python (holding the GIL in slices)."""
    end = time.perf_counter() + 0.3
    x = 0
    while time.perf_counter() < end:
        for i in range(1000):
            x += i * i
    return fixed_plan()


def test_control_loop_keeps_its_rate_while_the_planner_runs(sessions: Any, robot_kb: Any) -> None:
    agent_session, test_session = sessions
    old = sys.getswitchinterval()
    sys.setswitchinterval(0.001)  # as `pug agent` does
    controls = Collector(test_session, T.control)
    node = start_node(agent_session, robot_kb, planner=slow_planner, rates=Rates(motion=2.0))
    feeder = Feeder(test_session)
    try:
        assert controls.wait_for(lambda c: any(m.percept_seq is not None for m in c.messages(ControlMsg)))
        state = node.loops["state"].stats
        motion = node.loops["motion"].stats
        state.reset_window()
        runs0, over0, plans0 = state.runs, state.overruns, motion.runs
        # a measurement window of 3 s, the planner busy 60% of it (not a synchronisation)
        threading.Event().wait(3.0)
        s = state.summary()
        print("control loop while planning:", s)
        assert motion.runs - plans0 >= 4
        assert s["rate_hz"] == pytest.approx(20.0, rel=0.05)
        assert state.overruns - over0 <= 2  # jitter is measured by bench/latency.py, not asserted
        assert state.runs - runs0 >= 55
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
        pub.put(encode(PerceptsMsg.of(0, time.time(), strange)))
        assert controls.wait_for(lambda c: any(m.percept_seq == 0 for m in c.messages(ControlMsg)))
        assert node.belief_errors == 0
    finally:
        node.stop()
