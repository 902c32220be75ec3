"""PID skills: the integral and the rate of a skill's mismatch, kept per intention, in the cycle,
in mental simulation and planning, and in the live state level (knowledge/heating)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import pytest

from pug_agent.compiler.reference import Reference
from pug_agent.cycle import Interpreter
from pug_agent.knowledge import load, read_percepts
from pug_agent.memory import Entity
from pug_agent.motives import Ledger
from pug_agent.pid import Memory, Track
from pug_agent.planning.rollout import BatchEvaluator, Budget, Evaluator, InterpreterEvaluator, Rollout
from pug_agent.runtime.board import Board, PerceptSample
from pug_agent.runtime.levels.belief import BeliefLevel
from pug_agent.runtime.levels.state import StateLevel
from pug_agent.skills import Controls, Intention

from .conftest import KNOWLEDGE

HEATING = KNOWLEDGE / "heating"
COLD_ROOM = HEATING / "scenes" / "cold-room.percepts.lisp"
OPEN_WINDOW = HEATING / "scenes" / "open-window.percepts.lisp"
SETPOINT = 20.0
SETTLED = ("warm", "lounge")  # the achievement instance: within 0.05 of the setpoint


def heat(skill: str) -> Intention:
    return Intention(skill, ("H1", "lounge"))


def temperature(percepts: Sequence[Entity]) -> float:
    return float(next(e for e in percepts if e.id == "lounge").attrs["temperature"])


@pytest.fixture(scope="module")
def interp() -> Interpreter:
    return Interpreter(load(HEATING))


def closed_loop(interp: Interpreter, skill: str, cycles: int, percepts: Sequence[Entity]) -> list[float]:
    """The temperature at the start of each cycle, the cycle's predictions being the next percepts."""
    return [temperature(r.state.percepts) for r in interp.simulate(percepts, [heat(skill)], cycles)]


def test_the_integral_removes_the_steady_state_error_proportional_control_leaves(interp: Interpreter) -> None:
    percepts = read_percepts(COLD_ROOM)
    p = closed_loop(interp, "heat", 400, percepts)
    pi = closed_loop(interp, "heat-pi", 400, percepts)
    pid = closed_loop(interp, "heat-pid", 400, percepts)
    # proportional: heat leaking out of the window leaves the room short of the setpoint for good
    assert all(SETPOINT - t > 0.5 for t in p[100:])
    # the integral makes up the heat the window loses: the error vanishes
    assert abs(SETPOINT - pi[-1]) < 0.02 and abs(SETPOINT - pid[-1]) < 0.02
    # the rate holds the power back while the room warms: no overshoot, where PI overshoots
    assert max(pi) > SETPOINT + 0.1 and max(pid) < SETPOINT


def test_memory_is_what_a_cycle_takes_in_and_gives_out(interp: Interpreter) -> None:
    percepts = read_percepts(COLD_ROOM)
    first = interp.cycle(percepts, [heat("heat-pid")])
    (r,) = first.intentions
    assert r.activation == pytest.approx(0.8)  # 4 degrees short of 20, out of 5
    # the first cycle: the integral is this mismatch, the rate 0 (no derivative kick)
    assert first.memory == {heat("heat-pid"): Track(r.activation, r.activation, 0.0)}
    assert first.controls[("heater", "H1")]["power"] == pytest.approx(2.0 * 0.8 + 0.02 * 0.8)
    second = interp.cycle(first.next_percepts, [heat("heat-pid")], memory=first.memory)
    (s,) = second.intentions
    assert s.memory == Track(r.activation + s.activation, s.activation, s.activation - r.activation)
    # the heater was still cold (its output lags its power): the room lost heat, the mismatch rose
    assert s.memory is not None and s.memory.rate > 0.0
    # a cycle is a pure function of its inputs: the same memory in, the same result out
    again = interp.cycle(first.next_percepts, [heat("heat-pid")], memory=first.memory)
    assert again.memory == second.memory and again.controls == second.controls
    # a proportional skill keeps nothing
    assert interp.cycle(percepts, [heat("heat")]).memory == {}


