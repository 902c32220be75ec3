"""The cascade's levels without a network: a board, recorded outputs, explicit times."""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from typing import Any, TypeVar

import pytest

from pug_agent.cycle import Interpreter
from pug_agent.knowledge import read_percepts
from pug_agent.memory import Entity
from pug_agent.motives import Ledger
from pug_agent.runtime.board import Agenda, Board, PerceptSample, Segment
from pug_agent.runtime.levels.belief import BeliefLevel
from pug_agent.runtime.levels.monitor import MonitorLevel
from pug_agent.runtime.levels.motion import MotionLevel, goal_planner, intentions_for
from pug_agent.runtime.levels.state import StateLevel
from pug_agent.runtime.levels.task import TaskLevel, goal_agenda, start_segment
from pug_agent.runtime.trace import Tracer, tick
from pug_agent.skills import Controls, Intention, parse_intentions
from tests.conftest import TABLE1

R = TypeVar("R")


class Recorder:
    """The cascade's outputs, collected; ``run`` steps a level and shows its report to a tracer."""

    def __init__(self) -> None:
        self.controls: list[tuple[Controls, PerceptSample | None, str]] = []
        self.events: list[tuple[str, str, dict[str, Any]]] = []
        self.traces: list[tuple[str, int, list[Any]]] = []
        self.tracer = Tracer(self)

    def run(self, step: Callable[..., R], *args: Any) -> R:
        return tick([self.tracer], step, *args)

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
    assert goal_agenda(read_percepts(TABLE1), interp, Ledger()) == [
        Segment(("robot-at", ("R1", "O3")), tuple(parse_intentions("(move-to R1 O3)")))
    ]


def test_state_level_publishes_the_cycle_controls(interp: Interpreter) -> None:
    board, out = Board(), Recorder()
    out.run(BeliefLevel(interp, board).step, sample(read_percepts(TABLE1), seq=7, at=10.0), 10.0)
    board.set_plan(parse_intentions("(move-to R1 O3) (turn-to R1 O3)"), "test", "", 10.0, 0.0)
    outcome = out.run(StateLevel(interp, board, out.control, "R1").step, 10.01)
    controls, smp, note = out.controls[-1]
    assert note == "" and smp is not None and smp.seq == 7
    assert controls[("robot", "R1")]["move-rate"] == pytest.approx(0.3 * (1 - (1 - 5.45 / 10)))
    assert controls[("robot", "R1")]["turn-rate"] == 0.0
    assert [r.applicable for r in outcome.intentions] == [True, True]
    assert {t[0] for t in out.traces} == {"beliefs", "intentions"}


def test_tracing_is_attached_from_outside_the_levels(interp: Interpreter) -> None:
    board, out = Board(), Recorder()
    state = StateLevel(interp, board, out.control, "R1", stale_after=0.5)
    reports: list[object] = [state.step(0.0)]  # no visitor: the control goes out, nothing is said
    reports.append(BeliefLevel(interp, board).step(sample(read_percepts(TABLE1), at=0.0), 0.0))
    board.set_plan(parse_intentions("(move-to R1 O3)"), "test", "", 0.0, 0.0)
    reports.append(state.step(0.01))
    assert [c[2] for c in out.controls] == ["stale-percepts", ""]
    assert out.events == [] and out.traces == []
    for r in reports:  # the same reports, shown to a tracer, become the events and the traces
        out.tracer.visit(r)
    assert out.kinds() == ["stale-percepts", "percepts-resumed"]
    assert [t[0] for t in out.traces] == ["intentions", "beliefs", "intentions"]


