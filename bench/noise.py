"""Benchmark: the agent under sensor noise, many seeds, in the in-process closed loop.

Each run steps the world (``pug_sim.env.Env``, Gaussian noise on every distance and angle) and the
agent's cascade on one simulated clock (``pug_sim.closed_loop``), so the figures do not depend on the
machine's load; only the wall time per run does.  For each scene and setting it prints how many seeds
reached every destination, how many collided, how many stopped short with their goals paid (the
failure that confirming achievements removes), divergences and plans per run, and the wall time.

Settings: the agent as it runs (achievements confirmed on 3 readings, the sensor's noise declared),
the paper's immediate payment (``--confirm 1``), and both against a world that counts arrival at the
motive's own margin (0.25) instead of the repository's 0.35.

    python bench/noise.py [--seeds N] [--noise SD SA]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from pug_agent.knowledge import load  # noqa: E402
from pug_sim.closed_loop import LoopOptions, run_closed_loop  # noqa: E402
from pug_sim.world import WorldState, load_world  # noqa: E402

KNOWLEDGE = ROOT / "knowledge"
SCENES = {
    "Figure 1": ([KNOWLEDGE / "robot2d"], KNOWLEDGE / "robot2d" / "scenes" / "figure1.world.lisp"),
    "errands": (
        [KNOWLEDGE / "robot2d", KNOWLEDGE / "errands"],
        KNOWLEDGE / "errands" / "scenes" / "deliver.world.lisp",
    ),
}


def tight(world: WorldState) -> WorldState:
    """The world counting arrival at the motives' own margin."""
    return replace(world, objects=tuple(replace(o, arrival=0.25) if o.margin else o for o in world.objects))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--noise", type=float, nargs=2, default=(0.05, 3.0), metavar=("SD", "SA"))
    args = p.parse_args()
    noise = (args.noise[0], args.noise[1])
    print(f"noise {noise[0]} m, {noise[1]} degrees; {args.seeds} seeds per row; closed loop, simulated time")
    print()
    head = ("scene", "arrival", "confirm", "reached", "collided", "stopped short", "divergences/run",
            "plans/run", "sim s/run", "wall s/run")  # fmt: skip
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for name, (kb_paths, world_path) in SCENES.items():
        kb = load(kb_paths)
        world = load_world(world_path)
        for arrival, w in (("0.35 (declared)", world), ("0.25 (the motive's)", tight(world))):
            for confirm in (3, 1):
                reached = collided = short = 0
                divergences, plans, sim_t, wall = [], [], [], []
                for seed in range(args.seeds):
                    t0 = time.perf_counter()
                    options = LoopOptions(noise=noise, seed=seed, max_time=40.0, confirm=confirm)
                    r = run_closed_loop(kb, w, options)
                    wall.append(time.perf_counter() - t0)
                    kinds = r.kinds()
                    paid = kinds.count("achieved")
                    reached += r.reached
                    collided += bool(r.collisions)
                    short += (not r.reached) and paid >= len(w.destinations)
                    divergences.append(kinds.count("diverging"))
                    plans.append(kinds.count("new-plan"))
                    sim_t.append(r.time)
                n = args.seeds
                row = (name, arrival, str(confirm), f"{reached}/{n}", f"{collided}/{n}", f"{short}/{n}",
                       f"{statistics.mean(divergences):.2f}", f"{statistics.mean(plans):.1f}",
                       f"{statistics.mean(sim_t):.1f}", f"{statistics.mean(wall):.2f}")  # fmt: skip
                print("| " + " | ".join(row) + " |", flush=True)


if __name__ == "__main__":
    main()
