"""Benchmark: one full state-processing cycle of the robot2d knowledge.

One cycle = inference, utilities, controls and predictions, for a robot and N
objects (one target, the rest obstacles), with the intentions
``(move-to R1 T) (turn-to R1 T)``.  Side by side, in the same run: the
interpreter, and a hand-written Python function that computes the same numbers
for the same percepts (checked equal before timing).

    python bench/cycle.py [--quick]
"""

from __future__ import annotations

import argparse
import gc
import math
import random
import sys
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from pug_agent.cycle import Interpreter  # noqa: E402
from pug_agent.knowledge import load  # noqa: E402
from pug_agent.memory import Entity  # noqa: E402
from pug_agent.skills import Intention  # noqa: E402

# The paper's Tables 1 to 4 (and the approaching concept), not the planning knowledge beside them.
TABLES = ("concepts.lisp", "motives.lisp", "skills.lisp", "processes.lisp")
KB_FILES = [ROOT / "knowledge" / "robot2d" / f for f in TABLES]


def scene(n: int, seed: int = 1) -> list[Entity]:
    rnd = random.Random(seed)
    out = [Entity("robot", "R1", {"radius": 0.15, "move-rate": 0.0, "turn-rate": 0.0})]
    for i in range(n):
        kind = "target" if i == 0 else "obstacle"
        out.append(
            Entity(
                "object",
                f"O{i}",
                {
                    "type": kind,
                    "distance": rnd.uniform(0.5, 12.0),
                    "angle": rnd.uniform(-179, 179),
                    "radius": 0.4,
                },
            )
        )
    return out


def _dd(d: float, a: float, m: float) -> tuple[float, float]:
    r = math.radians(a)
    x = d * math.cos(r) - m
    y = d * math.sin(r)
    da = math.degrees(math.atan2(y, x)) - a
    return math.hypot(x, y) - d, (da + 180.0) % 360.0 - 180.0


def hand_written(percepts: list[Entity], target: str, threshold: float = 0.5) -> dict[str, object]:
    """The same cycle written directly in Python, for one robot."""
    robot = percepts[0]
    rid, rr = robot.id, robot.attrs["radius"]
    objects = percepts[1:]
    veracity: dict[tuple[str, str], float] = {}
    utility: dict[tuple[str, str], float] = {}
    for o in objects:
        a = o.attrs
        od, ang, orad = a["distance"], a["angle"], a["radius"]
        d = od - (rr + orad)  # type: ignore[operator]
        veracity[("robot-at", o.id)] = 0.0 if d > 10.0 else min(1.0, max(0.0, 1.0 - d / 10.0))  # type: ignore[operator]
        if ang < 0.0:  # type: ignore[operator]
            v = 1.0 - ang / -180.0  # type: ignore[operator]
        elif ang > 0.0:  # type: ignore[operator]
            v = 1.0 - ang / 180.0  # type: ignore[operator]
        else:
            v = 1.0
        veracity[("robot-facing", o.id)] = min(1.0, max(0.0, v))
        if a["type"] == "obstacle":
            gap = d
            v = 0.0 if gap > 1.0 else (1.0 if gap < 0.0 else 1.0 - gap)  # type: ignore[operator]
            veracity[("approaching", o.id)] = v
            utility[("approaching", o.id)] = -20.0 if od < rr + orad else 0.0  # type: ignore[operator]
        elif a["type"] == "target":
            utility[("robot-at", o.id)] = 10.0 if od < rr + orad + 0.25 else 0.0  # type: ignore[operator]
    t = next(o for o in objects if o.id == target)
    move = turn = 0.0
    if -90 < t.attrs["angle"] < 90:  # type: ignore[operator]
        move = 0.3 * (1.0 - veracity[("robot-at", target)])
    ta = t.attrs["angle"]
    sign = 1.0 if ta > 0 else (-1.0 if ta < 0 else 0.0)  # type: ignore[operator]
    turn = 5.0 * sign * (1.0 - veracity[("robot-facing", target)])
    changes: dict[str, tuple[float, float]] = {}
    nxt = [Entity("robot", rid, {**robot.attrs, "move-rate": move, "turn-rate": turn})]
    for o in objects:
        dd, da = _dd(o.attrs["distance"], o.attrs["angle"], move)  # type: ignore[arg-type]
        da -= turn
        changes[o.id] = (dd, da)  # type: ignore[index]
        nxt.append(
            Entity(
                "object",
                o.id,
                {**o.attrs, "distance": o.attrs["distance"] + dd, "angle": o.attrs["angle"] + da},  # type: ignore[operator]
            )
        )
    controls = (move, turn)
    return {"veracity": veracity, "utility": utility, "controls": controls, "changes": changes, "next": nxt}