def test_an_intention_that_leaves_the_set_starts_again_from_0(interp: Interpreter) -> None:
    results = interp.simulate(read_percepts(COLD_ROOM), [heat("heat-pi")], 10)
    memory = results[-1].memory
    assert memory[heat("heat-pi")].integral > 3.0
    # a cycle without it drops its memory ...
    other = interp.cycle(results[-1].next_percepts, [heat("heat")], memory=memory)
    assert other.memory == {}
    # ... so taken up again it starts from 0, its first rate 0
    back = interp.cycle(other.next_percepts, [heat("heat-pi")], memory=other.memory)
    (r,) = back.intentions
    assert back.memory == {heat("heat-pi"): Track(r.activation, r.activation, 0.0)}
    # with its memory carried instead, it would have gone on from where it was
    kept = interp.cycle(other.next_percepts, [heat("heat-pi")], memory=memory)
    assert kept.memory[heat("heat-pi")].integral == pytest.approx(
        memory[heat("heat-pi")].integral + r.activation
    )


@pytest.mark.parametrize("backend", ["reference", "scalar", "columnar"])
def test_the_integral_never_exceeds_its_bound(interp: Interpreter, backend: str) -> None:
    # a window wide open to -40 degrees: at full power the room stays far below the setpoint, the
    # mismatch stays 1 and, unbounded, the integral would grow by 1 every cycle
    percepts: Sequence[Entity] = read_percepts(OPEN_WINDOW)
    ref = Reference(interp.program)
    mine = Interpreter(interp.kb, backend="columnar" if backend == "columnar" else "scalar")
    memory: Memory | None = None
    integrals = []
    for _ in range(60):
        r = (
            ref.cycle(percepts, [heat("heat-pi")], memory=memory)
            if backend == "reference"
            else (mine.cycle(percepts, [heat("heat-pi")], memory=memory))
        )
        memory = r.memory
        integrals.append(memory[heat("heat-pi")].integral)
        percepts = r.next_percepts
    assert not mine.unsupported
    assert max(integrals) == 20.0  # the :integral-limit of heat-pi
    assert integrals[-1] == 20.0 and integrals[25] == 20.0  # reached, and held there
    assert temperature(percepts) < 12.0  # the heater could not do more: its power is at its limit


def live_run(
    interp: Interpreter,
    percepts: Sequence[Entity],
    plans: Sequence[tuple[int, Sequence[Intention]]],
    cycles: int,
) -> tuple[list[list[Entity]], list[Memory], Board]:
    """The live state level in a closed loop in simulated time: each sample is what the previous
    cycle's processes predicted under the controls it sent.  ``plans``: (cycle, intentions) to
    install from that cycle on.  The percepts of each cycle and the memory after it."""
    board = Board()
    sent: list[Controls] = []
    state = StateLevel(interp, board, lambda c, s, n: sent.append(c), "H1", stale_after=1.0)
    belief = BeliefLevel(interp, board)
    seen: list[list[Entity]] = []
    memories: list[Memory] = []
    todo = dict(plans)
    current = list(percepts)
    for k in range(cycles):
        now = 0.05 * k
        belief.step(PerceptSample(current, k, now, now), now)
        if k in todo:
            board.set_plan(todo[k], "test", "", now, 0.0)
        outcome = state.step(now + 0.001)
        assert outcome.note == "" and outcome.prediction is not None
        seen.append(current)
        memories.append(dict(board.memory))
        current = list(outcome.prediction)
    assert len(sent) == cycles
    return seen, memories, board


EVALUATORS = {
    "scalar cycles": lambda i: InterpreterEvaluator(i),
    "generated rollout": lambda i: BatchEvaluator(i),
    "columnar batch": lambda i: BatchEvaluator(i, min_batch=1),
}


def rollout(evaluator: Evaluator, percepts: Sequence[Entity], plan: Sequence[Intention], steps: int,
            memory: Memory | None = None) -> Rollout:  # fmt: skip
    (ro,) = evaluator.rollouts(
        percepts, Ledger(), [tuple(plan)], steps, {SETTLED}, Budget(60, 10**6), memory=memory
    )
    return ro