def test_stale_percepts_give_zero_control_said_once(interp: Interpreter) -> None:
    board, out = Board(), Recorder()
    state = StateLevel(interp, board, out.control, "R1", stale_after=0.5)
    out.run(state.step, 0.0)  # nothing received yet
    assert out.controls[-1][2] == "stale-percepts"
    assert out.controls[-1][0] == {("robot", "R1"): {"move-rate": 0.0, "turn-rate": 0.0}}
    out.run(BeliefLevel(interp, board).step, sample(read_percepts(TABLE1), at=1.0), 1.0)
    board.set_plan(parse_intentions("(move-to R1 O3)"), "test", "", 1.0, 0.0)
    out.run(state.step, 1.2)
    assert out.controls[-1][2] == "" and out.controls[-1][0][("robot", "R1")]["move-rate"] > 0
    out.run(state.step, 1.6)
    out.run(state.step, 1.65)
    assert [c[2] for c in out.controls] == ["stale-percepts", "", "stale-percepts", "stale-percepts"]
    assert out.kinds() == ["stale-percepts", "percepts-resumed", "stale-percepts"]


def test_monitor_sees_negative_utility_appear(interp: Interpreter) -> None:
    board, out = Board(), Recorder()
    asked: list[str] = []
    monitor = MonitorLevel(board, asked.append)
    state = StateLevel(interp, board, out.control, "R1")
    belief = BeliefLevel(interp, board)
    board.set_plan(parse_intentions("(move-to R1 O3)"), "test", "", 0.0, 0.0)
    percepts = read_percepts(TABLE1)
    out.run(belief.step, sample(percepts, at=0.0), 0.0)
    out.run(state.step, 0.0)
    assert out.run(monitor.step, 0.0) is None
    # the robot now overlaps O1: the maintenance motive gives -20
    for e in percepts:
        if e.id == "O1":
            e.attrs["distance"] = 0.5
    out.run(belief.step, sample(percepts, seq=1, at=0.1), 0.1)
    out.run(state.step, 0.1)
    failure = out.run(monitor.step, 0.1)
    assert failure is not None and failure.kind == "negative-utility"
    assert asked and "approaching" in asked[0]
    assert "plan-failing" in out.kinds()


def test_monitor_sees_no_progress_and_inapplicable(interp: Interpreter) -> None:
    board, out = Board(), Recorder()
    asked: list[str] = []
    monitor = MonitorLevel(board, asked.append, progress_window=1.0, cooldown=10.0)
    state = StateLevel(interp, board, out.control, "R1", stale_after=100.0)
    out.run(BeliefLevel(interp, board).step, sample(read_percepts(TABLE1)), 0.0)
    board.set_plan(parse_intentions("(move-to R1 O3)"), "test", "", 0.0, 0.0)
    t = 0.0
    for _ in range(12):  # the percepts never change: no progress
        out.run(state.step, t)
        out.run(monitor.step, t)
        t += 0.1
    assert [a.split(":")[0] for a in asked] == ["no-progress"]
    # O3 behind the robot: move-to is not applicable
    behind = read_percepts(TABLE1)
    for e in behind:
        if e.id == "O3":
            e.attrs["angle"] = 170.0
    out.run(BeliefLevel(interp, board).step, sample(behind, seq=2, at=t), t)
    board.set_plan(parse_intentions("(move-to R1 O3)"), "test", "again", t, 0.0)
    for _ in range(8):
        out.run(state.step, t)
        out.run(monitor.step, t)
        t += 0.1
    assert asked[-1].startswith("inapplicable")


def test_motion_level_makes_plans_and_falls_back(interp: Interpreter) -> None:
    board, out = Board(), Recorder()
    out.run(BeliefLevel(interp, board).step, sample(read_percepts(TABLE1)), 0.0)

    def broken(*_: object) -> list[Intention]:
        raise RuntimeError("planner bug")

    motion = MotionLevel(broken, Interpreter(interp.kb), board)
    plan = out.run(motion.step, 0.0, lambda: 0.0).plan
    assert plan is not None and plan.source == "fallback" and plan.version == 1
    assert plan.intentions == tuple(parse_intentions("(move-to R1 O3)"))
    assert "planner-error" in out.kinds() and "new-plan" in out.kinds()
    motion.planner = goal_planner
    again = out.run(motion.step, 1.0, lambda: 1.0).plan
    assert again is not None and again.version == 1  # same intentions, same plan


