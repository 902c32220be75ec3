"""The cascade live, as the paper describes it: predictions monitored, task plans executed.

The simulator and the agent as child processes on loopback Zenoh; every wait is on messages, bounded
by deadlines that only turn a hang into a failure.  How many state cycles a reaction takes is counted
on the agent's own control messages (each names the percepts it was computed from), not on a clock.
"""

from __future__ import annotations

import pytest

from pug_agent.transport.codec import ControlMsg, EventMsg, TraceMsg, WorldMsg
from pug_agent.transport.topics import Topics
from pug_sim.faults import Fault, send
from tests.conftest import ROOT
from tests.transport.loopback import Collector

from .mesh import Mesh

pytestmark = pytest.mark.live

R1 = Topics("R1")
KNOWLEDGE = ROOT / "knowledge"
FIGURE1 = KNOWLEDGE / "robot2d" / "scenes" / "figure1.world.lisp"
ERRANDS = KNOWLEDGE / "errands" / "scenes" / "deliver.world.lisp"
OFFICE = KNOWLEDGE / "delivery" / "scenes" / "office.world.lisp"


def events(c: Collector, kind: str) -> list[EventMsg]:
    return [m for m in c.messages(EventMsg) if m.kind == kind]


def robot_x(m: WorldMsg) -> float:
    return float(next(e for e in m.items if e.type == "robot").attributes["x"])


def test_a_pushed_robot_is_flagged_as_diverging_within_two_state_cycles_and_the_agent_replans(
    mesh: Mesh,
) -> None:
    said = Collector(mesh.session, R1.events)
    controls = Collector(mesh.session, R1.control)
    traces = Collector(mesh.session, R1.trace_all)
    world = Collector(mesh.session, R1.world)
    # in lockstep, so that what the agent predicted for each sample does not depend on the machine's load
    mesh.spawn("agent", ["agent", "--lockstep"], wait_for="pug/R1/alive/agent")
    mesh.spawn("sim", ["sim", "--world", str(FIGURE1), "--lockstep"], wait_for="pug/R1/alive/sim")
    assert world.wait_for(lambda c: any(robot_x(m) > 0.8 for m in c.messages(WorldMsg)), 30.0)
    assert send(mesh.session, "R1", Fault("push", {"dy": 0.5}), timeout=20.0) is not None
    assert said.wait_for(lambda c: bool(events(c, "pushed")))  # the reply may come before the event
    (pushed,) = events(said, "pushed")
    first = int(pushed.data["percept_seq"])  # the first percepts the push shows in

    def flagged(c: Collector) -> list[EventMsg]:
        return [m for m in events(c, "diverging") if int(m.data["percept_seq"]) >= first]

    assert said.wait_for(lambda c: bool(flagged(c)), 20.0), [m.text for m in said.messages(EventMsg)]
    diverging = flagged(said)[0]
    seen = int(diverging.data["percept_seq"])
    assert controls.wait_for(lambda c: any(m.percept_seq == seen for m in c.messages(ControlMsg)))
    # the state cycles, in order, by the percepts each used: the divergence is on the first or second
    # cycle that saw the push (in lockstep a sample between two state cycles is answered with the
    # previous cycle's controls, note "held": no cycle of its own)
    cycles: list[int] = []
    for m in controls.messages(ControlMsg):
        if m.note == "held":
            continue
        if m.percept_seq is not None and m.percept_seq >= first and m.percept_seq not in cycles:
            cycles.append(m.percept_seq)
    assert cycles.index(seen) <= 1, (cycles[:5], seen)

    # the agent replans at once: a path made from the pushed percepts
    def replanned(c: Collector) -> bool:
        return any(
            m.level == "trajectory" and m.items[0].values["percept_seq"] >= seen for m in c.messages(TraceMsg)
        )

    assert traces.wait_for(replanned, 20.0)
    # the trace shows predicted against observed, beyond what is allowed
    monitor = next(
        m
        for m in traces.messages(TraceMsg)
        if m.level == "monitor" and any(i.name == "diverging" for i in m.items)
    )
    attr = str(diverging.data["attribute"])
    predicted = float(diverging.data["predicted"])
    observed = float(diverging.data["observed"])
    assert abs(observed - predicted) > float(diverging.data["limit"])
    kinds = {(i.kind, i.name) for i in monitor.items}
    assert {("predicted", "object"), ("observed", "object")} <= kinds
    assert any(i.kind == "observed" and i.values.get(attr) == observed for i in monitor.items)
    assert any(m.level == "predictions" for m in traces.messages(TraceMsg))


