"""Mental simulation: trajectories, per-step utilities, running totals, stopping, determinism."""

from __future__ import annotations

import pytest

from pug_agent.cycle import Interpreter
from pug_agent.knowledge import read_percepts
from pug_agent.simulation import outstanding, simulate
from pug_agent.skills import parse_intentions

from .conftest import TABLE1

STRAIGHT = "(move-to R1 O3) (turn-to R1 O3)"
FULL = "(move-to R1 O3) (turn-to R1 O3) (avoid-on-left R1 O1) (avoid-on-right R1 O2)"
AT_O3 = ("robot-at", ("R1", "O3"))
NEAR_O1 = ("approaching", ("R1", "O1"))


@pytest.fixture(scope="module")
def interp(robot_kb):  # type: ignore[no-untyped-def]
    return Interpreter(robot_kb)


def test_same_input_same_trajectory(interp) -> None:  # type: ignore[no-untyped-def]
    p = read_percepts(TABLE1)
    a = simulate(interp, p, parse_intentions(FULL), 150)
    b = simulate(interp, p, parse_intentions(FULL), 150)
    assert len(a.steps) == len(b.steps) > 10
    for sa, sb in zip(a.steps, b.steps, strict=True):
        assert sa.percepts == sb.percepts
        assert sa.utilities == sb.utilities
        assert sa.total == sb.total
    assert a.final_percepts == b.final_percepts


def test_running_total_is_the_sum_of_step_utilities(interp) -> None:  # type: ignore[no-untyped-def]
    t = simulate(interp, read_percepts(TABLE1), parse_intentions(STRAIGHT), 200)
    running = 0.0
    for s in t.steps:
        assert s.utility == pytest.approx(sum(s.utilities.values()))
        running += s.utility
        assert s.total == pytest.approx(running)
    assert t.total_utility == pytest.approx(sum(t.running.values()))


def test_maintenance_pays_every_step_it_holds(interp) -> None:  # type: ignore[no-untyped-def]
    # driving straight at O3 runs through O1: -20 on each step the two overlap (Table 2), -1 on each
    # step they are less than 0.1 apart (the near-miss motive)
    t = simulate(interp, read_percepts(TABLE1), parse_intentions(STRAIGHT), 200)
    gaps = {s.index: float(e.attrs["distance"]) - 0.55 for s in t.steps for e in s.percepts if e.id == "O1"}
    overlapping = {i for i, g in gaps.items() if g < 0.0}
    near = {i for i, g in gaps.items() if 0.0 <= g < 0.1}
    assert len(overlapping) >= 3 and len(near) >= 1
    assert t.running[NEAR_O1] == pytest.approx(-20.0 * len(overlapping) - 1.0 * len(near))
    assert {s.index for s in t.steps if s.utilities.get(NEAR_O1) == -20.0} == overlapping
    assert {s.index for s in t.steps if s.utilities.get(NEAR_O1) == -1.0} == near


def test_achievement_pays_once_even_when_it_keeps_holding(interp) -> None:  # type: ignore[no-untyped-def]
    t = simulate(interp, read_percepts(TABLE1), parse_intentions(FULL), 220, stop_on_goals=False)
    assert len(t.steps) == 220
    within = [
        s.index for s in t.steps for e in s.percepts if e.id == "O3" and float(e.attrs["distance"]) < 0.8
    ]
    assert len(within) > 50  # the robot stays at O3 for many steps ...
    paying = [s.index for s in t.steps if s.utilities.get(AT_O3)]
    assert paying == [within[0]]  # ... and is paid on the first only
    assert t.running[AT_O3] == 10.0


def test_stops_when_no_goal_is_outstanding(interp) -> None:  # type: ignore[no-untyped-def]
    p = read_percepts(TABLE1)
    t = simulate(interp, p, parse_intentions(FULL), 300)
    assert t.stopped == "goals"
    assert t.steps[-1].utilities.get(AT_O3) == 10.0
    assert AT_O3 not in {g.key for g in outstanding(t.steps[-1].result) if g.pending_achievement}
    assert AT_O3 in {g.key for g in outstanding(t.steps[0].result)}
    short = simulate(interp, p, parse_intentions(FULL), 30)
    assert short.stopped == "horizon" and len(short.steps) == 30