def test_task_level_sets_the_agenda_and_starts_its_first_segment(interp: Interpreter) -> None:
    board, out = Board(), Recorder()
    out.run(BeliefLevel(interp, board).step, sample(read_percepts(TABLE1)), 0.0)
    task = TaskLevel(goal_agenda, interp, board)
    report = out.run(task.step, 0.0)
    assert report.agenda is not None and board.agenda == report.agenda
    assert report.agenda.goals == (("robot-at", ("R1", "O3")),) and report.agenda.index == 0
    assert report.new and report.plan is board.plan and board.plan.source == "task"
    assert board.plan.intentions == tuple(parse_intentions("(move-to R1 O3)"))
    assert "segment 1/1 for (robot-at R1 O3)" in board.plan.reason
    assert {"task-plan", "new-plan"} <= set(out.kinds())
    again = out.run(task.step, 1.0)  # the same task plan: nothing changes
    assert not again.changed and board.plan.version == report.plan.version


def test_motion_level_plans_for_the_segment_under_way_and_keeps_it_on_periodic_runs(
    interp: Interpreter,
) -> None:
    board, out = Board(), Recorder()
    out.run(BeliefLevel(interp, board).step, sample(read_percepts(TABLE1)), 0.0)
    out.run(StateLevel(interp, board, out.control, "R1").step, 0.0)
    seen: list[object] = []
    answers = [FIGURE1_PLAN, FIGURE1_PLAN, "(move-to R1 O3)"]

    def planner(
        percepts: object, interpreter: Interpreter, ledger: Ledger, goals: object = None
    ) -> list[Intention]:
        seen.append(goals)
        return parse_intentions(answers[len(seen) - 1])

    motion = MotionLevel(planner, interp, board)
    out.run(motion.step, 0.0, lambda: 0.0)  # no task plan yet: every pending goal
    assert seen == [None] and board.path is not None and board.path.plan_version == board.plan.version
    o3 = ("robot-at", ("R1", "O3"))
    turn = tuple(parse_intentions("(turn-to R1 O3)"))
    _, plan, new = start_segment(board, Agenda((Segment(o3, turn),), epoch=0, generation=0), 1.0, "task")
    assert new and plan is not None and board.plan.intentions == turn
    report = out.run(motion.step, 1.0, lambda: 1.0)  # periodic: the segment's plan stands, its path made
    assert seen == [None] and not report.searched and board.plan.intentions == turn
    assert board.path is not None and board.path.plan_version == board.plan.version
    assert out.traces[-1][0] == "trajectory"
    motion.request("plan-failing: no-progress")  # asked: it plans, for the segment's goal alone
    plan = out.run(motion.step, 2.0, lambda: 2.0).plan  # turning on the spot reaches nothing: replaced
    assert seen == [None, frozenset({o3})]
    assert plan is not None and plan.intentions == tuple(parse_intentions(FIGURE1_PLAN))
    motion.request("plan-failing: no-progress")
    report = out.run(motion.step, 3.0, lambda: 3.0)  # straight through O1 does worse: the plan stays
    assert report.kept and not report.new and board.plan is plan
    assert "does no better" in report.reason and out.kinds()[-1] == "plan-kept"


FIGURE1_PLAN = "(move-to R1 O3) (turn-to R1 O3) (avoid-on-left R1 O1) (avoid-on-right R1 O2)"


def test_the_planning_package_adapters(interp: Interpreter) -> None:
    from pug_agent.runtime.levels.motion import intentions_of
    from pug_agent.runtime.planners import resolve_planners

    motion, mname, task, tname = resolve_planners()
    assert (mname, tname) == ("motion-planner", "task-planner")
    percepts = read_percepts(TABLE1)
    (segment,) = task(percepts, interp, Ledger())
    assert segment.goal == ("robot-at", ("R1", "O3")) and segment.utility == 10.0
    assert Intention("avoid-on-left", ("R1", "O1")) in segment.intentions
    plan = intentions_of(motion(percepts, interp, Ledger(), goals={("robot-at", ("R1", "O3"))}))
    assert Intention("move-to", ("R1", "O3")) in plan
    assert resolve_planners("goals")[1] == "goal-fallback"


# --------------------------------------------------------------------------- restarts and reloads


