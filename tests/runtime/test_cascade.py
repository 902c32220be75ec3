"""The cascade's levels without a network: a board, recorded outputs, explicit times."""

from __future__ import annotations

from typing import Any

import pytest

from pug_agent.cycle import Interpreter
from pug_agent.knowledge import read_percepts
from pug_agent.memory import Entity
from pug_agent.motives import Ledger
from pug_agent.runtime.cascade import (
    BeliefLevel,
    Board,
    MonitorLevel,
    MotionLevel,
    PerceptSample,
    StateLevel,
    TaskLevel,
    goal_agenda,
    goal_planner,
    intentions_for,
)
from pug_agent.skills import Controls, Intention, parse_intentions
from tests.conftest import TABLE1


class Recorder:
    def __init__(self) -> None:
        self.controls: list[tuple[Controls, PerceptSample | None, str]] = []
        self.events: list[tuple[str, str, dict[str, Any]]] = []
        self.traces: list[tuple[str, int, list[Any]]] = []

    def control(self, controls: Controls, sample: PerceptSample | None, note: str) -> None:
        self.controls.append((controls, sample, note))

    def event(self, kind: str, text: str, data: dict[str, Any]) -> None:
        self.events.append((kind, text, data))

    def trace(self, level: str, cycle: int, items: list[Any]) -> None:
        self.traces.append((level, cycle, items))

    def kinds(self) -> list[str]:
        return [e[0] for e in self.events]


@pytest.fixture
def interp(robot_kb: Any) -> Interpreter:
    return Interpreter(robot_kb)


def sample(entities: list[Entity], seq: int = 0, at: float = 0.0) -> PerceptSample:
    return PerceptSample(entities, seq, 0.0, at)


def test_intentions_for_binds_the_target_id(interp: Interpreter) -> None:
    assert intentions_for(interp.kb, ("robot-at", ("R1", "O3"))) == [Intention("move-to", ("R1", "O3"))]
    assert intentions_for(interp.kb, ("robot-facing", ("R1", "O2"))) == [Intention("turn-to", ("R1", "O2"))]
    assert intentions_for(interp.kb, ("robot-at", "R1")) == []
    assert intentions_for(interp.kb, ("nothing", ("R1", "O3"))) == []


def test_goal_planner_on_table1(interp: Interpreter) -> None:
    plan = goal_planner(read_percepts(TABLE1), interp, Ledger())
    assert plan == parse_intentions("(move-to R1 O3)")
    assert goal_agenda(read_percepts(TABLE1), interp, Ledger()) == [("robot-at", ("R1", "O3"))]


def test_state_level_publishes_the_cycle_controls(interp: Interpreter) -> None:
    board, out = Board(), Recorder()
    BeliefLevel(interp, board, out).step(sample(read_percepts(TABLE1), seq=7, at=10.0), 10.0)
    board.set_plan(parse_intentions("(move-to R1 O3) (turn-to R1 O3)"), "test", "", 10.0, 0.0)
    outcome = StateLevel(interp, board, out, "R1").step(10.01)
    controls, smp, note = out.controls[-1]
    assert note == "" and smp is not None and smp.seq == 7
    assert controls[("robot", "R1")]["move-rate"] == pytest.approx(0.3 * (1 - (1 - 5.45 / 10)))
    assert controls[("robot", "R1")]["turn-rate"] == 0.0
    assert [r.applicable for r in outcome.intentions] == [True, True]
    assert {t[0] for t in out.traces} == {"beliefs", "intentions"}


def test_stale_percepts_give_zero_control_said_once(interp: Interpreter) -> None:
    board, out = Board(), Recorder()
    state = StateLevel(interp, board, out, "R1", stale_after=0.5)
    state.step(0.0)  # nothing received yet
    assert out.controls[-1][2] == "stale-percepts"
    assert out.controls[-1][0] == {("robot", "R1"): {"move-rate": 0.0, "turn-rate": 0.0}}
    BeliefLevel(interp, board, out).step(sample(read_percepts(TABLE1), at=1.0), 1.0)
    board.set_plan(parse_intentions("(move-to R1 O3)"), "test", "", 1.0, 0.0)
    state.step(1.2)
    assert out.controls[-1][2] == "" and out.controls[-1][0][("robot", "R1")]["move-rate"] > 0
    state.step(1.6)
    state.step(1.65)
    assert [c[2] for c in out.controls] == ["stale-percepts", "", "stale-percepts", "stale-percepts"]
    assert out.kinds() == ["stale-percepts", "percepts-resumed", "stale-percepts"]


