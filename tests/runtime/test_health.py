"""``pug status --check PROCESS``, the health check of containers and service units, in-process over
loopback Zenoh: 0 only when the process answers with its loops and none is marked unhealthy."""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from typing import Any

import pytest
import zenoh

from pug_agent.cli import main
from pug_agent.runtime.health import unhealthy
from pug_agent.transport.codec import LoopHealth, StatusMsg, encode
from pug_agent.transport.session import endpoint, free_tcp_port, loopback_config
from pug_agent.transport.topics import Topics
from tests.transport.test_codec import PUB

from .feeding import start_node

DEADLINE = "20"  # seconds: bounds a check that would otherwise wait for a process forever


@pytest.fixture
def listening() -> Iterator[tuple[zenoh.Session, str]]:
    """A loopback peer that listens, and the endpoint a check connects to (as a container's does)."""
    where = endpoint(free_tcp_port())
    with zenoh.open(loopback_config([where], [])) as session:
        yield session, where


def check(where: str, process: str, *extra: str, timeout: str = DEADLINE) -> int:
    argv = ["status", "--check", process, "--timeout", timeout]
    argv += ["--mode", "client", "--no-multicast-scouting", "--connect", where, *extra]
    return main(argv)


def serve(session: zenoh.Session, status: StatusMsg) -> Any:
    """A queryable that answers as the process ``status.process`` of R1 would."""
    key = Topics("R1").status(status.process)
    return session.declare_queryable(key, lambda q: q.reply(key, encode(status)))


def test_a_running_agent_is_healthy_and_a_missing_process_is_not(
    listening: tuple[zenoh.Session, str], robot_kb: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    session, where = listening
    node = start_node(session, robot_kb)
    try:
        assert check(where, "agent") == 0
        out = capsys.readouterr().out
        assert re.fullmatch(r"agent: healthy \(\d+ loops, up \d+\.\d s\)\n", out), out
        # the agent answers, but nothing named sim does: a bounded wait, then exit 1 with one line
        assert check(where, "sim", timeout="1") == 1
        assert capsys.readouterr().err == "sim of R1 did not answer within 1 s\n"
    finally:
        node.stop()


def test_a_loop_marked_unhealthy_fails_the_check(
    listening: tuple[zenoh.Session, str], capsys: pytest.CaptureFixture[str]
) -> None:
    session, where = listening
    sick = StatusMsg(
        0, 1.0, "log", 2.0, {"write": {"runs": 5, "healthy": 0}, "read": {"healthy": 1}}, publisher=PUB
    )
    q = serve(session, sick)
    try:
        assert check(where, "log") == 1
        assert capsys.readouterr().err == "log: loop write unhealthy\n"
        assert check(where, "log", "--json") == 1  # --json prints the reply, the verdict stays
        captured = capsys.readouterr()
        assert json.loads(captured.out)[0]["loops"]["write"]["healthy"] == 0
        assert captured.err == "log: loop write unhealthy\n"
    finally:
        q.undeclare()


def test_the_verdict() -> None:
    def status(loops: dict[str, dict[str, float]], **health: LoopHealth) -> StatusMsg:
        return StatusMsg(0, 1.0, "sim", 1.0, loops, health=health, publisher=PUB)

    assert unhealthy(status({"step": {"rate_hz": 20.0}})) is None  # no health figure: answering is enough
    assert unhealthy(status({"step": {"healthy": 1}})) is None
    assert unhealthy(status({})) == "sim answers but reports no loops"
    two_sick = status({"b": {"healthy": 0}, "a": {"healthy": 0}, "c": {}})
    assert unhealthy(two_sick) == "sim: loop a, b unhealthy"
    # the supervisor's health of each loop and handler: anything but ok fails the check
    fine = {"step": LoopHealth(), "on_control": LoopHealth("ok", 3, "ValueError: once", 1.0)}
    assert unhealthy(status({"step": {"runs": 1}}, **fine)) is None
    failing = status({"step": {"runs": 1}}, step=LoopHealth("failing", 9, "RuntimeError: bug", 2.0))
    assert unhealthy(failing) == "sim: loop step (failing) unhealthy"
    for state in ("stalled", "stopped", "failed"):
        assert unhealthy(status({"step": {"runs": 1}}, step=LoopHealth(state))) is not None


def test_a_bad_process_name_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["status", "--check", "pug/R1", "--no-multicast-scouting", "--mode", "client"]) == 2
    assert "--check must be" in capsys.readouterr().err
