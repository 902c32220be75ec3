"""Reactive execution and the confirmation of achievements, level by level, on explicit times."""

from __future__ import annotations

import math
from typing import Any

import pytest

from pug_agent.cycle import Interpreter
from pug_agent.knowledge import read_percepts
from pug_agent.memory import Entity
from pug_agent.motives import Ledger
from pug_agent.runtime.board import Agenda, Beliefs, Board, PerceptSample, PlanPath, Segment, StateOutcome
from pug_agent.runtime.confirm import Confirmation
from pug_agent.runtime.levels.belief import BeliefLevel
from pug_agent.runtime.levels.execution import (
    ExecutionLevel,
    Tolerance,
    parse_noise,
    parse_tolerance,
    tolerances,
)
from pug_agent.runtime.levels.state import StateLevel
from pug_agent.runtime.levels.task import start_segment
from pug_agent.skills import parse_intentions
from tests.conftest import TABLE1

from .test_cascade import Recorder

O3 = ("robot-at", ("R1", "O3"))
O1 = ("robot-at", ("R1", "O1"))


@pytest.fixture
def interp(robot_kb: Any) -> Interpreter:
    return Interpreter(robot_kb)


# --------------------------------------------------------------------------- confirmation


def test_an_achievement_pays_once_it_holds_on_three_new_samples_in_a_row() -> None:
    c = Confirmation(3)
    committed, would = Ledger(), Ledger({(0, O3)})
    assert c.settle(committed, would, 1) == (committed, (), (O3,))
    assert c.settle(committed, would, 1) == (committed, (), (O3,))  # the same reading proves nothing more
    assert c.settle(committed, would, 2)[1] == ()
    ledger, done, waiting = c.settle(committed, would, 3)
    assert ledger.paid == {(0, O3)} and done == (O3,) and waiting == () and c.confirmed == 1


def test_a_reading_that_does_not_pay_starts_the_count_again() -> None:
    c = Confirmation(3)
    committed, would = Ledger(), Ledger({(0, O3)})
    c.settle(committed, would, 1)
    c.settle(committed, would, 2)
    assert c.settle(committed, committed, 3) == (committed, (), ())  # noise the other way
    c.settle(committed, would, 4)
    c.settle(committed, would, 5)
    assert c.settle(committed, would, 6)[1] == (O3,)
    c.settle(committed, Ledger({(0, O1)}), 7)
    c.settle(committed, Ledger({(0, O1)}), 8)
    c.reset()  # stale percepts between: no streak goes on across them
    assert c.settle(committed, Ledger({(0, O1)}), 9)[1] == ()


def test_one_cycle_is_the_papers_rule_and_zero_is_refused() -> None:
    committed, would = Ledger(), Ledger({(0, O3)})
    assert Confirmation(1).settle(committed, would, 1) == (would, (O3,), ())
    with pytest.raises(ValueError, match="at least 1"):
        Confirmation(0)


def test_the_state_level_keeps_the_goal_pending_until_the_achievement_is_confirmed(
    interp: Interpreter,
) -> None:
    board, out = Board(), Recorder()
    near = read_percepts(TABLE1)
    for e in near:
        if e.id == "O3":
            e.attrs["distance"] = 0.7  # within 0.15 + 0.4 + 0.25: the motive pays 10
    belief = BeliefLevel(interp, board)
    state = StateLevel(interp, board, out.control, "R1", confirmation=Confirmation(3))
    board.set_plan(parse_intentions("(move-to R1 O3)"), "test", "", 0.0, 0.0)
    for n in range(3):
        out.run(belief.step, PerceptSample(near, n, 0.05 * n, 0.05 * n), 0.05 * n)
        outcome = out.run(state.step, 0.05 * n)
        assert outcome.achieved == (() if n < 2 else (O3,))
        assert outcome.confirming == ((O3,) if n < 2 else ())
    assert board.ledger.paid == {(0, O3)}
    assert [e[1] for e in out.events if e[0] == "achieved"] == ["(robot-at R1 O3) achieved: paid +10"]


# --------------------------------------------------------------------------- tolerances