def test_monitor_sees_negative_utility_appear(interp: Interpreter) -> None:
    board, out = Board(), Recorder()
    asked: list[str] = []
    monitor = MonitorLevel(board, out, asked.append)
    state = StateLevel(interp, board, out, "R1")
    belief = BeliefLevel(interp, board, out)
    board.set_plan(parse_intentions("(move-to R1 O3)"), "test", "", 0.0, 0.0)
    percepts = read_percepts(TABLE1)
    belief.step(sample(percepts, at=0.0), 0.0)
    state.step(0.0)
    assert monitor.step(0.0) is None
    # the robot now overlaps O1: the maintenance motive gives -20
    for e in percepts:
        if e.id == "O1":
            e.attrs["distance"] = 0.5
    belief.step(sample(percepts, seq=1, at=0.1), 0.1)
    state.step(0.1)
    failure = monitor.step(0.1)
    assert failure is not None and failure.kind == "negative-utility"
    assert asked and "approaching" in asked[0]
    assert "plan-failing" in out.kinds()


def test_monitor_sees_no_progress_and_inapplicable(interp: Interpreter) -> None:
    board, out = Board(), Recorder()
    asked: list[str] = []
    monitor = MonitorLevel(board, out, asked.append, progress_window=1.0, cooldown=10.0)
    state = StateLevel(interp, board, out, "R1", stale_after=100.0)
    BeliefLevel(interp, board, out).step(sample(read_percepts(TABLE1)), 0.0)
    board.set_plan(parse_intentions("(move-to R1 O3)"), "test", "", 0.0, 0.0)
    t = 0.0
    for _ in range(12):  # the percepts never change: no progress
        state.step(t)
        monitor.step(t)
        t += 0.1
    assert [a.split(":")[0] for a in asked] == ["no-progress"]
    # O3 behind the robot: move-to is not applicable
    behind = read_percepts(TABLE1)
    for e in behind:
        if e.id == "O3":
            e.attrs["angle"] = 170.0
    BeliefLevel(interp, board, out).step(sample(behind, seq=2, at=t), t)
    board.set_plan(parse_intentions("(move-to R1 O3)"), "test", "again", t, 0.0)
    for _ in range(8):
        state.step(t)
        monitor.step(t)
        t += 0.1
    assert asked[-1].startswith("inapplicable")


def test_motion_level_makes_plans_and_falls_back(interp: Interpreter) -> None:
    board, out = Board(), Recorder()
    BeliefLevel(interp, board, out).step(sample(read_percepts(TABLE1)), 0.0)

    def broken(*_: object) -> list[Intention]:
        raise RuntimeError("planner bug")

    motion = MotionLevel(broken, Interpreter(interp.kb), board, out)
    plan = motion.step(0.0, lambda: 0.0)
    assert plan is not None and plan.source == "fallback" and plan.version == 1
    assert plan.intentions == tuple(parse_intentions("(move-to R1 O3)"))
    assert "planner-error" in out.kinds() and "new-plan" in out.kinds()
    motion.planner = goal_planner
    again = motion.step(1.0, lambda: 1.0)
    assert again is not None and again.version == 1  # same intentions, same plan


def test_task_level_sets_the_agenda(interp: Interpreter) -> None:
    board, out = Board(), Recorder()
    BeliefLevel(interp, board, out).step(sample(read_percepts(TABLE1)), 0.0)
    agenda = TaskLevel(goal_agenda, interp, board, out).step(0.0)
    assert agenda == (("robot-at", ("R1", "O3")),)
    assert board.task_goals == agenda


def test_motion_level_plans_for_the_first_pending_goal_of_the_agenda(interp: Interpreter) -> None:
    board, out = Board(), Recorder()
    BeliefLevel(interp, board, out).step(sample(read_percepts(TABLE1)), 0.0)
    StateLevel(interp, board, out, "R1").step(0.0)
    seen: list[object] = []

    def planner(
        percepts: object, interpreter: Interpreter, ledger: Ledger, goals: object = None
    ) -> list[Intention]:
        seen.append(goals)
        return goal_planner(read_percepts(TABLE1), interpreter, ledger, goals)  # type: ignore[arg-type]

    motion = MotionLevel(planner, interp, board, out)
    motion.step(0.0, lambda: 0.0)  # no agenda yet: every pending goal
    board.task_goals = (("robot-at", ("R1", "O2")), ("robot-at", ("R1", "O3")))  # O2 is no goal: skipped
    plan = motion.step(1.0, lambda: 1.0)
    assert seen == [None, frozenset({("robot-at", ("R1", "O3"))})]
    assert plan is not None and plan.intentions == tuple(parse_intentions("(move-to R1 O3)"))


def test_the_planning_package_adapters(interp: Interpreter) -> None:
    from pug_agent.runtime.planners import resolve_planners

    motion, mname, task, tname = resolve_planners()
    assert (mname, tname) == ("motion-planner", "task-planner")
    percepts = read_percepts(TABLE1)
    assert task(percepts, interp, Ledger()) == [("robot-at", ("R1", "O3"))]
    plan = motion(percepts, interp, Ledger(), goals={("robot-at", ("R1", "O3"))})
    assert Intention("move-to", ("R1", "O3")) in plan
    assert resolve_planners("goals")[1] == "goal-fallback"
