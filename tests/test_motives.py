"""Table 2's motives: achievement pays once, maintenance on every cycle, same heads add up."""

from __future__ import annotations

import pytest

from pug_agent.cycle import Interpreter
from pug_agent.knowledge import load, loads, parse_percepts
from pug_agent.motives import Ledger

from .conftest import ROBOT2D

NEAR_TARGET = """
(robot  ^id R1 ^radius 0.15 ^move-rate 0.0 ^turn-rate 0.0)
(object ^id O3 ^type target ^distance 0.7 ^angle 0.0 ^radius 0.4)
"""
OVERLAPPING = """
(robot  ^id R1 ^radius 0.15 ^move-rate 0.0 ^turn-rate 0.0)
(object ^id O1 ^type obstacle ^distance 0.5 ^angle 10.0 ^radius 0.4)
"""


def test_achievement_pays_ten_once(robot_kb) -> None:  # type: ignore[no-untyped-def]
    interp = Interpreter(robot_kb)
    percepts = parse_percepts(NEAR_TARGET)
    key = ("robot-at", ("R1", "O3"))
    first = interp.cycle(percepts, [], Ledger())
    assert first.utility(key) == 10.0
    second = interp.cycle(percepts, [], first.ledger)
    assert second.utility(key) == 0.0
    third = interp.cycle(percepts, [], second.ledger)
    assert third.utility(key) == 0.0


def test_achievement_pays_nothing_out_of_reach_and_stays_a_goal(robot_kb) -> None:  # type: ignore[no-untyped-def]
    far = parse_percepts(NEAR_TARGET.replace("^distance 0.7", "^distance 6.0"))
    r = Interpreter(robot_kb).cycle(far, [])
    key = ("robot-at", ("R1", "O3"))
    assert r.utility(key) == 0.0
    assert key in {g.key for g in r.goals}
    assert not r.ledger.paid  # nothing paid yet, so it can still pay later


def test_maintenance_costs_twenty_every_cycle(robot_kb) -> None:  # type: ignore[no-untyped-def]
    interp = Interpreter(robot_kb)
    percepts = parse_percepts(OVERLAPPING)
    key = ("approaching", ("R1", "O1"))
    ledger = Ledger()
    for _ in range(3):
        r = interp.cycle(percepts, [], ledger)
        assert r.utility(key) == -20.0
        ledger = r.ledger
    clear = parse_percepts(OVERLAPPING.replace("^distance 0.5", "^distance 3.0"))
    assert interp.cycle(clear, [], ledger).utility(key) == 0.0


def test_utilities_of_motives_with_one_head_add_up() -> None:
    kb = load([ROBOT2D])
    extra = loads(
        """
        (motives
          ((robot-at ^id (?r ?o))
           :conditions ((robot ^id ?r) (object ^id ?o ^type target ^distance ?od))
           :utility    (- 0.0 ?od)
           :type       maintenance))
        """
    )
    from pug_agent.knowledge import KnowledgeBase

    both = KnowledgeBase(
        kb.files, kb.concepts, kb.motives + extra.motives, kb.skills, kb.processes, kb.controls
    )
    r = Interpreter(both).cycle(parse_percepts(NEAR_TARGET), [])
    assert r.utility(("robot-at", ("R1", "O3"))) == pytest.approx(10.0 - 0.7)
    entry = r.utilities[("robot-at", ("R1", "O3"))]
    assert sorted(c.utility for c in entry.contributions) == pytest.approx([-0.7, 10.0])


def test_utility_is_computed_for_instances_not_held(robot_kb) -> None:  # type: ignore[no-untyped-def]
    # O1 overlaps: approaching is held; the motive also rates O2, far away and not held
    percepts = parse_percepts(
        OVERLAPPING + "(object ^id O2 ^type obstacle ^distance 9.0 ^angle 0.0 ^radius 0.4)"
    )
    r = Interpreter(robot_kb).cycle(percepts, [])
    key = ("approaching", ("R1", "O2"))
    assert key in r.utilities
    assert r.state.veracity(key) < 0.5
