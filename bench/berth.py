"""Benchmark: a wider berth under noise, the deterministic planner against the stochastic one.

The knowledge is knowledge/robot2d with knowledge/berth: noise in the moves (the ``drift`` process)
and skills that widen a swerve.  The deterministic planner simulates each candidate once, on nominal
draws (``Sampling(samples=0)``, ``pug plan --samples 0``); the stochastic planner samples it K
times and scores it by a risk measure (``expected`` or ``cvar``).  Prints, in one run:

1. the plans for Figure 1 from Table 1's percepts, and for knowledge/berth's pass (one obstacle
   beside the way): the intentions, how many steps, and the planned
   path's clearance past each obstacle (the least gap between the robot's edge and the obstacle's
   along the nominal simulation), and the plan time;
2. seeded closed-loop runs of Figure 1's world (``pug_sim.closed_loop``: the world with sensor
   noise and the agent's cascade on one simulated clock, so every figure but the wall time is the
   same on any machine), per planner and noise level: the share of runs with a collision, the
   clearance (a run's least gap to any obstacle: the mean over runs, the 5th percentile, the least),
   the share of runs that arrived, plans per run and wall seconds per run.

    python bench/berth.py [--seeds N] [--noise SD SA ...] [--samples K] [--risk expected|cvar ...]
                          [--section 1|2] [--world FILE]
"""

from __future__ import annotations

import argparse
import itertools
import math
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from pug_agent.cycle import Interpreter  # noqa: E402
from pug_agent.knowledge import KnowledgeBase, load, read_percepts  # noqa: E402
from pug_agent.memory import Entity  # noqa: E402
from pug_agent.planning.motion import MotionParams, plan_motion  # noqa: E402
from pug_agent.planning.rollout import Sampling  # noqa: E402
from pug_agent.simulation import simulate  # noqa: E402
from pug_agent.skills import Intention  # noqa: E402
from pug_sim.closed_loop import LoopOptions, clearance, run_closed_loop  # noqa: E402
from pug_sim.world import load_world  # noqa: E402

KNOWLEDGE = [ROOT / "knowledge" / "robot2d", ROOT / "knowledge" / "berth"]
SCENES = {  # a scene's percepts, for section 1
    "Figure 1": ROOT / "knowledge" / "robot2d" / "scenes" / "table1.percepts.lisp",
    "pass": ROOT / "knowledge" / "berth" / "scenes" / "pass.percepts.lisp",
}
FIGURE1 = ROOT / "knowledge" / "robot2d" / "scenes" / "figure1.world.lisp"


def planned_clearance(
    interp: Interpreter, percepts: list[Entity], plan: tuple[Intention, ...]
) -> dict[str, float]:
    """The least gap between the robot's edge and each obstacle's along the plan's nominal simulation."""
    robot = next(e for e in percepts if e.type == "robot")
    rr = float(robot.attrs["radius"])
    gaps: dict[str, float] = {}
    for step in simulate(interp, percepts, plan, 250).steps:
        for e in step.percepts:
            if e.type == "object" and e.attrs.get("type") == "obstacle":
                gap = float(e.attrs["distance"]) - rr - float(e.attrs["radius"])
                gaps[str(e.id)] = min(gaps.get(str(e.id), math.inf), gap)
    return gaps


def planners(samples: int, risks: list[str]) -> list[tuple[str, Sampling]]:
    out = [("deterministic", Sampling(samples=0))]
    for risk in risks:
        what = "expected" if risk == "expected" else "cvar 10%"
        out.append((f"stochastic, {samples} samples, {what}", Sampling(samples=samples, seed=0, risk=risk)))
    return out


