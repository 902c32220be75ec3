"""Benchmark: motion planning and mental simulation on the robot2d knowledge.

Prints, in one run:

1. the time to plan the paper's Figure 1 (batch evaluator, and the generic
   interpreter for comparison);
2. simulated steps per second of mental simulation of the Figure 1 plan: the
   scalar backend, the columnar backend batched at several sizes, and
   side by side hand-written loops that compute the same plan on the same
   knowledge (a plain Python loop; a numpy loop batched over the same number of
   candidates, each expression as the knowledge writes it; and the same numpy
   loop simplified by hand where the scene's numbers allow), each checked
   against the interpreter's simulation (total utility, and the positions and
   turn rate at the end) before timing;
3. how plan time grows with 1, 2, 4 and 8 obstacles along the way;
4. repeated mental simulation with noise in the robot2d processes (a variant whose moves draw
   ``normal`` errors): K sampled rollouts of the Figure 1 plan in one columnar batch (alone, and
   with the nominal rollout a planner also makes) against one nominal rollout on the columnar
   backend (and generated, as a planner makes it), and against K on the scalar backend one after
   another; and the plan time with samples;
5. where a columnar batch overtakes generated rollouts one after another (``MIN_BATCH``): the
   Figure 1 plan for 150 steps, and the planner's largest round on each scene of section 3 (its
   candidates repeated), each both ways.

    python bench/planning.py [--quick] [--section N ...]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from pug_agent.compiler import pyrollout  # noqa: E402
from pug_agent.cycle import Interpreter, columnar_backend  # noqa: E402
from pug_agent.knowledge import load, parse_percepts, read_percepts  # noqa: E402
from pug_agent.memory import Entity  # noqa: E402
from pug_agent.motives import Ledger  # noqa: E402
from pug_agent.planning.motion import plan_motion  # noqa: E402
from pug_agent.planning.rollout import (  # noqa: E402
    MIN_BATCH,
    BatchEvaluator,
    InterpreterEvaluator,
)
from pug_agent.simulation import simulate  # noqa: E402
from pug_agent.skills import parse_intentions  # noqa: E402

TABLE1 = ROOT / "knowledge" / "robot2d" / "scenes" / "table1.percepts.lisp"
PLAN = "(move-to R1 O3) (turn-to R1 O3) (avoid-on-left R1 O1) (avoid-on-right R1 O2)"
RR, OR = 0.15, 0.4


def best_of(fn: Callable[[], object], runs: int) -> float:
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def scene(objects: list[tuple[str, str, float, float]]) -> list[Entity]:
    lines = [f"(robot ^id R1 ^radius {RR} ^move-rate 0.0 ^turn-rate 0.0)"]
    for ident, kind, x, y in objects:
        lines.append(
            f"(object ^id {ident} ^type {kind} ^distance {math.hypot(x, y)!r} "
            f"^angle {math.degrees(math.atan2(y, x))!r} ^radius {OR})"
        )
    return parse_percepts("\n".join(lines))


# --------------------------------------------------------------------------- hand-written dynamics


D2R, R2D = 0.017453292519943295, 57.29577951308232  # as the knowledge's *dd and *da convert
REACH, MARGIN = RR + OR + 0.25, RR + OR + 0.3  # the target reached; an obstacle cleared


def _unit(v: float) -> float:
    return 0.0 if v < 0.0 else (1.0 if v > 1.0 else v)


def python_loop(steps: int) -> tuple[float, list[float], list[float], float]:
    """The Figure 1 plan on robot2d's knowledge, written by hand: O3 the target, O1 avoided on the
    left, O2 on the right; every value as the knowledge defines it (the veracities held within 0 and
    1, the summed controls within their limits and perceived on the next step as the robot's rates,
    the overlap and near-miss motives, the achievement paid once).  The total utility, the objects'
    distances and angles at the end, and the robot's turn rate."""
    d = [2.0, 4.123, 6.0]
    a = [0.0, 14.032, 0.0]
    tr = 0.0  # the robot's perceived turn rate: the last step's limited control
    paid = False
    total = 0.0
    for _ in range(steps):
        d1, d2, d3 = d
        a1, a2, a3 = a
        if not paid and d3 < REACH:
            total += 10.0
            paid = True
        for dk in (d1, d2):
            if dk < RR + OR:
                total += -20.0
            elif dk < RR + OR + 0.1:
                total += -1.0
        gap = d3 - (RR + OR)
        at = _unit(0.0 if gap > 10.0 else 1.0 - gap / 10.0)
        facing = _unit(1.0 - a3 / -180.0 if a3 < 0.0 else (1.0 - a3 / 180.0 if a3 > 0.0 else 1.0))
        move = 0.3 * (1.0 - at) if -90.0 < a3 < 90.0 else 0.0
        turn = 5.0 * (1.0 if a3 > 0.0 else (-1.0 if a3 < 0.0 else 0.0)) * (1.0 - facing)
        if (a1 <= a3 or a1 <= -10.0 or (abs(a1) < 10.0 and abs(a1 - a3) < 14.0 and tr >= -1.0)) and (
            a1 > -90.0 and d1 < 2.5
        ):
            need = min(90.0, 57.2958 * (MARGIN / d1))
            v = 1.0 if a1 <= -need else (0.0 if a1 >= 0.0 else -a1 / need)
            turn += 30.0 * (1.0 - _unit(v)) * min(1.0, 1.5 / d1)
        if (
            (a2 > a3 or a2 > 10.0)
            and (abs(a2) >= 10.0 or abs(a2 - a3) >= 14.0 or tr < -1.0)
            and (a2 < 90.0 and d2 < 2.5)
        ):
            need = min(90.0, 57.2958 * (MARGIN / d2))
            v = 1.0 if a2 >= need else (0.0 if a2 <= 0.0 else a2 / need)
            turn += -30.0 * (1.0 - _unit(v)) * min(1.0, 1.5 / d2)
        move = 0.2 if move > 0.2 else (0.0 if move < 0.0 else move)
        tr = turn = 6.0 if turn > 6.0 else (-6.0 if turn < -6.0 else turn)
        for k in range(3):
            dk, ak = d[k], a[k]
            r = ak * D2R
            x = dk * math.cos(r) - move
            y = dk * math.sin(r)
            d[k] = dk + (math.hypot(x, y) - dk)
            a[k] = ak + (((math.atan2(y, x) * R2D - ak + 180.0) % 360.0 - 180.0) + -turn)
    return total, d, a, tr