def test_discontinuity_rules() -> None:
    from pug_agent.runtime.restarts import discontinuity

    def s(seq: int, stamp: float, received: float, source: str = "") -> PerceptSample:
        return PerceptSample([], seq, stamp, received, source)

    prev = s(10, 100.0, 50.0)
    assert discontinuity(None, prev, 0.5) is None  # the first sample: the agent plans from it anyway
    assert discontinuity(prev, s(11, 100.02, 50.02), 0.5) is None
    assert discontinuity(prev, s(40, 100.4, 50.4), 0.5) is None  # samples skipped, no outage
    assert "resumed after 2.00 s" in (discontinuity(prev, s(11, 102.0, 52.0), 0.5) or "")
    assert "new publisher (B)" in (discontinuity(prev, s(11, 100.02, 50.02, "B"), 0.5) or "")
    assert "seq 0 after 10" in (discontinuity(prev, s(0, 100.02, 50.02), 0.5) or "")
    assert "seq 10 after 10" in (discontinuity(prev, s(10, 100.02, 50.02), 0.5) or "")
    assert "jumped by +60.00 s" in (discontinuity(prev, s(11, 160.0, 50.02), 0.5) or "")
    assert "jumped by -3.00 s" in (discontinuity(prev, s(11, 97.0, 50.02), 0.5) or "")


def _moved(percepts: list[Entity], target_angle: float) -> list[Entity]:
    out = [Entity(e.type, e.id, dict(e.attrs)) for e in percepts]
    for e in out:
        if e.id == "O3":
            e.attrs["angle"] = target_angle
    return out


def test_a_restart_drops_the_plan_sends_zero_until_a_fresh_plan_and_asks_for_one(interp: Interpreter) -> None:
    board, out = Board(), Recorder()
    restarts: list[str] = []
    belief = BeliefLevel(interp, board, resume_after=0.5, on_restart=restarts.append)
    state = StateLevel(interp, board, out.control, "R1", stale_after=0.5)
    motion = MotionLevel(goal_planner, interp, board)
    percepts = read_percepts(TABLE1)
    out.run(belief.step, sample(percepts, seq=1, at=0.0), 0.0)
    assert restarts == [] and board.epoch == 0
    out.run(state.step, 0.0)
    assert out.controls[-1][2] == "awaiting-plan"  # no plan yet: zero, said as such
    assert set(out.controls[-1][0][("robot", "R1")].values()) == {0.0}
    before = out.run(motion.step, 0.0, lambda: 0.0).plan
    assert before is not None and before.epoch == 0
    out.run(state.step, 0.05)
    assert out.controls[-1][2] == "" and out.controls[-1][0][("robot", "R1")]["move-rate"] > 0

    # a simulator restarted: its seq starts again, 3 s later
    out.run(belief.step, sample(percepts, seq=0, at=3.0), 3.0)
    assert board.epoch == 1 and len(restarts) == 1 and "resumed after 3.00 s" in restarts[0]
    assert board.plan.hold and board.plan.intentions == () and board.plan.version == before.version + 1
    assert board.agenda is None
    assert "percepts-restarted" in out.kinds()
    out.run(state.step, 3.01)
    controls, smp, note = out.controls[-1]
    assert note == "awaiting-plan" and smp is not None and smp.seq == 0
    assert set(controls[("robot", "R1")].values()) == {0.0}
    assert board.outcome is not None and board.outcome.waiting
    assert out.run(MonitorLevel(board, lambda _: None).step, 3.01) is None  # nothing to judge while waiting

    plan = out.run(motion.step, 3.02, lambda: 3.02).plan
    assert plan is not None and plan.epoch == 1 and not plan.hold
    out.run(state.step, 3.05)
    assert out.controls[-1][2] == "" and out.controls[-1][0][("robot", "R1")]["move-rate"] > 0


