"""The agent's cascade and the simulated world in one process, on simulated time: many runs, fast.

Nothing here depends on the machine or its load: the world, its noise (seeded) and every level of the
cascade are stepped on one simulated clock (:mod:`pug_sim.closed_loop`).
"""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from pug_agent.knowledge import KnowledgeBase, load
from pug_sim.closed_loop import LoopOptions, LoopResult, run_closed_loop
from pug_sim.faults import Fault
from pug_sim.world import WorldState, load_world

from ..conftest import KNOWLEDGE, ROBOT2D

FIGURE1 = ROBOT2D / "scenes" / "figure1.world.lisp"
ERRANDS = KNOWLEDGE / "errands" / "scenes" / "deliver.world.lisp"
NOISE = (0.05, 3.0)  # metres and degrees, one standard deviation
SEEDS = range(20)


@pytest.fixture(scope="module")
def figure1() -> tuple[KnowledgeBase, WorldState]:
    return load(ROBOT2D), load_world(FIGURE1)


@pytest.fixture(scope="module")
def errands() -> tuple[KnowledgeBase, WorldState]:
    return load([ROBOT2D, KNOWLEDGE / "errands"]), load_world(ERRANDS)


def paid(r: LoopResult) -> list[str]:
    return [e[2].split(" achieved")[0] for e in r.events if e[1] == "achieved"]


def test_the_same_seed_gives_the_same_run(figure1: tuple[KnowledgeBase, WorldState]) -> None:
    kb, world = figure1
    a, b = (run_closed_loop(kb, world, LoopOptions(noise=NOISE, seed=7)) for _ in range(2))
    assert a.poses == b.poses and a.events == b.events
    c = run_closed_loop(kb, world, LoopOptions(noise=NOISE, seed=8))
    assert c.poses != a.poses


def test_under_noise_every_seed_does_both_errands_without_collision(
    errands: tuple[KnowledgeBase, WorldState],
) -> None:
    kb, world = errands
    for seed in SEEDS:
        r = run_closed_loop(kb, world, LoopOptions(noise=NOISE, seed=seed, max_time=40.0))
        assert r.reached and [a for _, a in r.arrived] == ["P", "D"], (seed, r.arrived, r.events)
        assert r.collisions == [], seed
        assert paid(r) == ["(robot-at R1 P)", "(robot-at R1 D)"], seed
        _t, x, y, _ = r.poses[-1]  # at rest where the world agrees it has arrived
        assert math.hypot(x - 3.0, y) < 0.15 + 0.4 + 0.35, seed


def test_under_noise_every_seed_reaches_the_target_of_figure1_without_collision(
    figure1: tuple[KnowledgeBase, WorldState],
) -> None:
    # no seed may stop short after a noisy reading paid the achievement, nor touch an obstacle: O1 lies
    # on the way to O3, so a noisy reading puts it on either side of the way; the avoidance knowledge
    # passes an obstacle that blocks the way on its left whatever the reading (avoidance.lisp), where
    # seed 5 once drove straight at O1 for seven cycles and grazed it
    kb, world = figure1
    for seed in SEEDS:
        r = run_closed_loop(kb, world, LoopOptions(noise=NOISE, seed=seed, max_time=40.0))
        assert r.reached, (seed, r.events)
        assert r.collisions == [], (seed, r.collisions)
        assert paid(r) == ["(robot-at R1 O3)"], seed


def test_paid_at_once_on_one_reading_a_noisy_distance_ends_the_mission_short(
    errands: tuple[KnowledgeBase, WorldState],
) -> None:
    # the paper's rule (an achievement pays on the first cycle its motive is non-zero) with a world that
    # counts arrival at the motive's own margin: some noisy reading pays the delivery with the robot
    # still outside the world's criterion; with nothing left to pursue, it stops there for good
    kb, world = errands
    tight = replace(world, objects=tuple(replace(o, arrival=0.25) for o in world.objects))
    short = []
    for seed in range(5):
        r = run_closed_loop(kb, tight, LoopOptions(noise=NOISE, seed=seed, max_time=30.0, confirm=1))
        if not r.reached and paid(r) == ["(robot-at R1 P)", "(robot-at R1 D)"]:
            short.append(seed)
    assert short  # the failure the confirmation and the world's own criterion remove
    again = run_closed_loop(kb, tight, LoopOptions(noise=NOISE, seed=short[0], max_time=30.0))
    assert again.reached  # the same seed, with the achievement confirmed on 3 readings


def test_a_push_is_flagged_within_two_state_cycles_and_the_agent_replans(
    figure1: tuple[KnowledgeBase, WorldState],
) -> None:
    kb, world = figure1
    push = Fault("push", {"dy": 0.5}, time=1.0)
    r = run_closed_loop(kb, world, LoopOptions(faults=(push,)))
    calm = run_closed_loop(kb, world, LoopOptions())
    assert "diverging" not in calm.kinds()
    diverging = r.first("diverging")
    assert diverging is not None and diverging[0] >= push.time
    assert diverging[0] - push.time <= 2 / 20.0 + 1e-9  # within two state cycles at 20 Hz
    assert diverging[3]["kind"] == "prediction"
    replanned = [t for t, level, _, items in r.traces if level == "trajectory" and t >= diverging[0]]
    assert replanned and replanned[0] - diverging[0] <= 0.02 + 1e-9  # planned before the next tick
    assert r.reached and r.collisions == []


def test_the_errands_task_plan_runs_segment_by_segment(errands: tuple[KnowledgeBase, WorldState]) -> None:
    kb, world = errands
    r = run_closed_loop(kb, world)
    kinds = [e[1] for e in r.events if e[1] in ("task-plan", "achieved", "segment", "task-done")]
    assert kinds == ["task-plan", "achieved", "segment", "achieved", "task-done"]
    assert paid(r) == ["(robot-at R1 P)", "(robot-at R1 D)"]
    plans = [e[2] for e in r.events if e[1] == "new-plan"]
    assert plans[0].startswith("plan 1 by task (segment 1/2 for (robot-at R1 P))")
    assert plans[1].startswith("plan 2 by task (segment 2/2 for (robot-at R1 D))")
    assert r.reached and [a for _, a in r.arrived] == ["P", "D"]
