"""The agent daemon in-process under faults: loops that raise, a node that must stop, knowledge reloads."""

from __future__ import annotations

import shutil
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

from pug_agent.cli import main
from pug_agent.knowledge import load
from pug_agent.runtime.agent_node import AgentNode
from pug_agent.runtime.levels.state import StateLevel
from pug_agent.runtime.levels.task import goal_agenda  # plans of the fixed skills only: rates known
from pug_agent.runtime.supervise import EXIT_FAILED
from pug_agent.runtime.watch import reload_agent
from pug_agent.transport.codec import ControlMsg, EventMsg, to_wire
from pug_agent.transport.session import endpoint, free_tcp_port, loopback_config
from pug_agent.transport.topics import Topics
from tests.conftest import ROBOT2D
from tests.schema_util import validate
from tests.transport.loopback import Collector

from .feeding import Feeder, start_node
from .test_agent_node import query_status

T = Topics("R1")
FULL_RATE = 0.3 * 0.545  # move-to's control on Table 1 with the packaged knowledge
OLD_SKILL, SLOWER_SKILL = "(* 0.3 $mismatch)", "(* 0.15 $mismatch)"


@pytest.fixture
def mesh() -> Iterator[tuple[str, zenoh.Session, zenoh.Session]]:
    """(the agent's endpoint, the agent's session, the test's session) on loopback."""
    ep = endpoint(free_tcp_port())
    with (
        zenoh.open(loopback_config([ep], [])) as agent_session,
        zenoh.open(loopback_config([], [ep])) as test_session,
    ):
        yield ep, agent_session, test_session


@pytest.fixture
def kb_dir(tmp_path: Path) -> Path:
    d = tmp_path / "kb"
    shutil.copytree(ROBOT2D, d)
    return d


def fresh(c: Collector) -> list[ControlMsg]:
    """The controls computed from percepts and a plan (not zeros sent for a reason)."""
    return [m for m in c.messages(ControlMsg) if m.percept_seq is not None and m.note == ""]


def events_of(c: Collector, kind: str) -> list[EventMsg]:
    return [m for m in c.messages(EventMsg) if m.kind == kind]


def edit_skills(kb_dir: Path, old: str, new: str) -> None:
    path = kb_dir / "skills.lisp"
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new))


# --------------------------------------------------------------------------- reload


def test_good_knowledge_takes_effect_within_one_cycle(mesh: Any, kb_dir: Path) -> None:
    _, agent_session, test_session = mesh
    controls = Collector(test_session, T.control)
    events = Collector(test_session, T.events)
    node = start_node(agent_session, load(kb_dir), paths=[kb_dir], task_planner=goal_agenda)
    feeder = Feeder(test_session)
    try:
        assert controls.wait_for(lambda c: len(fresh(c)) >= 3)
        assert fresh(controls)[-1].controls["move-rate"] == pytest.approx(FULL_RATE)
        before = query_status(test_session).values
        assert before["knowledge_generation"] == 1.0
        edit_skills(kb_dir, OLD_SKILL, SLOWER_SKILL)
        replies = reload_agent(test_session, "R1")
        assert [m.kind for m in replies] == ["knowledge-loaded"], [m.text for m in replies]
        loaded = replies[0]
        assert "the plan is kept" in loaded.text
        assert events.wait_for(lambda c: len(events_of(c, "knowledge-loaded")) == 1)
        first_new = int(loaded.data["control_seq"]) + 1  # a cycle in progress may finish on the old
        assert controls.wait_for(lambda c: any(m.seq >= first_new + 2 for m in fresh(c)))
        after = [m for m in fresh(controls) if m.seq >= first_new]
        assert after and all(m.controls["move-rate"] == pytest.approx(FULL_RATE / 2) for m in after)
        status = query_status(test_session).values
        assert status["knowledge_generation"] == 2.0 and status["reloads"] == 1.0
        assert status["knowledge_sha256"] == loaded.data["sha256"] != before["knowledge_sha256"]
        assert isinstance(status["knowledge_loaded_at"], float)
        assert status["knowledge_loaded_at"] > before["knowledge_loaded_at"]  # type: ignore[operator]
        # the same files again: nothing to install
        again = reload_agent(test_session, "R1")
        assert [m.kind for m in again] == ["knowledge-unchanged"]
    finally:
        feeder.close()
        node.stop()