def test_tolerances_from_the_command_line() -> None:
    assert parse_tolerance("angle=6:360") == ("angle", Tolerance(6.0, 360.0))
    assert parse_tolerance("distance=0.2") == ("distance", Tolerance(0.2))
    assert parse_noise("distance=0.05") == ("distance", 0.05)
    for bad in ("angle", "=3", "angle=x", "angle=-1", "angle=nan", "^angle=3", "angle=3:-1"):
        with pytest.raises(ValueError, match="tolerance"):
            parse_tolerance(bad)
    for bad in ("distance", "distance=-0.1", "distance=inf", "distance=0.1:2"):
        with pytest.raises(ValueError, match="noise"):
            parse_noise(bad)
    t = tolerances({"cargo": Tolerance(0.5)}, {"distance": 0.05})
    assert t["distance"] == Tolerance(0.1, 0.0, 0.05) and t["cargo"] == Tolerance(0.5) and "angle" in t
    with pytest.raises(ValueError, match="no tolerance"):
        tolerances(None, {"heat": 1.0})


def test_what_is_allowed_grows_with_the_noise_and_the_change_predicted() -> None:
    t = Tolerance(0.1, noise=0.05)
    assert t.allowed(0.0) == pytest.approx(0.1 + 4 * math.sqrt(2) * 0.05)
    assert t.allowed(-0.2) == pytest.approx(t.allowed(0.0) + 0.1)
    assert t.allowed(0.0, 2.0) == pytest.approx(0.2 + 4 * math.sqrt(2) * 0.05)
    angle = Tolerance(6.0, 360.0)
    assert angle.difference(-179.0, 179.0) == pytest.approx(2.0)  # across the wrap, not 358


# --------------------------------------------------------------------------- predicted against observed


def _entities(distance: float, angle: float) -> list[Entity]:
    out = read_percepts(TABLE1)
    for e in out:
        if e.id == "O3":
            e.attrs["distance"], e.attrs["angle"] = distance, angle
    return [e for e in out if e.type == "robot" or e.id == "O3"]


def _outcome(
    seq: int, stamp: float, now: list[Entity], then: list[Entity] | None, age: float = 0.0
) -> StateOutcome:
    sample = PerceptSample(now, seq, stamp, stamp)
    beliefs = Beliefs(sample, None, stamp)  # type: ignore[arg-type]  # not read by reactive execution
    return StateOutcome(
        beliefs, 1, {}, [], [], {}, False, stamp + age, age=age, prediction=tuple(then or ()), plan=None
    )


def test_a_sample_as_predicted_passes_and_one_that_jumped_is_diverging() -> None:
    asked: list[str] = []
    ex = ExecutionLevel(Board(), asked.append, cycle_period=0.05)
    first = _outcome(0, 10.0, _entities(6.0, 0.0), _entities(5.9, -1.0))  # 0.1 m and 1 degree per cycle
    assert ex.step(first, 10.0).deviations == ()
    # 1.2 cycles later (by the stamps), exactly where the prediction carried that far says
    good = _outcome(1, 10.06, _entities(5.88, -1.2), _entities(5.78, -2.2))
    r = ex.step(good, 10.06)
    assert r.cycles == pytest.approx(1.2) and not r.diverging and asked == []
    assert {(d.attr, round(d.error, 9)) for d in r.deviations} == {("distance", 0.0), ("angle", 0.0)}
    # the next sample is 0.5 m further than predicted: the world did what the processes cannot explain
    bad = _outcome(2, 10.11, _entities(6.28, -2.2), _entities(6.18, -3.2))
    r = ex.step(bad, 10.11)
    assert r.kind == "prediction" and r.reported and len(asked) == 1
    assert r.worst is not None and r.worst.attr == "distance" and r.worst.error == pytest.approx(0.5)
    assert "(object O3) distance observed 6.28, predicted 5.78" in asked[0]
    # the same plan diverging again within the cooldown is not reported again
    worse = _outcome(3, 10.16, _entities(7.0, -3.2), _entities(6.9, -4.2))
    assert ex.step(worse, 10.16).diverging and len(asked) == 1


def test_the_trace_shows_predicted_against_observed() -> None:
    out = Recorder()
    ex = ExecutionLevel(Board(), cycle_period=0.05)
    out.run(ex.step, _outcome(0, 10.0, _entities(6.0, 0.0), _entities(5.9, -1.0)), 10.0)
    out.run(ex.step, _outcome(1, 10.05, _entities(5.9, 9.0), _entities(5.8, 8.0)), 10.05)
    (_kind, text, data) = next(e for e in out.events if e[0] == "diverging")
    assert data["attribute"] == "angle" and data["predicted"] == -1.0 and data["observed"] == 9.0
    assert data["percept_seq"] == 1.0 and "(object O3) angle observed 9, predicted -1" in text
    _level, _, items = next(t for t in out.traces if t[0] == "predictions")
    values = {(k, n): v for k, n, _, v in items}
    assert values[("predicted", "object")] == {"distance": pytest.approx(5.9), "angle": -1.0}
    assert values[("observed", "object")] == {"distance": 5.9, "angle": 9.0}
    assert values[("cycle", "execution")]["worst"] > 1.0
    monitor = next(t for t in out.traces if t[0] == "monitor")
    assert monitor[2][0][:2] == ("failure", "diverging")


