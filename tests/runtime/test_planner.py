"""Planning as a service: ``pug planner`` answers plan requests over Zenoh; the agent starts one by
default, starts it again when it dies, or asks one elsewhere (``--planner-at``); a planner with other
knowledge is refused with the reason; robots share a planner service through a router."""

from __future__ import annotations

import contextlib
import math
import os
import signal
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

from pug_agent.cycle import Interpreter
from pug_agent.knowledge import read_percepts
from pug_agent.motives import Ledger
from pug_agent.pid import Track
from pug_agent.planning.motion import MotionParams, plan_motion
from pug_agent.runtime.children import Child
from pug_agent.runtime.planner_node import PlannerNode
from pug_agent.runtime.reload import load_knowledge
from pug_agent.runtime.remote import PlannerError, RemotePlanner
from pug_agent.skills import Intention
from pug_agent.transport.codec import (
    ControlMsg,
    EventMsg,
    MessageError,
    PlanReplyMsg,
    decode,
    from_wire,
    to_wire,
)
from pug_agent.transport.counters import Counters
from pug_agent.transport.session import endpoint, free_tcp_port, loopback_config
from pug_agent.transport.topics import Topics
from tests import routes
from tests.transport.loopback import Collector

from .mesh import PUG, Mesh
from .test_live import FIGURE1

ROOT = Path(__file__).resolve().parents[2]
ROBOT2D = ROOT / "knowledge" / "robot2d"
ERRANDS = ROOT / "knowledge" / "errands"
TABLE1 = ROBOT2D / "scenes" / "table1.percepts.lisp"


@pytest.fixture
def pair() -> Iterator[tuple[zenoh.Session, zenoh.Session]]:
    """Two loopback peers: (the planner's session, the asker's)."""
    port = free_tcp_port()
    with (
        zenoh.open(loopback_config([endpoint(port)], [])) as planner_session,
        zenoh.open(loopback_config([], [endpoint(port)])) as asker,
    ):
        yield planner_session, asker


def serve(session: zenoh.Session, kb: Path, service: str = "shared") -> PlannerNode:
    node = PlannerNode(load_knowledge([kb], 1), service, session)
    node.start()
    return node


def asker(session: zenoh.Session, service: str = "shared") -> tuple[RemotePlanner, list[tuple[str, str]]]:
    """A lockstep asker (no wall-clock budget, so plans do not depend on the machine) with the
    robot2d knowledge's digest, and the events it says."""
    said: list[tuple[str, str]] = []
    digest = load_knowledge([ROBOT2D], 1).digest
    remote = RemotePlanner(session, service, "R1", lambda: digest, 0.5, Counters(), lockstep=True, wait=20.0)
    remote.say = lambda kind, text, _data: said.append((kind, text))
    assert remote.wait_up(20.0), "the planner's token did not come"
    return remote, said


def test_the_service_plans_what_the_agent_would_plan_itself(
    pair: tuple[zenoh.Session, zenoh.Session],
) -> None:
    node = serve(pair[0], ROBOT2D)
    try:
        remote, said = asker(pair[1])
        kb = load_knowledge([ROBOT2D], 1).kb
        percepts = read_percepts(TABLE1)
        got = remote.motion(percepts, Interpreter(kb, 0.5), Ledger())
        here = plan_motion(Interpreter(kb, 0.5), percepts, Ledger(), MotionParams(seconds=math.inf))
        assert got == list(here.intentions) and got  # the same plan, and not an empty one
        segments = remote.task(percepts, Interpreter(kb, 0.5), Ledger())
        assert [s.goal for s in segments] == [("robot-at", ("R1", "O3"))]
        assert said == [("planner-up", "planner@shared answers")]
        values = node.status().values
        assert values["requests_answered"] == 2.0 and values["robots"] == 1.0
    finally:
        node.stop()