@pytest.mark.parametrize("evaluator", sorted(EVALUATORS))
def test_mental_simulation_and_the_live_state_level_agree(interp: Interpreter, evaluator: str) -> None:
    plan = [heat("heat-pid")]
    seen, memories, _ = live_run(interp, read_percepts(COLD_ROOM), [(0, plan)], 61)
    ev = EVALUATORS[evaluator](interp)
    # a planner's rollout from the first percepts predicts the live run cycle for cycle
    ro = rollout(ev, seen[0], plan, 60)
    assert ro.steps == 60 and ro.stopped == "horizon"
    assert temperature(ro.final_percepts) == pytest.approx(temperature(seen[60]), abs=1e-12)
    assert ro.final_memory.keys() == memories[59].keys() == {heat("heat-pid")}
    for what in ("integral", "mismatch", "rate"):
        want = getattr(memories[59][heat("heat-pid")], what)
        assert getattr(ro.final_memory[heat("heat-pid")], what) == pytest.approx(want, abs=1e-12)
    # and from the middle of the run, with the memory the live state level carries there
    mid = rollout(ev, seen[30], plan, 30, memories[29])
    assert temperature(mid.final_percepts) == pytest.approx(temperature(seen[60]), abs=1e-12)
    # without that memory, the prediction would be another one
    cold = rollout(ev, seen[30], plan, 30)
    assert abs(temperature(cold.final_percepts) - temperature(seen[60])) > 1e-3
    if isinstance(ev, BatchEvaluator):
        assert not ev.fallbacks and not ev.careful


def test_the_live_state_level_starts_an_intention_taken_up_again_from_0(interp: Interpreter) -> None:
    pid, p = [heat("heat-pid")], [heat("heat")]
    _, memories, board = live_run(interp, read_percepts(COLD_ROOM), [(0, pid), (10, p), (12, pid)], 13)
    assert memories[9][heat("heat-pid")].integral > 4.0
    assert memories[10] == memories[11] == {}  # its plan replaced: its memory dropped
    track = memories[12][heat("heat-pid")]
    assert track.integral == track.mismatch and track.rate == 0.0  # from 0 again, no derivative kick
    assert board.outcome is not None
    (r,) = board.outcome.intentions
    assert r.memory == track and track.mismatch == r.activation


@pytest.mark.parametrize("evaluator", sorted(EVALUATORS))
def test_a_rollout_s_first_rate_is_0_and_its_integral_the_first_mismatch(
    interp: Interpreter, evaluator: str
) -> None:
    ro = rollout(EVALUATORS[evaluator](interp), read_percepts(COLD_ROOM), [heat("heat-pid")], 1)
    assert ro.final_memory == {heat("heat-pid"): Track(pytest.approx(0.8), pytest.approx(0.8), 0.0)}  # type: ignore[arg-type]  # approx compares as a float


def test_an_inapplicable_intention_still_integrates(interp: Interpreter) -> None:
    # no heater H9: the intention's elements never match, but its target, named by its
    # arguments, has a mismatch, and its memory advances on every cycle it is in the set
    away = Intention("heat-pi", ("H9", "lounge"))
    first = interp.cycle(read_percepts(COLD_ROOM), [away])
    second = interp.cycle(first.next_percepts, [away], memory=first.memory)
    (r,) = second.intentions
    assert not r.applicable and second.controls[("heater", "H1")]["power"] == 0.0
    e1 = first.intentions[0].activation
    assert second.memory == {away: Track(e1 + r.activation, r.activation, r.activation - e1)}