def section1(kb: KnowledgeBase, which: list[tuple[str, Sampling]]) -> None:
    print("== 1. planned from the scenes' percepts (Figure 1: Table 1; pass: knowledge/berth/scenes)")
    print()
    print("| scene | planner | intentions | steps | utility | clearance O1 | clearance O2 | plan s |")
    print("|---|---|---|---|---|---|---|---|")
    interp = Interpreter(kb)
    for (scene, path), (name, sampling) in itertools.product(SCENES.items(), which):
        percepts = read_percepts(path)
        # no wall-clock budget (the closed loop's planners have none either): the same plan on any machine
        params = MotionParams(seconds=math.inf, sampling=sampling)
        plan_motion(interp, percepts, params=params)  # warm: code made once
        t0 = time.perf_counter()
        mp = plan_motion(interp, percepts, params=params)
        took = time.perf_counter() - t0
        gaps = planned_clearance(interp, percepts, mp.intentions)
        plan = " ".join(str(i) for i in mp.intentions)
        o1, o2 = (f"{gaps[o]:.3f}" if o in gaps else "-" for o in ("O1", "O2"))
        print(f"| {scene} | {name} | {plan} | {mp.rollout.steps} | {mp.utility:+.2f} | {o1} | {o2} | "
              f"{took:.2f} |", flush=True)  # fmt: skip


def percentile(values: list[float], q: float) -> float:
    """The nearest-rank ``q`` quantile."""
    ordered = sorted(values)
    return ordered[max(0, math.ceil(q * len(ordered)) - 1)]


def section2(
    kb: KnowledgeBase,
    where: Path,
    which: list[tuple[str, Sampling]],
    noises: list[tuple[float, float]],
    seeds: int,
) -> None:
    world = load_world(where)
    print()
    print(f"== 2. closed loop in {where.name}, {seeds} seeds per row (0 to {seeds - 1}), simulated time")
    print()
    head = ("noise (m, deg)", "planner", "collided", "clearance mean", "p5", "least", "arrived",
            "plans/run", "wall s/run")  # fmt: skip
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for noise in noises:
        for name, sampling in which:
            collided = arrived = 0
            least: list[float] = []
            plans: list[int] = []
            wall = 0.0
            for seed in range(seeds):
                t0 = time.perf_counter()
                options = LoopOptions(noise=noise, seed=seed, max_time=40.0, sampling=sampling)
                r = run_closed_loop(kb, world, options)
                wall += time.perf_counter() - t0
                collided += bool(r.collisions)
                arrived += r.reached
                least.append(min(clearance(r, world).values()))
                plans.append(r.kinds().count("new-plan"))
            row = (f"{noise[0]:g}, {noise[1]:g}", name, f"{collided}/{seeds} ({collided / seeds:.0%})",
                   f"{statistics.mean(least):.3f}", f"{percentile(least, 0.05):.3f}", f"{min(least):.3f}",
                   f"{arrived}/{seeds}", f"{statistics.mean(plans):.1f}", f"{wall / seeds:.2f}")  # fmt: skip
            print("| " + " | ".join(row) + " |", flush=True)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=100, help="closed-loop runs per row (100)")
    p.add_argument(
        "--noise",
        type=float,
        nargs=2,
        action="append",
        metavar=("SD", "SA"),
        help="the simulator's sensor noise, metres and degrees (repeatable; 0.05 3 and 0.1 6)",
    )
    p.add_argument("--samples", type=int, default=16, help="the stochastic planner's samples (16)")
    p.add_argument(
        "--risk", choices=("expected", "cvar"), action="append", help="its risk measure (repeatable)"
    )
    p.add_argument("--section", type=int, choices=(1, 2), action="append", help="run only this section")
    p.add_argument("--world", type=Path, default=FIGURE1, help="section 2's world (Figure 1's)")
    args = p.parse_args(argv)
    noises = [(a, b) for a, b in (args.noise or [(0.05, 3.0), (0.1, 6.0)])]
    which = planners(args.samples, args.risk or ["expected"])
    sections = set(args.section or (1, 2))
    kb = load(KNOWLEDGE)
    if 1 in sections:
        section1(kb, which)
    if 2 in sections:
        section2(kb, args.world, which, noises, args.seeds)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