def test_the_memory_of_pid_intentions_crosses_the_wire_to_the_search(
    pair: tuple[zenoh.Session, zenoh.Session], monkeypatch: pytest.MonkeyPatch
) -> None:
    from pug_agent.planning import motion, task

    searched: list[object] = []

    def recording(plan: Any) -> Any:
        def run(*args: Any, **kwargs: Any) -> Any:
            searched.append(kwargs.get("memory"))
            return plan(*args, **kwargs)

        return run

    monkeypatch.setattr(motion, "plan_motion", recording(motion.plan_motion))
    monkeypatch.setattr(task, "plan_task", recording(task.plan_task))
    node = serve(pair[0], ROBOT2D)
    try:
        remote, _ = asker(pair[1])
        kb = load_knowledge([ROBOT2D], 1).kb
        percepts = read_percepts(TABLE1)
        memory = {
            Intention("move-to", ("R1", "O3")): Track(2.5, 0.25, -0.125),
            Intention("deliver", ("R1", "P", "S", "D")): Track(0.0, 1.0, 0.0, (0,)),  # a composite's
        }
        assert remote.motion(percepts, Interpreter(kb, 0.5), Ledger(), memory=memory)
        assert remote.task(percepts, Interpreter(kb, 0.5), Ledger(), memory=memory)
        assert remote.motion(percepts, Interpreter(kb, 0.5), Ledger())
        assert searched == [memory, memory, {}]  # as the asker's state level carries it; none: empty
        bad = remote.request("motion", percepts, Ledger(), None, memory)
        wire = to_wire(bad)
        track = {t["skill"]: t for t in wire["memory"]}
        track["move-to"]["integral"] = -1.0  # a mismatch is never negative, nor its integral
        with pytest.raises(MessageError, match="move-to integral: expected 0 or more"):
            from_wire("plan-request", wire)
        wire = to_wire(bad)
        assert {t["skill"]: t for t in wire["memory"]}["deliver"]["done"] == [0]
        next(t for t in wire["memory"] if t["skill"] == "deliver")["done"] = [-1]  # positions count from 0
        with pytest.raises(MessageError, match=r"deliver done\[0\]: expected an integer from 0"):
            from_wire("plan-request", wire)
    finally:
        node.stop()


def test_a_planner_service_and_the_process_an_agent_starts_plan_with_the_sampling_given(
    pair: tuple[zenoh.Session, zenoh.Session], monkeypatch: pytest.MonkeyPatch
) -> None:
    from pug_agent.planning import motion, task
    from pug_agent.planning.rollout import Sampling
    from pug_agent.runtime.planner_node import planner_argv
    from pug_agent.runtime.planners import resolve_planners

    given = Sampling(samples=4, seed=9, risk="cvar", tail=0.25)
    argv = planner_argv([ROBOT2D], "R1", 0.5, "INFO", given)
    assert argv[-8:] == ["--samples", "4", "--seed", "9", "--risk", "cvar", "--tail", "0.25"]
    used: list[object] = []

    def recording(plan: Any, of: Any) -> Any:
        def run(*args: Any, **kwargs: Any) -> Any:
            used.append(of(args[3]))
            return plan(*args, **kwargs)

        return run

    monkeypatch.setattr(motion, "plan_motion", recording(motion.plan_motion, lambda p: p.sampling))
    monkeypatch.setattr(task, "plan_task", recording(task.plan_task, lambda p: p.motion.sampling))
    node = PlannerNode(load_knowledge([ROBOT2D], 1), "shared", pair[0], sampling=given)
    node.start()
    try:
        remote, _ = asker(pair[1])
        kb = load_knowledge([ROBOT2D], 1).kb
        percepts = read_percepts(TABLE1)
        assert remote.motion(percepts, Interpreter(kb, 0.5), Ledger())
        assert remote.task(percepts, Interpreter(kb, 0.5), Ledger())
    finally:
        node.stop()
    assert used == [given, given]
    plan_in_threads, _, agenda_in_threads, _ = resolve_planners("auto", False, given)
    assert plan_in_threads(percepts, Interpreter(kb, 0.5), Ledger())
    assert agenda_in_threads(percepts, Interpreter(kb, 0.5), Ledger())
    assert used[2:] == [given, given]


def test_a_planner_with_other_knowledge_refuses_with_the_reason(
    pair: tuple[zenoh.Session, zenoh.Session],
) -> None:
    node = serve(pair[0], ERRANDS)
    try:
        remote, said = asker(pair[1])
        kb = load_knowledge([ROBOT2D], 1).kb
        with pytest.raises(PlannerError) as info:
            remote.motion(read_percepts(TABLE1), Interpreter(kb, 0.5), Ledger())
        mine, theirs = load_knowledge([ROBOT2D], 1).short, node.knowledge.short
        assert info.value.code == "knowledge"
        assert f"runs {theirs}" in info.value.reason and f"made with {mine}" in info.value.reason
        assert (
            remote.state == "refused" and said[0][0] == "planner-refused" and "other knowledge" in said[0][1]
        )
        assert node.status().values["requests_refused"] == 1.0
    finally:
        node.stop()


