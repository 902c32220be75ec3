"""A wider berth under noise (knowledge/berth with knowledge/robot2d): the deterministic planner
passes Figure 1's obstacles close, the stochastic one, seeing near misses in its samples, widens its
swerves by itself; and in seeded closed-loop runs under the simulator's noise (simulated time,
:mod:`pug_sim.closed_loop`) it collides no more often and keeps further away."""

from __future__ import annotations

import math
import statistics

import pytest

from pug_agent.cycle import Interpreter
from pug_agent.knowledge import KnowledgeBase, load, read_percepts
from pug_agent.memory import Entity
from pug_agent.planning.motion import MotionParams, MotionPlan, plan_motion
from pug_agent.planning.rollout import Sampling
from pug_agent.simulation import simulate
from pug_agent.skills import Intention
from pug_sim.closed_loop import LoopOptions, clearance, run_closed_loop
from pug_sim.world import load_world

from ..conftest import KNOWLEDGE, ROBOT2D, TABLE1

FIGURE1_WORLD = ROBOT2D / "scenes" / "figure1.world.lisp"
FIGURE1_PLAN = tuple(
    Intention(s, ("R1", o))
    for s, o in (("move-to", "O3"), ("turn-to", "O3"), ("avoid-on-left", "O1"), ("avoid-on-right", "O2"))
)
DETERMINISTIC = Sampling(samples=0)


@pytest.fixture(scope="module")
def kb() -> KnowledgeBase:
    return load([ROBOT2D, KNOWLEDGE / "berth"])


@pytest.fixture(scope="module")
def interp(kb: KnowledgeBase) -> Interpreter:
    return Interpreter(kb)


@pytest.fixture(scope="module")
def percepts() -> list[Entity]:
    return read_percepts(TABLE1)


def planned(interp: Interpreter, percepts: list[Entity], sampling: Sampling) -> MotionPlan:
    # no wall-clock budget: the step budget and the search's own rules end it, whatever the load
    return plan_motion(interp, percepts, params=MotionParams(seconds=math.inf, sampling=sampling))


def gaps(interp: Interpreter, percepts: list[Entity], plan: tuple[Intention, ...]) -> dict[str, float]:
    """The least gap between the robot's edge and each obstacle's along the plan's nominal path."""
    out: dict[str, float] = {}
    for step in simulate(interp, percepts, plan, 250).steps:
        for e in step.percepts:
            if e.attrs.get("type") == "obstacle":
                gap = float(e.attrs["distance"]) - 0.15 - float(e.attrs["radius"])
                out[str(e.id)] = min(out.get(str(e.id), math.inf), gap)
    return out


def test_the_deterministic_planner_finds_figure1s_plan_and_passes_close(
    interp: Interpreter, percepts: list[Entity], robot_kb: KnowledgeBase
) -> None:
    found = planned(interp, percepts, DETERMINISTIC)
    assert found.intentions == FIGURE1_PLAN and found.utility == pytest.approx(10.0)
    assert found.rollout.samples == ()
    # robot2d alone plans the same path: the berth knowledge changes nothing without samples
    alone = plan_motion(Interpreter(robot_kb), percepts)
    assert alone.intentions == FIGURE1_PLAN and alone.rollout.steps == found.rollout.steps
    close = gaps(interp, percepts, found.intentions)
    assert close == pytest.approx(gaps(Interpreter(robot_kb), percepts, alone.intentions))
    assert 0.1 < min(close.values()) < 0.2  # clear of the near-miss band, by little


@pytest.mark.parametrize("risk", ["expected", "cvar"])
def test_the_stochastic_planner_takes_a_wider_berth_by_itself(
    interp: Interpreter, percepts: list[Entity], risk: str
) -> None:
    close = gaps(interp, percepts, planned(interp, percepts, DETERMINISTIC).intentions)
    found = planned(interp, percepts, Sampling(samples=16, seed=0, risk=risk))
    # Figure 1's plan, elaborated by the skills that widen its swerves
    assert found.intentions[: len(FIGURE1_PLAN)] == FIGURE1_PLAN
    added = found.intentions[len(FIGURE1_PLAN) :]
    assert added and all(i.skill.startswith("berth-on-") for i in added), found.intentions
    assert found.rollout.steps > 105  # the wider berth costs a few steps
    wide = gaps(interp, percepts, found.intentions)
    assert min(wide.values()) > min(close.values()) + 0.1
    assert all(wide[o] > close[o] for o in added_obstacles(added))
    # every sample of the plan keeps clear; some of Figure 1's plan do not
    assert found.rollout.samples == (10.0,) * 16
    figure1 = planned_samples(interp, percepts, Sampling(samples=16, seed=0, risk=risk))
    assert min(figure1) < 10.0


def added_obstacles(added: tuple[Intention, ...]) -> set[str]:
    return {str(i.args[1]) for i in added}


def planned_samples(interp: Interpreter, percepts: list[Entity], sampling: Sampling) -> list[float]:
    return [
        simulate(interp, percepts, FIGURE1_PLAN, 250, seed=sampling.seed, sample=s).total_utility
        for s in range(sampling.samples)
    ]


def test_the_same_seed_gives_the_same_plan(interp: Interpreter, percepts: list[Entity]) -> None:
    a, b = (planned(interp, percepts, Sampling(samples=16, seed=0)) for _ in range(2))
    assert a.intentions == b.intentions and a.rollout.samples == b.rollout.samples
    assert a.utility == b.utility and a.trace.render() == b.trace.render()
    other = planned(interp, percepts, Sampling(samples=16, seed=1))
    assert any(i.skill.startswith("berth-on-") for i in other.intentions)  # not the luck of one seed


# Seeds of the closed loop under a sensor noise of 0.1 m and 6 degrees: with the deterministic
# planner the robot grazes O2 at the end of its swerve in seeds 0 and 2, not in 3 (bench/berth.py
# runs 100 seeds at this noise and at 0.05 m and 3 degrees).
SEEDS = (0, 2, 3)
NOISE = (0.1, 6.0)


def test_under_simulator_noise_the_stochastic_planner_collides_no_more_often_and_keeps_further_away(
    kb: KnowledgeBase,
) -> None:
    world = load_world(FIGURE1_WORLD)

    def runs(sampling: Sampling) -> tuple[int, list[float]]:
        collided, least = 0, []
        for seed in SEEDS:
            options = LoopOptions(noise=NOISE, seed=seed, max_time=40.0, sampling=sampling)
            r = run_closed_loop(kb, world, options)
            assert r.reached, (seed, r.events)
            collided += bool(r.collisions)
            least.append(min(clearance(r, world).values()))
        return collided, least

    det_collided, det_least = runs(DETERMINISTIC)
    sto_collided, sto_least = runs(Sampling(samples=16, seed=0))
    assert det_collided >= 1  # the close pass is not safe under this noise ...
    assert sto_collided <= det_collided  # ... the wider berth no worse
    assert statistics.mean(sto_least) > statistics.mean(det_least)