def test_a_plan_made_from_percepts_before_a_restart_is_discarded(interp: Interpreter) -> None:
    board, out = Board(), Recorder()
    belief = BeliefLevel(interp, board, resume_after=0.5)
    percepts = read_percepts(TABLE1)
    out.run(belief.step, sample(percepts, seq=1, at=0.0), 0.0)

    def planner_during_which_the_percepts_restart(
        percepts: Any, interpreter: Interpreter, ledger: Ledger, goals: Any = None
    ) -> list[Intention]:
        # meanwhile, on the belief thread
        out.run(belief.step, sample(_moved(percepts, 10.0), seq=0, at=5.0), 5.0)
        return goal_planner(percepts, interpreter, ledger, goals)

    motion = MotionLevel(planner_during_which_the_percepts_restart, interp, board)
    assert out.run(motion.step, 0.0, lambda: 0.0).plan is None
    assert motion.discarded == 1 and board.plan.hold and board.plan.epoch == 1
    assert "restarted" in motion.reason  # it asks again at once


def test_a_failed_state_step_sends_a_zero_control_and_raises(interp: Interpreter) -> None:
    board, out = Board(), Recorder()
    out.run(BeliefLevel(interp, board).step, sample(read_percepts(TABLE1), at=0.0), 0.0)
    board.set_plan(parse_intentions("(move-to R1 O3)"), "test", "", 0.0, 0.0)
    state = StateLevel(interp, board, out.control, "R1")

    def broken(*_: Any, **__: Any) -> Any:
        raise RuntimeError("execution bug")

    state.interpreter = Interpreter(interp.kb)
    state.interpreter.cycle = broken  # type: ignore[method-assign]  # a failing cycle
    with pytest.raises(RuntimeError, match="execution bug"):
        out.run(state.step, 0.01)
    controls, _, note = out.controls[-1]
    assert note == "state-error" and set(controls[("robot", "R1")].values()) == {0.0}


SLOWER = "(* 0.3 $mismatch)", "(* 0.15 $mismatch)"


def _skills_text(replace_from: str, replace_to: str) -> str:
    from tests.conftest import ROBOT2D

    return (ROBOT2D / "skills.lisp").read_text().replace(replace_from, replace_to)


def test_swapping_the_knowledge_keeps_a_plan_it_accepts_and_takes_effect_on_the_next_cycle(
    interp: Interpreter, tmp_path: Any
) -> None:
    import shutil

    from pug_agent.knowledge import load
    from tests.conftest import ROBOT2D

    kb_dir = tmp_path / "kb"
    shutil.copytree(ROBOT2D, kb_dir)
    (kb_dir / "skills.lisp").write_text(_skills_text(*SLOWER))
    slower = Interpreter(load(kb_dir))
    board, out = Board(), Recorder()
    belief = BeliefLevel(interp, board)
    state = StateLevel(interp, board, out.control, "R1")
    out.run(belief.step, sample(read_percepts(TABLE1), seq=1, at=0.0), 0.0)
    board.set_plan(parse_intentions("(move-to R1 O3)"), "test", "", 0.0, 0.0)
    out.run(state.step, 0.01)
    old_rate = out.controls[-1][0][("robot", "R1")]["move-rate"]
    version = board.plan.version

    def assign() -> None:
        belief.interpreter = slower
        state.interpreter = slower

    assert board.swap(assign, slower.execution.check, 0.02) == ""
    assert board.plan.version == version and board.generation == 1 and board.plan.generation == 1
    out.run(state.step, 0.03)  # the beliefs were inferred with the old knowledge: this cycle infers again
    assert out.controls[-1][0][("robot", "R1")]["move-rate"] == pytest.approx(old_rate / 2)