def test_a_bad_request_is_a_counted_reject_answered_with_the_reason(
    pair: tuple[zenoh.Session, zenoh.Session],
) -> None:
    node = serve(pair[0], ROBOT2D)
    try:
        asker(pair[1])  # the planner is up
        key = "pug/shared/plan/motion"
        replies = [r.ok.payload.to_bytes() for r in pair[1].get(key, payload=b"\xc1", timeout=10.0) if r.ok]
        assert len(replies) == 1
        reply = decode("plan-reply", replies[0])
        assert isinstance(reply, PlanReplyMsg) and reply.code == "request" and "not-msgpack" in reply.error
        assert node.counters.get(key).reasons == {"not-msgpack": 1}
        assert node.supervisor.health()["motion"].state == "ok"  # the worker goes on
    finally:
        node.stop()


# --------------------------------------------------------------------------- live


def kinds(events: Collector, source: str = "agent") -> list[str]:
    return [m.kind for m in events.messages(EventMsg) if m.source == source]


@pytest.mark.live
def test_an_agent_refused_by_its_planner_says_so_and_falls_back(mesh: Mesh) -> None:
    r1 = Topics("R1")
    events = Collector(mesh.session, r1.events)
    controls = Collector(mesh.session, r1.control)
    mesh.spawn(
        "planner", ["planner", str(ERRANDS), "--service", "shared"], wait_for="pug/shared/alive/planner"
    )
    mesh.spawn("agent", ["agent", "--planner-at", "shared"], wait_for=r1.alive("agent"))
    mesh.spawn("sim", ["sim", "--world", str(FIGURE1)], wait_for=r1.alive("sim"))
    assert events.wait_for(lambda c: "planner-refused" in kinds(c), 30.0), kinds(events)
    refused = next(m for m in events.messages(EventMsg) if m.kind == "planner-refused")
    assert "other knowledge" in refused.text and refused.data["code"] == "knowledge"
    # it acts on its fallback meanwhile: moving controls keep coming
    assert controls.wait_for(
        lambda c: any(m.controls.get("move-rate", 0.0) > 0 for m in c.messages(ControlMsg)), 30.0
    )
    values = routes.wire_status(mesh.session, "R1", "agent")["values"]
    assert values["planner_state"] == "refused" and values["planner_answers"] == 0.0
    assert values["planner_failures"] >= 1.0


@pytest.mark.live
def test_a_killed_planner_process_is_restarted_and_the_robot_still_arrives(mesh: Mesh) -> None:
    r1 = Topics("R1")
    events = Collector(mesh.session, r1.events)
    mesh.spawn("agent", ["agent", "--lockstep"], wait_for=r1.alive("agent"))  # its planner is up first
    first = routes.wire_status(mesh.session, "R1", "agent")["values"]
    assert first["planner_state"] == "starting" and first["planner_restarts"] == 0.0
    pid = int(first["planner_pid"])
    os.kill(pid, signal.SIGKILL)  # the agent's own child: started by a process this test started
    flags = ["--world", str(FIGURE1), "--max-time", "10", "--lockstep-timeout", "120"]
    sim = mesh.spawn("sim", ["sim", "--lockstep", *flags])
    assert sim.proc is not None and sim.proc.wait(timeout=180) == 0, sim.tail()
    assert events.wait_for(lambda c: "arrival" in kinds(c, "sim"), 10.0), kinds(events, "sim")
    assert "collision" not in kinds(events, "sim")
    assert "planner-restarted" in kinds(events)
    values = routes.wire_status(mesh.session, "R1", "agent")["values"]
    assert values["planner_restarts"] >= 1.0 and values["planner_pid"] != float(pid)
    assert values["planner_answers"] >= 1.0 and values["planner_state"] == "up"
    plans = [m.text for m in events.messages(EventMsg) if m.kind == "new-plan"]
    assert any("by planner@R1" in t for t in plans), plans  # the restarted planner planned


@pytest.mark.live
def test_a_planner_that_stops_answering_is_started_again(mesh: Mesh) -> None:
    r1 = Topics("R1")
    events = Collector(mesh.session, r1.events)
    mesh.spawn("agent", ["agent"], wait_for=r1.alive("agent"))  # its planner is up first
    pid = int(routes.wire_status(mesh.session, "R1", "agent")["values"]["planner_pid"])
    os.kill(pid, signal.SIGSTOP)  # hung: alive, holding its token, answering nothing
    try:
        assert events.wait_for(lambda c: "planner-restarted" in kinds(c), 60.0), kinds(events)
    finally:
        with contextlib.suppress(ProcessLookupError):  # the agent has ended it by now (SIGKILL)
            os.kill(pid, signal.SIGCONT)
    said = next(m for m in events.messages(EventMsg) if m.kind == "planner-restarted")
    assert "did not answer 3 status queries in a row" in said.text
    values = routes.wire_status(mesh.session, "R1", "agent")["values"]
    assert values["planner_restarts"] == 1.0 and values["planner_pid"] != float(pid)