def test_the_motion_planner_hands_the_memory_to_every_rollout(robot_kb: object) -> None:
    from pug_agent.planning.motion import plan_motion

    from .conftest import TABLE1

    interp = Interpreter(robot_kb)  # type: ignore[arg-type]  # the robot2d knowledge base fixture
    memory = {Intention("move-to", ("R1", "O3")): Track(2.0, 0.5, 0.0)}
    seen: list[object] = []

    class Recording(InterpreterEvaluator):
        def rollouts(self, *args: object, **kwargs: object) -> list[Rollout]:
            seen.append(kwargs.get("memory"))
            return super().rollouts(*args, **kwargs)  # type: ignore[arg-type]  # passed on as given

    found = plan_motion(interp, read_percepts(TABLE1), evaluator=Recording(interp), memory=memory)
    assert found.intentions and seen and all(m is memory for m in seen)


def test_the_live_motion_level_plans_and_predicts_with_the_memory_the_state_level_carries(
    interp: Interpreter,
) -> None:
    from pug_agent.runtime.levels.motion import MotionLevel
    from pug_agent.simulation import DEFAULT_HORIZON, simulate

    plan = [heat("heat-pid")]
    _, _, board = live_run(interp, read_percepts(COLD_ROOM), [(0, plan)], 30)
    memory = board.memory
    assert memory[heat("heat-pid")].integral > 4.0
    asked: list[object] = []

    def planner(percepts: object, interpreter: object, ledger: object, goals: object = None,
                *, memory: Memory | None = None) -> list[Intention]:  # fmt: skip
        asked.append(memory)
        return list(plan)

    level = MotionLevel(planner, interp, board, "recording")
    level.request("test")
    report = level.step(10.0, lambda: 10.0)
    assert asked == [memory] and report.plan is not None and report.trajectory is not None
    assert board.path is not None
    beliefs = board.beliefs
    assert beliefs is not None
    percepts = beliefs.sample.entities
    carried = simulate(interp, percepts, plan, DEFAULT_HORIZON, Ledger(), memory=memory)
    afresh = simulate(interp, percepts, plan, DEFAULT_HORIZON, Ledger())
    predicted = temperature(board.path.frames[-1])
    assert predicted == pytest.approx(temperature(carried.final_percepts), abs=1e-12)
    assert abs(predicted - temperature(afresh.final_percepts)) > 1e-3  # the memory made the difference


def test_the_task_planner_carries_the_memory_from_one_segment_to_the_next(tmp_path: Path) -> None:
    from pug_agent.planning.task import TaskParams, plan_task

    # a PI skill the planners can ground from its target alone (its heater found by its elements)
    text = (HEATING / "heating.lisp").read_text()
    assert "((heat-pi ?h ?r)" in text
    (tmp_path / "heating.lisp").write_text(text.replace("((heat-pi ?h ?r)", "((heat-pi ?r)"))
    interp = Interpreter(load(tmp_path))
    # two rooms, one after the other: the second segment starts from the memory the first left
    percepts = [
        Entity("room", "lounge", {"temperature": 19.0, "setpoint": 20.0, "outside": 5.0}),
        Entity("heater", "H1", {"room": "lounge", "power": 0.0, "output": 0.0}),
        Entity("room", "study", {"temperature": 18.0, "setpoint": 20.0, "outside": 5.0}),
        Entity("heater", "H2", {"room": "study", "power": 0.0, "output": 0.0}),
    ]
    given = {Intention("heat-pi", ("study",)): Track(3.0, 1.0, 0.0)}
    seen: list[object] = []

    class Recording(InterpreterEvaluator):
        def rollouts(self, *args: object, **kwargs: object) -> list[Rollout]:
            seen.append(kwargs.get("memory"))
            return super().rollouts(*args, **kwargs)  # type: ignore[arg-type]  # passed on as given

    params = TaskParams(max_length=2, n_plans=1)
    result = plan_task(interp, percepts, Ledger(), params, evaluator=Recording(interp), memory=given)
    assert result.plans and len(result.plans[0].segments) == 2
    first, second = result.plans[0].segments
    assert first.achieved and second.achieved
    assert first.final_memory and set(first.final_memory) == set(first.intentions)
    assert seen[0] is given  # the first segment's candidates go on from the agent's memory
    assert any(m is first.final_memory for m in seen)  # the next one's from the first segment's end