class _OwnedLock:
    """A lock that says which thread holds it."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.owner: int | None = None

    def __enter__(self) -> _OwnedLock:
        self._lock.acquire()
        self.owner = threading.get_ident()
        return self

    def __exit__(self, *exc: object) -> None:
        self.owner = None
        self._lock.release()

    def mine(self) -> bool:
        return self.owner == threading.get_ident()


def test_new_knowledge_is_installed_between_two_state_steps(robot_kb: Any) -> None:
    """A state step holds its lock from reading the interpreter to sending its control, and the
    cascade installs new knowledge under that lock: no control computed with the old knowledge
    goes out after the install (what a reload's ``control_seq`` promises)."""
    from pug_agent.runtime.cascade import Cascade, compile_levels

    out = Recorder()
    held: list[bool] = []
    lock = _OwnedLock()

    def send(controls: Controls, smp: PerceptSample | None, note: str) -> None:
        held.append(lock.mine())
        out.control(controls, smp, note)

    cascade = Cascade(
        compile_levels(robot_kb, 0.5), "R1", send, planner=goal_planner, planner_name="goals",
        task_planner=goal_agenda,
    )  # fmt: skip
    cascade.state.step_lock = lock  # type: ignore[assignment]
    cascade.belief.step(sample(read_percepts(TABLE1), seq=1, at=0.0), 0.0)
    cascade.board.set_plan(parse_intentions("(move-to R1 O3)"), "test", "", 0.0, 0.0)
    cascade.state.step(0.01)
    installing: list[bool] = []
    assert cascade.install(compile_levels(robot_kb, 0.5), 0.02, lambda: installing.append(lock.mine())) == ""
    cascade.state.step(0.03)
    assert held == [True, True] and installing == [True]
    assert [note for _, _, note in out.controls] == ["", ""]


def test_swapping_in_knowledge_that_refuses_the_plan_holds_it(interp: Interpreter, tmp_path: Any) -> None:
    import shutil

    from pug_agent.knowledge import load
    from tests.conftest import ROBOT2D

    kb_dir = tmp_path / "kb"
    shutil.copytree(ROBOT2D, kb_dir)
    (kb_dir / "skills.lisp").write_text(_skills_text("(move-to ?r ?o)", "(go-to ?r ?o)"))
    renamed = Interpreter(load(kb_dir))
    board, out = Board(), Recorder()
    out.run(BeliefLevel(interp, board).step, sample(read_percepts(TABLE1), seq=1, at=0.0), 0.0)
    board.set_plan(parse_intentions("(move-to R1 O3)"), "test", "", 0.0, 0.0)
    state = StateLevel(interp, board, out.control, "R1")

    def assign() -> None:
        state.interpreter = renamed

    dropped = board.swap(assign, renamed.execution.check, 0.02)
    assert "refuses plan 1" in dropped and "move-to" in dropped
    assert board.plan.hold
    out.run(state.step, 0.03)
    assert out.controls[-1][2] == "awaiting-plan"
    # a plan the motion level made with the knowledge before the swap is not installed
    assert board.set_plan(parse_intentions("(move-to R1 O3)"), "x", "", 0.04, 0.0, generation=0) is None
    assert board.set_plan(parse_intentions("(go-to R1 O3)"), "x", "", 0.04, 0.0, generation=1) is not None


# --------------------------------------------------------------------------- first control fast


def _toward_o1(percepts: list[Entity], distance: float) -> list[Entity]:
    """Table 1 seen from nearer O1 (the robot has driven straight at it)."""
    out = [Entity(e.type, e.id, dict(e.attrs)) for e in percepts]
    gone = 2.0 - distance
    for e in out:
        if e.type == "object":
            e.attrs["distance"] = float(e.attrs["distance"]) - gone
    return out


def test_the_fallback_acts_at_once_and_only_while_simulation_predicts_it_safe(interp: Interpreter) -> None:
    from pug_agent.simulation import simulate

    board, out = Board(), Recorder()
    belief = BeliefLevel(interp, board)
    state = StateLevel(interp, board, out.control, "R1")
    motion = MotionLevel(lambda *_a, **_k: [], interp, board)
    percepts = read_percepts(TABLE1)
    out.run(belief.step, sample(percepts, seq=1, at=0.0), 0.0)
    report = out.run(motion.provisional, 0.0, 0.05, interp)
    plan = report.plan
    assert plan is not None and plan.source == "fallback" and not plan.hold
    assert plan.intentions == tuple(parse_intentions("(move-to R1 O3)"))
    # driving straight at O3 runs into O1 at some cycle (11): the fallback drives one cycle only
    k = min(simulate(interp, percepts, plan.intentions, 40).first_negative().values())
    assert k > 1 and plan.lasts == pytest.approx(0.05) and "for 1 cycle" in plan.reason
    assert "provisional" in out.events[-1][1] and out.kinds()[-1] == "new-plan"
    assert "trajectory" in {t[0] for t in out.traces}
    out.run(state.step, 0.01)  # its first cycle: its time counts from here
    controls, _, note = out.controls[-1]
    assert note == "" and controls[("robot", "R1")]["move-rate"] > 0  # it acts on its first percepts
    out.run(state.step, 0.01 + plan.lasts - 0.001)
    assert out.controls[-1][2] == ""
    out.run(state.step, 0.01 + plan.lasts)  # past its time: the robot holds until the searched plan
    controls, _, note = out.controls[-1]
    assert note == "awaiting-plan" and set(controls[("robot", "R1")].values()) == {0.0}
    assert out.run(motion.provisional, 0.27, 0.05, interp).plan is None  # not a hold: nothing to do
    # the searched plan replaces it, even when its intentions are the same: it does not expire
    motion.planner = goal_planner
    out.run(belief.step, sample(percepts, seq=2, at=0.3), 0.3)
    searched = out.run(motion.step, 0.3, lambda: 0.3).plan
    assert searched is not None and searched.version == plan.version + 1 and searched.lasts == math.inf
    out.run(state.step, 0.31)
    assert out.controls[-1][2] == "" and out.controls[-1][0][("robot", "R1")]["move-rate"] > 0


def test_trouble_right_ahead_holds_rather_than_drives_into_it(interp: Interpreter) -> None:
    board, out = Board(), Recorder()
    out.run(BeliefLevel(interp, board).step, sample(_toward_o1(read_percepts(TABLE1), 0.56), at=0.0), 0.0)
    report = out.run(MotionLevel(goal_planner, interp, board).provisional, 0.0, 0.05, interp)
    assert report.plan is None and board.plan.hold and "negative utility predicted" in report.refused
    assert "plan-refused" in out.kinds()


def test_a_plan_that_predicts_new_trouble_from_the_newest_percepts_is_refused_and_asked_again(
    interp: Interpreter,
) -> None:
    board, out = Board(), Recorder()
    belief = BeliefLevel(interp, board)
    percepts = read_percepts(TABLE1)
    out.run(belief.step, sample(percepts, seq=1, at=0.0), 0.0)
    searched = parse_intentions(
        "(move-to R1 O3) (turn-to R1 O3) (avoid-on-left R1 O1) (avoid-on-right R1 O2)"
    )

    def planner_while_the_robot_drives_on(*_: Any, **__: Any) -> list[Intention]:
        # meanwhile the fallback drove the robot 1.2 m on, straight at O1: from there this plan hits it
        out.run(belief.step, sample(_toward_o1(percepts, 0.8), seq=2, at=0.3), 0.3)
        return searched

    motion = MotionLevel(planner_while_the_robot_drives_on, interp, board)
    report = out.run(motion.step, 0.3, lambda: 0.3)
    assert report.refused and "approaching R1 O1" in report.refused
    assert board.plan.hold and board.plan.source == "refused" and motion.refused == 1
    assert "refused" in motion.reason  # it asks again at once
    assert "plan-refused" in out.kinds() and "new-plan" not in out.kinds()
    # and not the fallback again: the robot holds where it is
    assert out.run(motion.provisional, 0.31, 0.05, interp).plan is None
    # from where the robot now is, the same intentions are fine: installed
    motion.planner = lambda *_a, **_k: searched
    again = out.run(motion.step, 0.4, lambda: 0.4)
    assert again.plan is not None and not again.plan.hold and not again.refused


def test_a_fallback_predicted_free_of_trouble_drives_until_the_searched_plan(interp: Interpreter) -> None:
    board, out = Board(), Recorder()
    clear = [e for e in read_percepts(TABLE1) if e.id not in ("O1", "O2")]  # nothing in the way
    out.run(BeliefLevel(interp, board).step, sample(clear, at=0.0), 0.0)
    plan = out.run(MotionLevel(goal_planner, interp, board).provisional, 0.0, 0.05, interp).plan
    assert plan is not None and plan.lasts > 1.0 and "provisional" in plan.reason