def numpy_loop(steps: int, b: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The same for ``b`` copies at once, as arrays ((b, 3) for the objects), each expression of the
    knowledge as it is written."""
    d = np.tile([2.0, 4.123, 6.0], (b, 1))
    a = np.tile([0.0, 14.032, 0.0], (b, 1))
    tr = np.zeros(b)
    paid = np.zeros(b, dtype=bool)
    total = np.zeros(b)
    for _ in range(steps):
        d1, d2, d3 = d[:, 0], d[:, 1], d[:, 2]
        a1, a2, a3 = a[:, 0], a[:, 1], a[:, 2]
        total += _utility(d, paid)
        near = d[:, :2]
        gap = d3 - (RR + OR)
        at = np.clip(np.where(gap > 10.0, 0.0, 1.0 - gap / 10.0), 0.0, 1.0)
        facing = np.where(a3 < 0.0, 1.0 - a3 / -180.0, np.where(a3 > 0.0, 1.0 - a3 / 180.0, 1.0))
        facing = np.clip(facing, 0.0, 1.0)
        move = np.where((a3 > -90.0) & (a3 < 90.0), 0.3 * (1.0 - at), 0.0)
        turn = 5.0 * np.sign(a3) * (1.0 - facing)
        need = np.minimum(90.0, 57.2958 * (MARGIN / near))
        slow = np.minimum(1.0, 1.5 / near)
        left = (
            ((a1 <= a3) | (a1 <= -10.0) | ((np.abs(a1) < 10.0) & (np.abs(a1 - a3) < 14.0) & (tr >= -1.0)))
            & (a1 > -90.0) & (d1 < 2.5)
        )  # fmt: skip
        right = (
            ((a2 > a3) | (a2 > 10.0))
            & ((np.abs(a2) >= 10.0) | (np.abs(a2 - a3) >= 14.0) | (tr < -1.0))
            & (a2 < 90.0) & (d2 < 2.5)
        )  # fmt: skip
        n1, n2 = need[:, 0], need[:, 1]
        v1 = np.clip(np.where(a1 <= -n1, 1.0, np.where(a1 >= 0.0, 0.0, -a1 / n1)), 0.0, 1.0)
        v2 = np.clip(np.where(a2 >= n2, 1.0, np.where(a2 <= 0.0, 0.0, a2 / n2)), 0.0, 1.0)
        turn = turn + np.where(left, 30.0 * (1.0 - v1) * slow[:, 0], 0.0)
        turn = turn + np.where(right, -30.0 * (1.0 - v2) * slow[:, 1], 0.0)
        move = np.clip(move, 0.0, 0.2)
        tr = turn = np.clip(turn, -6.0, 6.0)
        d, a = _moved(d, a, move, turn)
    return total, d, a, tr


def numpy_loop_folded(steps: int, b: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The same again, simplified by hand where the numbers allow it: each ``cond`` of a veracity
    folded into one clamp (``1 - |a|/180`` for facing, ``s/need`` within 0 and 1 for clearing), the
    two avoidances' veracities and pushes computed side by side, ``np.clip`` (a Python wrapper)
    written as ``minimum`` and ``maximum``, and the lower limit of the move dropped (it is never
    negative).  These hold for the values this scene has (positive distances, no NaN), which a
    compiler cannot know of the knowledge."""
    d = np.tile([2.0, 4.123, 6.0], (b, 1))
    a = np.tile([0.0, 14.032, 0.0], (b, 1))
    tr = np.zeros(b)
    paid = np.zeros(b, dtype=bool)
    total = np.zeros(b)
    lo, hi, where, ab = np.maximum, np.minimum, np.where, np.abs
    for _ in range(steps):
        d1, d2, d3 = d[:, 0], d[:, 1], d[:, 2]
        a1, a2, a3 = a[:, 0], a[:, 1], a[:, 2]
        total += _utility(d, paid)
        near = d[:, :2]
        at = lo(hi(1.0 - (d3 - (RR + OR)) / 10.0, 1.0), 0.0)
        facing = lo(1.0 - ab(a3) / 180.0, 0.0)
        move = where(ab(a3) < 90.0, 0.3 * (1.0 - at), 0.0)
        turn = 5.0 * np.sign(a3) * (1.0 - facing)
        need = hi(90.0, 57.2958 * (MARGIN / near))
        slow = hi(1.0, 1.5 / near)
        left = (
            ((a1 <= a3) | (a1 <= -10.0) | ((ab(a1) < 10.0) & (ab(a1 - a3) < 14.0) & (tr >= -1.0)))
            & (a1 > -90.0)
            & (d1 < 2.5)
        )
        right = (
            ((a2 > a3) | (a2 > 10.0))
            & ((ab(a2) >= 10.0) | (ab(a2 - a3) >= 14.0) | (tr < -1.0))
            & (a2 < 90.0)
            & (d2 < 2.5)
        )
        v = lo(hi(np.stack((-a1, a2), axis=1) / need, 1.0), 0.0)
        push = where(np.stack((left, right), axis=1), (1.0 - v) * slow, 0.0)
        turn = turn + 30.0 * push[:, 0] - 30.0 * push[:, 1]
        move = hi(move, 0.2)
        tr = turn = lo(hi(turn, 6.0), -6.0)
        d, a = _moved(d, a, move, turn)
    return total, d, a, tr


def _utility(d: np.ndarray, paid: np.ndarray) -> np.ndarray:
    """A step's utility of each copy: the target reached pays 10 once (``paid`` updated), each
    obstacle overlapped costs 20 and one missed by less than 0.1 costs 1."""
    pays = ~paid & (d[:, 2] < REACH)
    paid |= pays
    near = d[:, :2]
    bumps = np.where(near < RR + OR, -20.0, np.where(near < RR + OR + 0.1, -1.0, 0.0))
    return np.where(pays, 10.0, 0.0) + bumps.sum(axis=1)


def _moved(d: np.ndarray, a: np.ndarray, move: np.ndarray, turn: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The objects' distances and angles after a step of the robot's move and turn (the move and
    turn processes' changes added, as the knowledge sums them)."""
    r = a * D2R
    x = d * np.cos(r) - move[:, None]
    y = d * np.sin(r)
    da = np.remainder(np.arctan2(y, x) * R2D - a + 180.0, 360.0) - 180.0
    return d + (np.hypot(x, y) - d), a + (da - turn[:, None])


def check_hand_loops(interp: Interpreter, percepts: list[Entity], intentions: list[Any]) -> None:
    """Each hand-written loop against the interpreter's simulation of the plan, step counts from 1
    to past the goal: the same total utility, and the same distances, angles and turn rate at the
    end (to 1e-9; numpy's cos and sin may differ from math's in the last bit)."""
    for steps in (1, 5, 20, 60, 150):
        sim = simulate(interp, percepts, intentions, steps, stop_on_goals=False)
        end = {e.id: e.attrs for e in sim.final_percepts}
        want_d = [end[o]["distance"] for o in ("O1", "O2", "O3")]
        want_a = [end[o]["angle"] for o in ("O1", "O2", "O3")]
        got: list[tuple[Any, Any, Any, Any]] = [python_loop(steps)]
        got += [loop(steps, 3) for loop in (numpy_loop, numpy_loop_folded)]
        for total, d, a, tr in got:
            assert np.all(np.asarray(total) == sim.total_utility), (steps, total, sim.total_utility)
            assert np.allclose(d, want_d, rtol=0, atol=1e-9) and np.allclose(a, want_a, rtol=0, atol=1e-9)
            assert np.allclose(tr, end["R1"]["turn-rate"], rtol=0, atol=1e-9), steps


# --------------------------------------------------------------------------- the benchmark


def cold(interp: Interpreter) -> None:
    """Forget the generated code and the groundings made so far, as a process planning for the
    first time has none."""
    from pug_agent.compiler import codegen

    codegen._COMPILED.clear()
    backend = columnar_backend(interp.kb)
    backend._groundings.clear()
    backend._by_entities.clear()


def section1(interp: Interpreter, percepts: list[Entity], runs: int) -> None:
    print("== 1. plan Figure 1 (Table 1(b) percepts)")
    mp = plan_motion(interp, percepts)
    t_default = best_of(lambda: plan_motion(interp, percepts), runs)
    t_batch = best_of(
        lambda: plan_motion(interp, percepts, evaluator=BatchEvaluator(interp, min_batch=1)), runs
    )
    t_interp = best_of(lambda: plan_motion(interp, percepts, evaluator=InterpreterEvaluator(interp)), runs)
    t_cold = best_of(lambda: (cold(interp), plan_motion(interp, percepts)), 1)
    print(f"  plan: {' '.join(str(i) for i in mp.intentions)}; utility {mp.utility:+.1f}")
    print(f"  {'evaluator':<46} {'seconds':>9} {'candidates':>11} {'sim. steps':>11}")
    rows = (
        (f"default (batch from {MIN_BATCH} candidates x percepts)", t_default),
        ("default, code not yet made (the first plan)", t_cold),
        ("columnar batch always", t_batch),
        ("scalar backend always", t_interp),
    )
    for name, t in rows:
        print(f"  {name:<46} {t:>9.3f} {mp.candidates_considered:>11} {mp.simulated_steps:>11}")
    per_step, hand = plan_step_and_hand_cycle(interp, percepts, runs)
    print(
        f"  per simulated step (default): {1e6 * per_step:.1f} us; one hand-written cycle of this scene: "
        f"{1e6 * hand:.1f} us; ratio {per_step / hand:.1f}x (timed in turn)"
    )


def plan_step_and_hand_cycle(interp: Interpreter, percepts: list[Entity], runs: int) -> tuple[float, float]:
    """The default plan's time per simulated step, and one cycle of the scene by bench/cycle.py's
    hand-written Python function, timed in turn (cycle.best_times) so that the machine's busy
    spells fall on both alike."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("cycle_bench", ROOT / "bench" / "cycle.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    target = next(e.id for e in percepts if e.attrs.get("type") == "target")
    steps = plan_motion(interp, percepts).simulated_steps
    t_plan, t_hand = mod.best_times(
        [lambda: plan_motion(interp, percepts), lambda: mod.hand_written(percepts, target)], 0.2 * runs
    )
    return t_plan / steps, t_hand


def section2(interp: Interpreter, percepts: list[Entity], runs: int) -> None:
    print("\n== 2. mental simulation of the Figure 1 plan, simulated steps per second")
    intentions = parse_intentions(PLAN)
    steps = 150
    want = simulate(interp, percepts, intentions, steps, stop_on_goals=False).total_utility
    assert want == 10.0, want
    check_hand_loops(interp, percepts, intentions)
    rows = []
    t = best_of(lambda: simulate(interp, percepts, intentions, steps, stop_on_goals=False), runs)
    rows.append(("scalar backend (simulate)", 1, steps / t))
    backend = columnar_backend(interp.kb)
    g = backend.ground(percepts, intentions, steps=True)
    t0 = time.perf_counter()
    pyrollout.rollout_function(g, 1.0)
    t_gen = time.perf_counter() - t0
    one = [1.0] * len(intentions)

    def generated() -> dict[str, object]:
        return pyrollout.rollout(g, one, steps, Ledger(), None, interp.threshold, stop_on_goals=False)

    assert generated()["total"][0] == want  # type: ignore[index]
    t = best_of(generated, runs)
    rows.append(("generated scalar rollout", 1, steps / t))
    t = best_of(lambda: python_loop(steps), runs)
    py_rate = steps / t
    rows.append(("hand-written Python loop", 1, py_rate))
    hands = (("hand-written numpy loop", numpy_loop), ("hand-written, folded", numpy_loop_folded))
    for b in (1, 16, 64, 256):
        g = backend.ground(percepts, intentions, steps=True)
        include = np.ones((b, len(intentions)))

        def run(g=g, include=include):  # type: ignore[no-untyped-def]
            return backend.rollouts(g, include, steps, Ledger(), None, interp.threshold, stop_on_goals=False)

        out = run()
        assert np.all(out["total"] == want), (out["total"][:3], want)
        t = best_of(run, runs)
        rows.append(("columnar batch", b, b * steps / t))
        if b > 1:
            t = best_of(lambda b=b: [generated() for _ in range(b)], runs)
            rows.append(("generated, one after another", b, b * steps / t))
        for name, loop in hands:
            t = best_of(lambda b=b, loop=loop: loop(steps, b), runs)  # type: ignore[misc]  # a lambda's default
            rows.append((name, b, b * steps / t))
    print(f"  {'simulator':<28} {'batch':>6} {'steps/s':>12} {'vs hand loop':>13} {'vs folded':>10}")
    hand = {b: r for name, b, r in rows if name == "hand-written numpy loop"}
    folded = {b: r for name, b, r in rows if name == "hand-written, folded"}
    for name, b, rate in rows:
        if name in ("columnar batch", "generated, one after another"):
            ratio = f"{hand[b] / rate:>12.2f}x {folded[b] / rate:>9.2f}x"
        elif name in ("scalar backend (simulate)", "generated scalar rollout"):
            ratio = f"{py_rate / rate:>12.2f}x"
        else:
            ratio = ""
        print(f"  {name:<28} {b:>6} {rate:>12,.0f} {ratio}")
    print("  (vs hand loop: how many times faster the hand-written loop of the same kind and batch is;")
    print("   every hand-written loop checked against the interpreter's simulation, numbers and all)")
    print(f"  (the generated rollout's code, made once per grounding: {1e3 * t_gen:.1f} ms)")


def section3(interp: Interpreter, runs: int) -> None:
    print("\n== 3. plan time with more obstacles along the way (seconds: default, batch always, interpreter)")
    head = ("obstacles", "default", "batch", "interp.", "candidates", "sim. steps", "intentions")
    print("  " + " ".join(f"{h:>{max(9, len(h))}}" for h in head) + f" {'utility':>8}")
    for n in (1, 2, 4, 8):
        objects = [(f"O{k + 1}", "obstacle", 1.5 + 1.25 * k, 0.3 * (-1) ** k) for k in range(n)]
        objects.append(("T", "target", 1.5 + 1.25 * n + 1.0, 0.0))
        p = scene(objects)
        res = plan_motion(interp, p)
        k = max(1, runs // 2)
        t = best_of(lambda p=p: plan_motion(interp, p), k)
        tb = best_of(lambda p=p: plan_motion(interp, p, evaluator=BatchEvaluator(interp, min_batch=1)), k)
        ti = best_of(lambda p=p: plan_motion(interp, p, evaluator=InterpreterEvaluator(interp)), k)
        print(
            f"  {n:>9} {t:>9.3f} {tb:>9.3f} {ti:>9.3f} {res.candidates_considered:>10} "
            f"{res.simulated_steps:>10} {len(res.intentions):>10} {res.utility:>+8.1f}"
        )


NOISE = (  # robot2d's processes with an error drawn on each move (per object, docs/semantics.md)
    ("^distance (*dd ?d ?a ?m)", "^distance (+ (*dd ?d ?a ?m) (normal 0.0 0.004))"),
    ("^angle    (*da ?d ?a ?m)", "^angle    (+ (*da ?d ?a ?m) (normal 0.0 0.3))"),
)


def noisy_robot2d(where: Path) -> Interpreter:
    """The robot2d knowledge with noise in its move process, written under ``where``."""
    import shutil

    shutil.copytree(
        ROOT / "knowledge" / "robot2d", where, dirs_exist_ok=True, ignore=shutil.ignore_patterns("scenes")
    )
    processes = where / "processes.lisp"
    text = processes.read_text()
    for old, new in NOISE:
        assert old in text, old
        text = text.replace(old, new)
    processes.write_text(text)
    return Interpreter(load(where))


def section4(runs: int) -> None:
    import tempfile

    from pug_agent.planning.motion import MotionParams
    from pug_agent.planning.rollout import Budget, Sampling, sampled_rollouts

    print("\n== 4. repeated mental simulation, noise in the moves (the Figure 1 plan, to its goal)")
    with tempfile.TemporaryDirectory() as tmp:
        interp = noisy_robot2d(Path(tmp))
        percepts = read_percepts(TABLE1)
        plan = tuple(parse_intentions(PLAN))
        batch = BatchEvaluator(interp)
        scalar = InterpreterEvaluator(interp)

        def one(ev: object, k: int) -> list[object]:
            sampling = Sampling(samples=k, seed=1)
            return sampled_rollouts(ev, sampling, percepts, Ledger(), [plan], 250, None, Budget(60, 10**8))  # type: ignore[arg-type]  # an evaluator

        def nominal(ev: object) -> list[object]:
            return ev.rollouts(percepts, Ledger(), [plan], 250, None, Budget(60, 10**8))  # type: ignore[attr-defined, no-any-return]  # an evaluator

        def samples_only(k: int) -> list[object]:  # the K sampled rollouts alone, as one batch
            return batch.rollouts(  # type: ignore[no-any-return]  # rollouts
                percepts, Ledger(), [plan] * k, 250, None, Budget(60, 10**8), draws=(1, list(range(k)))
            )

        base = best_of(lambda: nominal(BatchEvaluator(interp, min_batch=1)), runs)
        print(f"  {'what':<52} {'seconds':>9} {'vs one':>8}")
        print(f"  {'one rollout, columnar (nominal)':<52} {base:>9.4f} {1.0:>7.2f}x")
        t = best_of(lambda: nominal(batch), runs)  # one plan: below MIN_BATCH, generated code
        print(f"  {'one rollout, generated (nominal)':<52} {t:>9.4f} {t / base:>7.2f}x")
        t = best_of(lambda: samples_only(32), runs)
        print(f"  {'32 sampled alone, one columnar batch':<52} {t:>9.4f} {t / base:>7.2f}x")
        for k in (8, 32):
            t = best_of(lambda k=k: one(batch, k), runs)
            print(f"  {f'one + {k} sampled, the samples one columnar batch':<52} {t:>9.4f} {t / base:>7.2f}x")
        t1 = best_of(lambda: nominal(scalar), runs)
        t = best_of(lambda: one(scalar, 32), max(1, runs // 2))
        print(f"  {'one rollout, scalar backend':<52} {t1:>9.4f} {t1 / base:>7.2f}x")
        print(f"  {'one + 32 sampled, scalar backend one after another':<52} {t:>9.4f} {t / base:>7.2f}x")
        (ro,) = one(batch, 32)
        u = ro.samples  # type: ignore[attr-defined]
        print(f"  (32 samples' utilities from {min(u):+.1f} to {max(u):+.1f}, mean {sum(u) / len(u):+.1f};"
              f" nominal {ro.nominal:+.1f})")  # type: ignore[attr-defined]  # fmt: skip
        for k in (1, 16):
            params = MotionParams(sampling=Sampling(samples=k, seed=1))
            t = best_of(lambda params=params: plan_motion(interp, percepts, params=params), max(1, runs // 2))
            mp = plan_motion(interp, percepts, params=params)
            print(f"  plan Figure 1 with {k:>2} sample(s): {t:.3f} s, utility {mp.utility:+.1f}, "
                  f"{' '.join(str(i) for i in mp.intentions)}")  # fmt: skip


def section5(interp: Interpreter, percepts: list[Entity], runs: int) -> None:
    from pug_agent.planning import rollout

    print(f"\n== 5. columnar batch / generated rollouts one after another (MIN_BATCH, now {MIN_BATCH})")
    intentions = parse_intentions(PLAN)
    backend = columnar_backend(interp.kb)
    g = backend.ground(percepts, intentions, steps=True)
    one = [1.0] * len(intentions)
    steps = 150

    def batch(b: int) -> object:
        include = np.ones((b, len(intentions)))
        return backend.rollouts(g, include, steps, Ledger(), None, interp.threshold, stop_on_goals=False)

    def generated(b: int) -> object:
        return [
            pyrollout.rollout(g, one, steps, Ledger(), None, interp.threshold, stop_on_goals=False)
            for _ in range(b)
        ]

    head = f"{'candidates':>10} {'x percepts':>10} {'batch ms':>9} {'generated ms':>13} {'gen./batch':>11}"
    print("  the Figure 1 plan, 150 steps each (every candidate as long)")
    print(f"  {head}")
    for b in (8, 16, 24, 32, 48, 64):
        tb = best_of(lambda b=b: batch(b), runs)  # type: ignore[misc]  # a lambda's default
        tg = best_of(lambda b=b: generated(b), runs)  # type: ignore[misc]  # a lambda's default
        print(f"  {b:>10} {b * len(percepts):>10} {1e3 * tb:>9.2f} {1e3 * tg:>13.2f} {tg / tb:>11.2f}")
    # the planner's own rounds: plans of different lengths, each stopping on its goals (a batch
    # runs until its longest stops)
    largest: list[tuple[int, tuple[Any, ...]]] = []
    real = rollout.BatchEvaluator.rollouts

    def keep(self: BatchEvaluator, *args: Any, **kwargs: Any) -> Any:
        assert not kwargs.get("give_up") and not kwargs.get("draws")
        largest.append((len(args[2]) * len(args[0]), args))
        return real(self, *args, **kwargs)

    print("  the planner's largest round on a scene of section 3, its candidates repeated")
    print(f"  {'obstacles':>10} {head}")
    for n in (4, 8):
        objects = [(f"O{k + 1}", "obstacle", 1.5 + 1.25 * k, 0.3 * (-1) ** k) for k in range(n)]
        objects.append(("T", "target", 1.5 + 1.25 * n + 1.0, 0.0))
        largest.clear()
        rollout.BatchEvaluator.rollouts = keep  # type: ignore[method-assign]  # recording the rounds
        try:
            plan_motion(interp, scene(objects))
        finally:
            rollout.BatchEvaluator.rollouts = real  # type: ignore[method-assign]
        _, args = max(largest, key=lambda x: x[0])
        for rep in (1, 2, 4, 8):
            more = list(args)
            more[2] = list(args[2]) * rep
            if len(more) > 7 and more[7] is not None:  # give_up, per candidate
                more[7] = list(more[7]) * rep
            tb, tg = (
                best_of(lambda mb=mb, more=more: BatchEvaluator(interp, min_batch=mb).rollouts(*more), runs)  # type: ignore[misc]  # a lambda's default
                for mb in (1, 10**9)
            )
            k = len(more[2])
            row = f"{k:>10} {k * len(more[0]):>10} {1e3 * tb:>9.2f} {1e3 * tg:>13.2f} {tg / tb:>11.2f}"
            print(f"  {n:>10} {row}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repetitions")
    ap.add_argument(
        "--section",
        type=int,
        action="append",
        choices=(1, 2, 3, 4, 5),
        help="run only this section (repeatable)",
    )
    args = ap.parse_args(argv)
    sections = set(args.section or (1, 2, 3, 4, 5))
    runs = 2 if args.quick else 5
    interp = Interpreter(load(ROOT / "knowledge" / "robot2d"))
    percepts = read_percepts(TABLE1)
    if 1 in sections:
        section1(interp, percepts, runs)
    if 2 in sections:
        section2(interp, percepts, runs)
    if 3 in sections:
        section3(interp, runs)
    if 4 in sections:
        section4(runs)
    if 5 in sections:
        section5(interp, percepts, runs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