def test_until_a_cycle_ran_the_controls_before_it_were_in_force() -> None:
    ex = ExecutionLevel(Board(), cycle_period=0.05)
    standing = _outcome(0, 10.0, _entities(6.0, 0.0), _entities(6.0, 0.0))  # zero controls: no change
    ex.step(standing, 10.0)
    # the next cycle ran 0.025 s (half a cycle) after its sample arrived: the robot stood still for half
    # of the interval, and moved at 0.1 m per cycle for the other half
    moving = _outcome(1, 10.05, _entities(6.0, 0.0), _entities(5.9, 0.0), age=0.025)
    ex.step(moving, 10.075)
    r = ex.step(_outcome(2, 10.1, _entities(5.95, 0.0), _entities(5.85, 0.0)), 10.1)
    (d,) = (d for d in r.deviations if d.attr == "distance")
    assert d.predicted == pytest.approx(5.95) and d.error == pytest.approx(0.0)
    assert d.limit == pytest.approx(0.1 + 0.5 * 0.05 + 0.5 * 0.1)  # half the change, half the switch


def test_following_the_plans_path_and_leaving_it() -> None:
    board = Board()
    asked: list[str] = []
    ex = ExecutionLevel(board, asked.append, cycle_period=0.05, off_path_for=2)
    frames = tuple(tuple(_entities(6.0 - 0.1 * k, 0.0)) for k in range(30))
    board.path = PlanPath(1, 0, 10.0, 0, frames)
    r = ex.step(_outcome(0, 10.0, _entities(5.52, 0.0), None), 10.0)  # late or early does not matter
    assert r.path_step == 5 and r.path_error < 1.0 and r.off_path == 0
    # never back before the last match: 0.5 m from step 5, beyond four times 0.1 and half a step
    r = ex.step(_outcome(1, 10.05, _entities(6.0, 0.0), None), 10.05)
    assert r.path_step == 5 and r.off_path == 1 and not r.diverging
    assert r.path_error == pytest.approx(0.5 / (4 * 0.1 + 0.05))
    r = ex.step(_outcome(2, 10.1, _entities(6.0, 0.0), None), 10.1)
    assert r.kind == "path" and r.reported and "off the path of plan 1 near its step 5" in asked[0]
    board.path = PlanPath(1, 0, 10.1, 2, frames)  # replanned: a new path, followed afresh
    r = ex.step(_outcome(3, 10.15, _entities(5.9, 0.0), None), 10.15)
    assert r.path_step == 1 and r.off_path == 0


def test_the_task_plan_moves_on_when_a_segments_goal_is_paid(interp: Interpreter) -> None:
    board = Board()
    asked: list[str] = []
    woken: list[str] = []
    ex = ExecutionLevel(board, asked.append, lambda: woken.append("motion"))
    o1, o3 = ("robot-at", ("R1", "O1")), O3
    agenda = Agenda(
        (
            Segment(o1, tuple(parse_intentions("(move-to R1 O1)"))),
            Segment(o3, tuple(parse_intentions("(move-to R1 O3)"))),
        )
    )
    start_segment(board, agenda, 0.0, "task")
    outcome = _outcome(0, 0.0, _entities(6.0, 0.0), None)
    assert not ex.step(outcome, 0.0).advanced and board.plan.intentions[0].args == ("R1", "O1")
    board.ledger = Ledger({(0, o1)})
    r = ex.step(outcome, 0.05)
    assert r.advanced == "segment 2/2 for (robot-at R1 O3)" and r.new and woken == ["motion"]
    assert (
        board.agenda is not None and board.agenda.index == 1 and board.plan.intentions[0].args == ("R1", "O3")
    )
    board.ledger = Ledger({(0, o1), (0, o3)})
    r = ex.step(outcome, 0.1)
    assert r.finished and board.agenda is not None and board.agenda.current is None
    assert asked == ["task plan 0 done"]
    assert not ex.step(outcome, 0.15).finished  # said once