def check_same(interp: Interpreter, percepts: list[Entity], target: str) -> None:
    r = interp.cycle(percepts, [Intention("move-to", ("R1", target)), Intention("turn-to", ("R1", target))])
    h = hand_written(percepts, target)
    for (pred, oid), v in h["veracity"].items():  # type: ignore[attr-defined]
        got = r.state.veracity((pred, ("R1", oid)))
        assert math.isclose(got, v, abs_tol=1e-9), (pred, oid, got, v)
    for (pred, oid), u in h["utility"].items():  # type: ignore[attr-defined]
        assert math.isclose(r.utility((pred, ("R1", oid))), u), (pred, oid)
    c = r.controls[("robot", "R1")]
    assert math.isclose(c["move-rate"], h["controls"][0]) and math.isclose(c["turn-rate"], h["controls"][1])  # type: ignore[index]
    for oid, (dd, da) in h["changes"].items():  # type: ignore[attr-defined]
        ch = r.changes[("object", oid)]
        assert math.isclose(ch["distance"], dd, abs_tol=1e-9) and math.isclose(ch["angle"], da, abs_tol=1e-9)
    for a, b in zip(r.next_percepts, h["next"], strict=True):  # type: ignore[call-overload]
        for k, v in b.attrs.items():
            assert a.attrs[k] == v or math.isclose(a.attrs[k], v, abs_tol=1e-9), (a.id, k)


def best_time(fn: Callable[[], object], budget: float) -> float:
    """Fastest of several batches, each timed over enough calls to last ~budget/7 seconds.

    The minimum is the figure least disturbed by other work on the machine.
    """
    t0 = time.perf_counter()
    fn()
    one = max(time.perf_counter() - t0, 1e-7)
    calls = max(1, int(budget / 7 / one))
    samples = []
    gc.collect()
    gc.disable()  # a collection landing in one side's batch and not the other's is noise, not speed
    try:
        for _ in range(7):
            t0 = time.perf_counter()
            for _ in range(calls):
                fn()
            samples.append((time.perf_counter() - t0) / calls)
    finally:
        gc.enable()
    return min(samples)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="shorter timings")
    args = ap.parse_args()
    budget = 0.3 if args.quick else 1.5
    interp = Interpreter(load(KB_FILES))
    rows = []
    for n in (4, 100, 1000, 10000):
        percepts = scene(n)
        target = "O0"
        check_same(interp, percepts, target)
        intentions = [Intention("move-to", ("R1", target)), Intention("turn-to", ("R1", target))]
        t_pug = best_time(lambda p=percepts, i=intentions: interp.cycle(p, i, record=False), budget)
        t_hand = best_time(lambda p=percepts, t=target: hand_written(p, t), budget)
        rows.append((n, t_pug, t_hand))
    print("one full cycle of robot2d (infer, utilities, controls, predictions); same numbers checked equal")
    print(f"{'objects':>8} {'pug (us)':>12} {'hand (us)':>12} {'ratio':>7} {'pug us/object':>14}")
    for n, tp, th in rows:
        print(f"{n:>8} {tp * 1e6:>12.1f} {th * 1e6:>12.1f} {tp / th:>7.2f} {tp * 1e6 / n:>14.2f}")
    n0, t0, _ = rows[1]
    n1, t1, _ = rows[-1]
    print(f"growth from {n0} to {n1} objects: x{t1 / t0:.1f} time for x{n1 / n0:.0f} objects")


if __name__ == "__main__":
    main()