def test_the_errands_task_plan_is_executed_live_both_goals_paid_in_the_planned_order(mesh: Mesh) -> None:
    said = Collector(mesh.session, R1.events)
    traces = Collector(mesh.session, R1.trace("tasks"))
    kb = [str(KNOWLEDGE / "robot2d"), str(KNOWLEDGE / "errands")]
    mesh.spawn("agent", ["agent", *kb, "--lockstep"], wait_for="pug/R1/alive/agent")
    mesh.spawn("sim", ["sim", "--world", str(ERRANDS), "--lockstep"], wait_for="pug/R1/alive/sim")
    assert said.wait_for(lambda c: len(events(c, "achieved")) >= 2, 120.0), [
        m.text for m in said.messages(EventMsg)
    ]
    assert traces.wait_for(lambda c: bool(c.messages(TraceMsg)))  # a key of its own: no order with events
    plan = traces.messages(TraceMsg)[0]  # the task plan the agent executes
    order = [tuple(i.args) for i in plan.items if i.kind == "goal"]
    assert order == [("R1", "P"), ("R1", "D")]
    paid = [m.text.split(" achieved")[0] for m in events(said, "achieved")]
    assert paid == ["(robot-at R1 P)", "(robot-at R1 D)"]
    assert [m.data["utility"] for m in events(said, "achieved")] == [5.0, 20.0]  # D with the cargo on board
    assert [m.text for m in events(said, "segment")] == ["segment 2/2 for (robot-at R1 D) started"]
    assert said.wait_for(lambda c: {m.data.get("object") for m in events(c, "arrival")} >= {"P", "D"}, 20.0)
    assert [m.data["object"] for m in events(said, "arrival")] == ["P", "D"]
    assert events(said, "collision") == []


def test_the_delivery_s_composite_skills_run_live_through_the_door_the_package_and_the_place(
    mesh: Mesh,
) -> None:
    said = Collector(mesh.session, R1.events)
    traces = Collector(mesh.session, R1.trace("intentions"))
    kb = [str(KNOWLEDGE / "robot2d"), str(KNOWLEDGE / "delivery")]
    mesh.spawn("agent", ["agent", *kb, "--lockstep"], wait_for="pug/R1/alive/agent")
    mesh.spawn("sim", ["sim", "--world", str(OFFICE), "--lockstep"], wait_for="pug/R1/alive/sim")
    paid = said.wait_for(lambda c: bool(events(c, "achieved")), 120.0)
    assert paid, [m.text for m in said.messages(EventMsg)]
    assert [m.text for m in events(said, "achieved")] == ["(delivered R1 P S D) achieved: paid +20"]
    three = {"S", "P", "D"}
    assert said.wait_for(lambda c: {m.data.get("object") for m in events(c, "arrival")} >= three, 20.0)
    # first the door, then the package, then the place (on the way back it passes the door again)
    assert list(dict.fromkeys(m.data["object"] for m in events(said, "arrival"))) == ["S", "P", "D"]
    assert events(said, "collision") == []
    # the state level's trace names the parts under way, each with its depth and position
    assert traces.wait_for(lambda c: any(i.kind == "part" for m in c.messages(TraceMsg) for i in m.items))
    parts = {(i.name, tuple(i.args)) for m in traces.messages(TraceMsg) for i in m.items if i.kind == "part"}
    assert {("fetch", ("R1", "P", "S")), ("go-to", ("R1", "S")), ("head-for", ("R1", "D"))} <= parts