def test_until_names_the_goals_to_wait_for(interp) -> None:  # type: ignore[no-untyped-def]
    p = read_percepts(TABLE1)
    # nothing to wait for: one step
    assert len(simulate(interp, p, parse_intentions(FULL), 100, until=set()).steps) == 1
    assert simulate(interp, p, parse_intentions(FULL), 300, until={AT_O3}).stopped == "goals"


def test_step_size_scales_changes_and_maintenance(interp) -> None:  # type: ignore[no-untyped-def]
    p = read_percepts(TABLE1)
    one = simulate(interp, p, parse_intentions(STRAIGHT), 1, stop_on_goals=False)
    two = simulate(interp, p, parse_intentions(STRAIGHT), 1, stop_on_goals=False, dt=2.0)
    d0 = next(float(e.attrs["distance"]) for e in p if e.id == "O3")
    d1 = next(float(e.attrs["distance"]) for e in one.final_percepts if e.id == "O3")
    d2 = next(float(e.attrs["distance"]) for e in two.final_percepts if e.id == "O3")
    assert d0 - d2 == pytest.approx(2 * (d0 - d1))
    coarse = simulate(interp, p, parse_intentions(STRAIGHT), 200, dt=2.0)
    fine = simulate(interp, p, parse_intentions(STRAIGHT), 200)
    assert len(coarse.steps) < len(fine.steps)
    assert coarse.running[AT_O3] == 10.0  # achievements still pay once


def test_bad_arguments(interp) -> None:  # type: ignore[no-untyped-def]
    p = read_percepts(TABLE1)
    with pytest.raises(ValueError, match="horizon"):
        simulate(interp, p, [], -1)
    with pytest.raises(ValueError, match="dt"):
        simulate(interp, p, [], 5, dt=0.0)
    assert simulate(interp, p, [], 0).steps == []


def test_give_up_stops_once_the_negative_sum_reaches_the_floor(interp) -> None:  # type: ignore[no-untyped-def]
    p = read_percepts(TABLE1)
    t = simulate(interp, p, parse_intentions(STRAIGHT), 200, give_up=(NEAR_O1, -40.0))
    assert t.stopped == "gave up"
    # the step that reached the floor was the last one simulated
    assert t.running[NEAR_O1] <= -40.0 < t.running[NEAR_O1] - t.steps[-1].utilities[NEAR_O1]
    full = simulate(interp, p, parse_intentions(STRAIGHT), 200)
    assert full.running[NEAR_O1] < -40.0 and len(full.steps) > len(t.steps)
    for a, b in zip(t.steps, full.steps[: len(t.steps)], strict=True):  # the same steps up to the cut
        assert a.percepts == b.percepts


# An instance rated by a maintenance motive (1 a cycle) and an achievement (-1, once): at a step of
# one cycle their sum is 0; at half a cycle the maintenance motive's share is 0.5, so -0.5.
OFFSET = """
(motives
  ((seen ^id ?b) :conditions ((b ^id ?b)) :utility 1.0 :type maintenance)
  ((seen ^id ?b) :conditions ((b ^id ?b ^z ?z)) :utility ?z :type achievement))
"""


@pytest.mark.parametrize("backend", ["scalar", "columnar"])
def test_a_step_s_utility_is_zero_only_once_scaled(backend: str) -> None:
    from pug_agent.knowledge import loads, parse_percepts
    from pug_agent.motives import Ledger
    from pug_agent.planning.rollout import BatchEvaluator, Budget, InterpreterEvaluator

    interp = Interpreter(loads(OFFSET), backend=backend)
    p = parse_percepts("(b ^id B1 ^z -1.0)")
    r = interp.cycle(p, [])
    assert r.utility(("seen", "B1")) == 0.0 and r.utility_totals(1.0)[0] == {}
    assert r.utility_totals(0.5)[0] == {("seen", "B1"): -0.5}
    assert simulate(interp, p, [], 1, dt=0.5, stop_on_goals=False).total_utility == -0.5
    for ev in (InterpreterEvaluator(interp), BatchEvaluator(interp, min_batch=1), BatchEvaluator(interp)):
        (ro,) = ev.rollouts(p, Ledger(), [()], 1, None, Budget(60, 10**6).start(), 0.5)
        assert ro.utility == -0.5, ev
