"""Benchmark: what the live view costs, per message and per plan.

Side by side, in one run: converting a world message to Foxglove's messages (most are not drawn: the
scene is drawn at most ten times per simulated second), one drawn scene with an observed path of N
points, a plan's trajectory message, and the motion level's extra simulation per new plan beside the
planning itself (Figure 1).  Sizes of the messages made.  Medians of repeated runs.

    python bench/view.py [--quick]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from pug_agent.cycle import Interpreter  # noqa: E402
from pug_agent.knowledge import load, read_percepts  # noqa: E402
from pug_agent.motives import Ledger  # noqa: E402
from pug_agent.runtime.board import Board, PerceptSample  # noqa: E402
from pug_agent.runtime.levels.belief import BeliefLevel  # noqa: E402
from pug_agent.runtime.levels.motion import MotionLevel  # noqa: E402
from pug_agent.runtime.planners import resolve_planners  # noqa: E402
from pug_agent.runtime.trace import Tracer, tick  # noqa: E402
from pug_agent.transport.codec import TraceItem, TraceMsg, WorldMsg, encode  # noqa: E402
from pug_agent.view.scene import SceneView  # noqa: E402
from pug_sim.node import world_entities  # noqa: E402
from pug_sim.world import load_world  # noqa: E402

KB = ROOT / "knowledge" / "robot2d"
TABLE1 = KB / "scenes" / "table1.percepts.lisp"
FIGURE1 = KB / "scenes" / "figure1.world.lisp"


class Recorder:
    def __init__(self) -> None:
        self.traces: list[tuple[str, int, list[object]]] = []

    def control(self, *_: object) -> None: ...

    def event(self, *_: object) -> None: ...

    def trace(self, level: str, cycle: int, items: list[object]) -> None:
        self.traces.append((level, cycle, items))


def median_s(fn: Callable[[], object], repeat: int) -> float:
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return statistics.median(out)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    repeat = 3 if args.quick else 9
    entities = world_entities(load_world(FIGURE1))
    rows: list[tuple[str, float, int]] = []

    def worlds(n: int, dt: float) -> list[WorldMsg]:
        return [WorldMsg(k, 0.0, k * dt, entities, publisher="bench-0123456789abcdef") for k in range(n)]

    msgs = worlds(500, 0.02)  # 50 Hz, as pug sim publishes

    def feed_all() -> None:
        v = SceneView("R1")
        for m in msgs:
            v.feed("world", m)

    rows.append(("world message, 50 Hz (1 in 5 drawn)", median_s(feed_all, repeat) / len(msgs), 0))
    for points in (10, 200, 1000):
        view = SceneView("R1")
        view.observed = [(0.05 * k, 0.0) for k in range(points)]
        drawn = worlds(1, 1.0)[0]
        out = view.feed("world", drawn)
        size = sum(len(o.data) for o in out)

        def draw(view: SceneView = view, drawn: WorldMsg = drawn) -> None:
            view.drawn_at = float("-inf")
            view.feed("world", drawn)

        rows.append((f"drawn scene, observed path of {points} points", median_s(draw, repeat * 20), size))

    kb = load([KB])
    planner = resolve_planners()[0]
    plan_s, traj_s = [], []
    traj_msg = None
    for _ in range(repeat):
        board, rec = Board(), Recorder()
        seen = [Tracer(rec)]
        first = PerceptSample(read_percepts(TABLE1), 0, 0.0, 0.0)
        tick(seen, BeliefLevel(Interpreter(kb), board).step, first, 0.0)
        motion = MotionLevel(planner, Interpreter(kb), board)
        t0 = time.perf_counter()
        tick(seen, motion.step, 0.0, time.perf_counter)
        whole = time.perf_counter() - t0
        t1 = time.perf_counter()
        assert board.beliefs is not None
        motion._trajectory(motion.interpreter, board.plan, board.beliefs, Ledger(), None)
        traj_s.append(time.perf_counter() - t1)
        plan_s.append(whole - traj_s[-1])
        level, cycle, items = rec.traces[-1]
        traj_msg = TraceMsg(  # type: ignore[misc]
            0, 0.0, level, cycle, tuple(TraceItem(*i) for i in items), publisher="bench-0123456789abcdef"
        )
    assert traj_msg is not None
    view = SceneView("R1")
    view.feed("world", worlds(1, 0.0)[0])
    size = sum(len(o.data) for o in view.feed("trace", traj_msg))
    rows.append(
        (
            "trajectory message to the plan's path",
            median_s(lambda: view.feed("trace", traj_msg), repeat),
            size,
        )
    )
    rows.append(("motion level: planning Figure 1", statistics.median(plan_s), 0))
    rows.append(("motion level: the extra simulation for trace/trajectory", statistics.median(traj_s),
                 len(encode(traj_msg))))  # fmt: skip

    print(f"{'what':<58} {'median':>10}  {'bytes made':>10}")
    for what, s, size in rows:
        shown = f"{s * 1e6:7.0f} us" if s < 0.01 else f"{s * 1e3:7.1f} ms"
        print(f"{what:<58} {shown:>10}  {size or '':>10}")
    share = statistics.median(traj_s) / statistics.median(plan_s)
    print(f"\nthe extra simulation takes {share:.2f} of planning's time")


if __name__ == "__main__":
    main()