def test_bad_knowledge_keeps_the_old_one_and_reports_every_error(
    mesh: Any, kb_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ep, agent_session, test_session = mesh
    controls = Collector(test_session, T.control)
    events = Collector(test_session, T.events)
    node = start_node(agent_session, load(kb_dir), paths=[kb_dir], task_planner=goal_agenda)
    feeder = Feeder(test_session)
    cli = ["reload", "--connect", ep, "--no-multicast-scouting"]
    try:
        assert controls.wait_for(lambda c: len(fresh(c)) >= 3)
        running = query_status(test_session).values["knowledge_sha256"]
        edit_skills(kb_dir, OLD_SKILL, "(frobnicate 0.15 $mismatch)")
        (kb_dir / "broken.lisp").write_text("(skills\n  ((stop ?r)\n")
        assert main(cli) == 2
        err = capsys.readouterr().err.splitlines()
        assert any(line.startswith(f"{kb_dir / 'broken.lisp'}:2:3: error:") for line in err), err
        assert any(line.startswith(f"{kb_dir / 'skills.lisp'}:") and "frobnicate" in line for line in err)
        assert "knowledge not reloaded (reload query): 2 error(s); still running" in err[-1]
        # the same errors went out as events, each FILE:LINE:COL
        assert events.wait_for(lambda c: len(events_of(c, "reload-failed")) == 1)
        located = [m.text for m in events_of(events, "knowledge-error")]
        assert len(located) == 2
        assert all(t.split(":")[1].isdigit() and t.split(":")[2].isdigit() for t in located), located
        # the old knowledge runs on
        n = len(fresh(controls))
        assert controls.wait_for(lambda c: len(fresh(c)) >= n + 3)
        assert all(m.controls["move-rate"] == pytest.approx(FULL_RATE) for m in fresh(controls))
        status = query_status(test_session).values
        assert status["knowledge_sha256"] == running and status["knowledge_generation"] == 1.0
        assert status["reload_failures"] == 1.0
        # fixed: it loads
        (kb_dir / "broken.lisp").unlink()
        edit_skills(kb_dir, "(frobnicate 0.15 $mismatch)", SLOWER_SKILL)
        assert main(cli) == 0
        assert "loaded (reload query): generation 2" in capsys.readouterr().out
    finally:
        feeder.close()
        node.stop()


def test_reload_without_an_agent_says_so(capsys: pytest.CaptureFixture[str]) -> None:
    ep = endpoint(free_tcp_port())
    assert main(["reload", "--listen", ep, "--no-multicast-scouting", "--timeout", "0.5"]) == 1
    assert "no agent of R1 answered" in capsys.readouterr().err


def test_watch_reloads_when_the_files_change(mesh: Any, kb_dir: Path) -> None:
    _, agent_session, test_session = mesh
    controls = Collector(test_session, T.control)
    events = Collector(test_session, T.events)
    node = start_node(agent_session, load(kb_dir), paths=[kb_dir], task_planner=goal_agenda, watch=True)
    feeder = Feeder(test_session)
    try:
        assert controls.wait_for(lambda c: len(fresh(c)) >= 3)
        edit_skills(kb_dir, OLD_SKILL, SLOWER_SKILL)
        assert events.wait_for(lambda c: len(events_of(c, "knowledge-loaded")) == 1)
        loaded = events_of(events, "knowledge-loaded")[0]
        assert "files changed: skills.lisp" in loaded.text
        first_new = int(loaded.data["control_seq"]) + 1
        assert controls.wait_for(lambda c: any(m.seq >= first_new for m in fresh(c)))
        after = [m.controls["move-rate"] for m in fresh(controls) if m.seq >= first_new]
        assert after and all(rate == pytest.approx(FULL_RATE / 2) for rate in after)
    finally:
        feeder.close()
        node.stop()


def test_watch_needs_files() -> None:
    with pytest.raises(ValueError, match="--watch needs knowledge files"):
        AgentNode(load(ROBOT2D), "R1", None, watch=True)


# --------------------------------------------------------------------------- supervision


def test_a_loop_that_raises_is_reported_in_status_and_goes_on(mesh: Any, robot_kb: Any) -> None:
    _, agent_session, test_session = mesh
    controls = Collector(test_session, T.control)
    node = start_node(agent_session, robot_kb)
    calls = [0]

    def broken_monitor(now: float) -> None:
        calls[0] += 1
        raise RuntimeError(f"monitor bug {calls[0]}")

    node.monitor.step = broken_monitor  # type: ignore[method-assign]  # a loop that raises every run
    feeder = Feeder(test_session)
    try:
        deadline = time.monotonic() + 20.0
        status = query_status(test_session)
        while status.health["monitor"].errors < 3 and time.monotonic() < deadline:
            status = query_status(test_session)  # a get retried until the status shows the errors
        health = status.health["monitor"]
        assert health.state == "failing" and health.errors >= 3
        assert health.last_error.startswith("RuntimeError: monitor bug") and health.last_error_stamp > 0
        assert status.health["state"].state == "ok" and status.health["state"].errors == 0
        validate(to_wire(status), "status.json")  # health as schemas/status.json describes it
        # it goes on, and so does the rest of the agent
        n = calls[0]
        sent = len(fresh(controls))
        assert controls.wait_for(lambda c: calls[0] >= n + 3 and len(fresh(c)) >= sent + 3)
        assert node.failure is None
    finally:
        feeder.close()
        node.stop()


def test_an_agent_that_cannot_go_on_withdraws_its_token_stops_the_robot_and_exits_3(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    def broken(self: StateLevel, now: float) -> Any:
        raise RuntimeError("state bug")

    monkeypatch.setattr(StateLevel, "_step", broken)
    ep = endpoint(free_tcp_port())
    alive: list[str] = []
    cond = threading.Condition()

    def on_alive(sample: zenoh.Sample) -> None:
        with cond:
            alive.append("put" if sample.kind == zenoh.SampleKind.PUT else "delete")
            cond.notify_all()

    rc: list[int] = []
    argv = ["agent", "--listen", ep, "--no-multicast-scouting", "--fatal-after", "0.5", "--planner", "goals"]
    switch = sys.getswitchinterval()
    with zenoh.open(loopback_config([], [ep])) as session:
        sub = session.liveliness().declare_subscriber(T.alive("agent"), on_alive, history=True)
        controls = Collector(session, T.control)
        events = Collector(session, T.events)
        thread = threading.Thread(target=lambda: rc.append(main(argv)), daemon=True)
        thread.start()
        try:
            with cond:
                assert cond.wait_for(lambda: "delete" in alive, timeout=30.0), alive
            thread.join(30.0)
            assert rc == [EXIT_FAILED]
            assert alive == ["put", "delete"]
            assert controls.wait_for(lambda c: "agent-stopping" in [m.note for m in c.messages(ControlMsg)])
            notes = [m.note for m in controls.messages(ControlMsg)]
            assert "state-error" in notes and "agent-failed" in notes
            assert all(set(m.controls.values()) <= {0.0} for m in controls.messages(ControlMsg))
            assert events.wait_for(lambda c: bool(events_of(c, "failed")))
            assert "state has failed on every run" in events_of(events, "failed")[0].text
        finally:
            sub.undeclare()
            sys.setswitchinterval(switch)
