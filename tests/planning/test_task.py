"""The task planner on the errands scenario, where the order of sub-goals matters."""

from __future__ import annotations

import pytest

from pug_agent.cycle import Interpreter
from pug_agent.knowledge import load, read_percepts
from pug_agent.planning.motion import plan_motion
from pug_agent.planning.task import TaskParams, plan_task

from ..conftest import KNOWLEDGE

SCENE = KNOWLEDGE / "errands" / "scenes" / "deliver.percepts.lisp"
P = ("robot-at", ("R1", "P"))
D = ("robot-at", ("R1", "D"))


@pytest.fixture(scope="module")
def interp():  # type: ignore[no-untyped-def]
    return Interpreter(load([KNOWLEDGE / "robot2d", KNOWLEDGE / "errands"]))


@pytest.fixture(scope="module")
def result(interp):  # type: ignore[no-untyped-def]
    return plan_task(interp, read_percepts(SCENE), params=TaskParams(max_length=2, n_plans=5))


def test_plans_come_out_best_first(result) -> None:  # type: ignore[no-untyped-def]
    us = [p.utility for p in result.plans]
    assert len(us) >= 2
    assert us == sorted(us, reverse=True)


def test_plans_respect_the_length_limit(interp) -> None:  # type: ignore[no-untyped-def]
    for limit in (1, 2):
        r = plan_task(interp, read_percepts(SCENE), params=TaskParams(max_length=limit, n_plans=10))
        assert r.plans and all(1 <= len(p.segments) <= limit for p in r.plans)
    one = plan_task(interp, read_percepts(SCENE), params=TaskParams(max_length=1, n_plans=10))
    assert max(p.utility for p in one.plans) == 5.0  # one errand alone pays at most the pickup


def test_best_plan_fetches_before_delivering(result) -> None:  # type: ignore[no-untyped-def]
    best = result.plans[0]
    assert [s.goal for s in best.segments] == [P, D]
    assert best.utility == 25.0
    assert all(s.achieved for s in best.segments)
    other = next(p for p in result.plans if p.segments[0].goal == D)
    assert other.utility < best.utility
    assert not other.segments[0].achieved  # delivering empty-handed pays nothing


def test_task_plan_beats_a_single_motion_plan(interp, result) -> None:  # type: ignore[no-untyped-def]
    single = plan_motion(interp, read_percepts(SCENE))
    assert single.utility < result.plans[0].utility
    assert [tuple(s.intentions) for s in result.plans[0].segments] != [single.intentions]


def test_stops_after_n_good_plans(interp) -> None:  # type: ignore[no-untyped-def]
    r = plan_task(interp, read_percepts(SCENE), params=TaskParams(max_length=2, n_plans=1, min_utility=20.0))
    assert r.found == 1
    assert "found 1 plan" in r.halted
    assert r.plans[0].utility == 25.0
    assert len(r.plans) == 1  # the search did not go on to the worse order
    r2 = plan_task(interp, read_percepts(SCENE), params=TaskParams(max_length=2, n_plans=1, min_utility=30.0))
    assert r2.found == 0 and len(r2.plans) == 2


def test_node_budget(interp) -> None:  # type: ignore[no-untyped-def]
    r = plan_task(interp, read_percepts(SCENE), params=TaskParams(max_length=3, max_nodes=2))
    assert r.nodes == 2
    assert "node limit" in r.halted


def test_trace_explains_the_order(result) -> None:  # type: ignore[no-untyped-def]
    text = result.trace.render()
    assert "try (robot-at (R1 P)) (+5.00), (robot-at (R1 D)) (+0.00)" in text
    assert "goal not paid" in text


def test_a_non_finite_utility_threshold_is_refused() -> None:
    from pug_agent.planning.task import TaskParams

    with pytest.raises(ValueError, match="min_utility must be a finite number"):
        TaskParams(min_utility=float("nan"))


def test_the_search_backtracks_at_the_length_limit(interp) -> None:  # type: ignore[no-untyped-def]
    # one motion plan cannot do both errands: every branch is cut at the limit with a goal outstanding,
    # which is no plan (the paper backtracks there): found nothing, the cut branches kept as partial
    one = plan_task(interp, read_percepts(SCENE), params=TaskParams(max_length=1, n_plans=1))
    assert one.found == 0 and one.plans and not any(p.complete for p in one.plans)
    assert "search space exhausted" in one.halted  # n_plans=1 was never met: it searched on
    assert "partial plan (length limit 1 with (robot-at (R1 D)) outstanding" in one.trace.render()
    two = plan_task(interp, read_percepts(SCENE), params=TaskParams(max_length=2, n_plans=5))
    assert [p.complete for p in two.plans] == [True, False]  # D then P leaves D to do again: cut
    assert two.found == 1 and two.plans[0].utility == 25.0
    assert two.plans[1].segments[0].goal == D and not two.plans[1].segments[0].achieved
