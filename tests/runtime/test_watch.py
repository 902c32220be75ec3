"""``pug watch`` and ``pug status`` against an in-process agent on loopback Zenoh."""

from __future__ import annotations

import io
from typing import Any

from pug_agent.runtime.watch import Watcher, format_event, format_status, format_trace, query_status
from pug_agent.transport.codec import EventMsg, LoopHealth, StatusMsg, TopicCount, TraceItem, TraceMsg
from tests import routes
from tests.transport.test_codec import PUB

from .feeding import Feeder, start_node


def test_formats() -> None:
    trace = TraceMsg(
        0,
        1.0,
        "intentions",
        7,
        (
            TraceItem("intention", "move-to", ("R1", "O3"), {"applicable": 1.0, "activation": 0.5}),
            TraceItem("control", "robot", ("R1",), {"move-rate": 0.15}),
        ),
        publisher="test-1",
    )
    assert format_trace(trace) == (
        "[intentions 7] intention: (move-to R1 O3) applicable 1 activation 0.5; "
        "control: (robot R1) move-rate 0.15"
    )
    event = EventMsg(0, 1.0, "arrival", "sim", "R1 reaches O3", {"object": "O3"}, publisher="test-1")
    assert format_event(event) == "<sim> arrival: R1 reaches O3"
    status = StatusMsg(
        0,
        1.0,
        "agent",
        2.5,
        {"state": {"rate_hz": 20.0, "overruns": 0}},
        {"pug/R1/percepts": TopicCount(5, 1, "bad")},
        publisher="test-1",
    )
    assert format_status(status) == [
        "agent: up 2.5 s, healthy",
        "  loop state: rate_hz 20, overruns 0",
        "  pug/R1/percepts: 5 accepted, 1 rejected (last: bad)",
    ]


def test_status_shows_the_loops_that_are_not_healthy() -> None:

    status = StatusMsg(
        0,
        1.0,
        "agent",
        2.5,
        {"state": {"rate_hz": 20.0}},
        health={
            "state": LoopHealth(),
            "belief": LoopHealth(),
            "monitor": LoopHealth("failing", 7, "RuntimeError: bug", 5.0),
            "on-percepts": LoopHealth("ok", 1, "RecursionError: deep", 4.0),
        },
        publisher=PUB,
    )
    assert format_status(status) == [
        "agent: up 2.5 s, UNHEALTHY (monitor (failing))",
        "  loop state: rate_hz 20",
        "  health: belief ok, monitor failing, on-percepts ok, state ok",  # the whole map
        "    monitor: 7 errors, last: RuntimeError: bug",
        "    on-percepts: 1 error, last: RecursionError: deep",
    ]


def test_a_loop_without_the_usual_figures_shows_its_own() -> None:
    # the logger's writer has no rate or jitter: its line showed nothing before
    status = StatusMsg(
        0, 1.0, "log", 2.5, {"write": {"written": 120, "durable": 118, "dropped": 0}},
        health={"write": LoopHealth()}, publisher=PUB,
    )  # fmt: skip
    assert format_status(status) == [
        "log: up 2.5 s, healthy",
        "  loop write: dropped 0, durable 118, written 120",
        "  health: write ok",
    ]


def test_watch_and_status_of_a_running_agent(sessions: Any, robot_kb: Any) -> None:
    agent_session, test_session = sessions
    out = io.StringIO()
    watcher = Watcher(test_session, "R1", out, levels=("beliefs", "intentions"), count=6)
    node = start_node(agent_session, robot_kb)
    feeder = Feeder(test_session)
    try:
        assert watcher.done.wait(10.0)
        lines = out.getvalue().splitlines()
        assert len(lines) == 6
        assert any(line.startswith("[beliefs ") for line in lines)
        assert any(line.startswith("[intentions ") for line in lines)
        routes.status(test_session, "R1", "agent")  # the queryable is reachable: one query finds it
        replies = query_status(test_session, "R1")
        assert [m.process for m in replies] == ["agent"]
        assert replies[0].counters["pug/R1/percepts"].accepted > 0
        assert "period_ms" not in replies[0].loops["task"]  # on demand: no period
    finally:
        watcher.close()
        feeder.close()
        node.stop()