@pytest.mark.live
def test_four_robots_sharing_one_planner_through_a_router_all_arrive(mesh: Mesh) -> None:
    robots = ["R1", "R2", "R3", "R4"]
    port = free_tcp_port()
    hub = endpoint(port)
    client = ["--mode", "client", "--connect", hub, "--config", ""]

    def start(name: str, args: list[str]) -> Child:
        child = Child(name, [*PUG, *args], mesh.out / f"{name}.txt")
        child.start()
        mesh.children.append(child)  # stopped by PID with the others
        return child

    # the router links to the test's own session, so the test hears everything routed
    own = mesh.processes.endpoints[0]
    router = start(
        "router",
        [
            "router",
            "--robot",
            "fleet",
            "--listen",
            hub,
            "--connect",
            own,
            "--no-multicast-scouting",
            "--config",
            "",
        ],
    )
    assert mesh.processes.started(router, "pug/fleet/alive/router"), router.tail()
    planner = start("planner", ["planner", "--service", "fleet", *client])
    assert mesh.processes.started(planner, "pug/fleet/alive/planner"), planner.tail()
    events = {r: Collector(mesh.session, Topics(r).events, r) for r in robots}
    agents = [
        start(f"agent-{r}", ["agent", "--robot", r, "--lockstep", "--planner-at", "fleet", *client])
        for r in robots
    ]
    for r, a in zip(robots, agents, strict=True):
        assert mesh.processes.started(a, Topics(r).alive("agent"), 60.0), a.tail()
    flags = ["--world", str(FIGURE1), "--max-time", "10", "--lockstep", "--lockstep-timeout", "120"]
    sims = [start(f"sim-{r}", ["sim", "--robot", r, *flags, *client]) for r in robots]
    for s in sims:
        assert s.proc is not None and s.proc.wait(timeout=300) == 0, s.tail()
    for r in robots:
        assert events[r].wait_for(lambda c: "arrival" in kinds(c, "sim"), 10.0), (r, kinds(events[r], "sim"))
        assert "collision" not in kinds(events[r], "sim"), r
        plans = [m.text for m in events[r].messages(EventMsg) if m.kind == "new-plan"]
        assert any("by planner@fleet" in t for t in plans), (r, plans)
    status = routes.wire_status(mesh.session, "fleet", "planner")["values"]
    assert status["robots"] == 4.0 and status["requests_refused"] == 0.0


def test_a_reply_for_another_robot_is_a_counted_reject_and_no_plan(
    pair: tuple[zenoh.Session, zenoh.Session],
) -> None:
    from pug_agent.transport.codec import IntentionItem, encode

    def impostor(query: zenoh.Query) -> None:  # answers for R9 whoever asks
        move = (IntentionItem("move-to", ("R9", "O3")),)
        query.reply(query.key_expr, encode(PlanReplyMsg(0, 1.0, "R9", "ab" * 32, 1.0, move, publisher="x-1")))

    _served = pair[0].declare_queryable("pug/shared/plan/motion", impostor)
    _token = pair[0].liveliness().declare_token("pug/shared/alive/planner")
    remote, said = asker(pair[1])
    remote.lockstep, remote.wait = False, 0.0  # one try: no answer for R1 is no plan
    kb = load_knowledge([ROBOT2D], 1).kb
    with pytest.raises(PlannerError) as info:
        remote.motion(read_percepts(TABLE1), Interpreter(kb, 0.5), Ledger())
    assert info.value.code == "silent" and said[-1][0] == "planner-down"
    count = remote.counters.get("pug/shared/plan/motion")
    assert count.reasons == {"refused": 1} and "a reply for robot R9, not R1" in count.last_reject


@pytest.mark.parametrize(
    ("flags", "says"),
    [
        (["--planner-at", "fleet", "--planning", "threads"], "--planner-at asks a planner service"),
        (["--planner-at", "fleet", "--planner", "goals"], "--planner-at asks a planner service"),
        (["--planner-at", "a b"], "--planner-at must be 1 to 64 letters"),
    ],
)
def test_planner_flags_that_contradict_or_are_no_service_name_exit_2(
    flags: list[str], says: str, capsys: pytest.CaptureFixture[str]
) -> None:
    from pug_agent import cli

    assert cli.main(["agent", *flags, "--duration", "0.1"]) == 2
    assert says in capsys.readouterr().err
