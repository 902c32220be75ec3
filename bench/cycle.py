"""Benchmark: one full state-processing cycle of the robot2d knowledge.

One cycle = inference, utilities, controls and predictions, for a robot and N
objects (one target, the rest obstacles), with the intentions
``(move-to R1 T) (turn-to R1 T)``.  Side by side, in the same run:

- the scalar backend on a list of entities, against a hand-written Python
  function computing the same numbers for the same percepts;
- the columnar backend on a frame (the percepts as columns), against a
  hand-written numpy function computing the same numbers from the same arrays;
- the default interpreter (which picks a backend by the size of the scene);
- loading and compiling the knowledge.

Every pair is checked to give the same numbers before it is timed.  A cycle's result makes some
of its public values only when they are read (the belief state, the utilities, the ledger, and on
the columnar backend the changes as a dict); a scalar cycle timed against the hand-written Python
function reads what that function returns (the belief state that holds the veracities, the
utilities per instance, the controls, the changes, the next percepts), so that what is timed is
made on both sides.  A columnar cycle timed against the hand-written numpy function, which returns
arrays, reads the controls and the next percepts (a frame, whose columns are those arrays); the
crossover between the backends reads the same of both.

    python bench/cycle.py [--quick] [--sizes 4 100 ...]
"""

from __future__ import annotations

import argparse
import gc
import math
import random
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from pug_agent import cycle as pug_cycle  # noqa: E402
from pug_agent.compiler import codegen, pyscene  # noqa: E402
from pug_agent.cycle import Interpreter  # noqa: E402
from pug_agent.frame import Frame  # noqa: E402
from pug_agent.knowledge import load, loads  # noqa: E402
from pug_agent.memory import Entity  # noqa: E402
from pug_agent.results import CycleResult  # noqa: E402
from pug_agent.skills import Intention, IntentionResult  # noqa: E402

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


def edge_scene() -> list[Entity]:
    """A scene where every branch of the knowledge counts: the target beyond the move-rate limit, one
    obstacle overlapping the robot, one a near miss (a gap under 0.1), one clear."""
    out = [Entity("robot", "R1", {"radius": 0.15, "move-rate": 0.0, "turn-rate": 0.0})]
    for i, (kind, d, a) in enumerate(
        (("target", 9.0, 60.0), ("obstacle", 0.5, 10.0), ("obstacle", 0.6, -30.0), ("obstacle", 3.0, 0.0))
    ):
        out.append(Entity("object", f"O{i}", {"type": kind, "distance": d, "angle": a, "radius": 0.4}))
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
            # the overlap motive and the near-miss one rate the same instance: their utilities add
            near = 0.0 if od < rr + orad else (-1.0 if od < rr + orad + 0.1 else 0.0)  # type: ignore[operator]
            utility[("approaching", o.id)] = (-20.0 if od < rr + orad else 0.0) + near  # type: ignore[operator]
        elif a["type"] == "target":
            utility[("robot-at", o.id)] = 10.0 if od < rr + orad + 0.25 else 0.0  # type: ignore[operator]
    t = next(o for o in objects if o.id == target)
    move = turn = 0.0
    if -90 < t.attrs["angle"] < 90:  # type: ignore[operator]
        move = 0.3 * (1.0 - veracity[("robot-at", target)])
    ta = t.attrs["angle"]
    sign = 1.0 if ta > 0 else (-1.0 if ta < 0 else 0.0)  # type: ignore[operator]
    turn = 5.0 * sign * (1.0 - veracity[("robot-facing", target)])
    move = 0.2 if move > 0.2 else (0.0 if move < 0.0 else move)  # the declared control limits
    turn = 6.0 if turn > 6.0 else (-6.0 if turn < -6.0 else turn)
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


def hand_written_result(percepts: list[Entity], intentions: Sequence[Intention]) -> tuple[object, ...]:
    """The same cycle written directly in Python for one robot, making what a cycle's result holds
    and :func:`touch` reads: each concept's instances with their veracity and head attributes, the
    utilities summed per instance, one result per intention (activation, applicability, controls),
    the control totals, the changes and the next percepts.  The percepts are not checked and
    nothing is matched: a floor for any backend that makes that result, not a rival to it."""
    robot, objects = percepts[0], percepts[1:]
    rid, rr = robot.id, robot.attrs["radius"]
    at: dict[object, tuple[float, dict[str, object]]] = {}
    facing: dict[object, tuple[float, dict[str, object]]] = {}
    approaching: dict[object, tuple[float, dict[str, object]]] = {}
    utility: dict[tuple[str, object], float] = {}
    by_id = {}
    for o in objects:
        a = o.attrs
        od, ang, orad = a["distance"], a["angle"], a["radius"]
        by_id[o.id] = o
        key = (rid, o.id)
        near = rr + orad  # type: ignore[operator]
        d = od - near  # type: ignore[operator]
        v = 0.0 if d > 10.0 else 1.0 - d / 10.0
        at[key] = (0.0 if v < 0.0 else (1.0 if v > 1.0 else v), {"distance": od})
        v = (1.0 - ang / -180.0) if ang < 0.0 else ((1.0 - ang / 180.0) if ang > 0.0 else 1.0)  # type: ignore[operator]
        facing[key] = (0.0 if v < 0.0 else (1.0 if v > 1.0 else v), {"angle": ang})
        if a["type"] == "obstacle":
            approaching[key] = (0.0 if d > 1.0 else (1.0 if d < 0.0 else 1.0 - d), {"distance": od})
            u = (-20.0 if od < near else 0.0) + (0.0 if od < near else (-1.0 if od < near + 0.1 else 0.0))  # type: ignore[operator]
            if u != 0.0:
                utility[("approaching", key)] = u
        elif a["type"] == "target" and od < near + 0.25:  # type: ignore[operator]
            utility[("robot-at", key)] = 10.0
    rkey = ("robot", rid)
    totals = {"move-rate": 0.0, "turn-rate": 0.0}
    results = []
    for it in intentions:
        r = IntentionResult(it, False, 0.0)
        o = by_id[it.args[1]]
        ang = o.attrs["angle"]
        if it.skill == "move-to":
            r.activation = m = 1.0 - at[(rid, o.id)][0]
            if -90.0 < ang < 90.0:  # type: ignore[operator]
                r.applicable = True
                r.controls[rkey] = {"move-rate": 0.3 * m}
                totals["move-rate"] += 0.3 * m
        else:
            r.activation = m = 1.0 - facing[(rid, o.id)][0]
            r.applicable = True
            x = 5.0 * (1.0 if ang > 0 else (-1.0 if ang < 0 else 0.0)) * m  # type: ignore[operator]
            r.controls[rkey] = {"turn-rate": x}
            totals["turn-rate"] += x
        results.append(r)
    move, turn = totals["move-rate"], totals["turn-rate"]
    totals["move-rate"] = move = 0.2 if move > 0.2 else (0.0 if move < 0.0 else move)  # the declared limits
    totals["turn-rate"] = turn = 6.0 if turn > 6.0 else (-6.0 if turn < -6.0 else turn)
    changes: dict[tuple[str, object], dict[str, float]] = {}
    nxt = [Entity("robot", rid, {**robot.attrs, **totals}, robot.veracity)]
    for o in objects:
        dd, da = _dd(o.attrs["distance"], o.attrs["angle"], move)  # type: ignore[arg-type]
        changes[("object", o.id)] = {"distance": dd, "angle": da - turn}
        attrs = o.attrs.copy()
        attrs["distance"] += dd  # type: ignore[operator]
        attrs["angle"] += da - turn  # type: ignore[operator]
        nxt.append(Entity("object", o.id, attrs, o.veracity))
    stores = {"robot-at": at, "robot-facing": facing, "approaching": approaching}
    return stores, utility, results, {rkey: totals}, changes, nxt


def check_result(interp: Interpreter, percepts: list[Entity], intentions: Sequence[Intention]) -> None:
    """The scalar backend's result holds what :func:`hand_written_result` makes."""
    r = interp.cycle(percepts, intentions)
    stores, utility, results, controls, changes, nxt = hand_written_result(percepts, intentions)
    got = r.state.stores
    assert got is not None and set(got) == set(stores)  # type: ignore[arg-type]
    for pred, store in stores.items():  # type: ignore[attr-defined]
        assert set(got[pred]) == set(store), pred
        for key, (v, attrs) in store.items():
            mine = got[pred][key]
            assert math.isclose(mine[0], v, abs_tol=1e-9) and mine[1] == attrs, (pred, key)
    util = r.utility_totals()[0]
    assert set(util) == set(utility) and all(math.isclose(util[k], u) for k, u in utility.items())  # type: ignore[attr-defined]
    for a, b in zip(r.intentions, results, strict=True):  # type: ignore[call-overload]
        assert (a.intention, a.applicable) == (b.intention, b.applicable)
        assert math.isclose(a.activation, b.activation)
        assert a.controls.keys() == b.controls.keys()
    assert r.controls.keys() == controls.keys()  # type: ignore[attr-defined]
    for key, values in r.controls.items():
        assert all(math.isclose(v, controls[key][k], abs_tol=1e-12) for k, v in values.items())  # type: ignore[index]
    assert r.changes.keys() == changes.keys()  # type: ignore[attr-defined]
    for key, ch in changes.items():  # type: ignore[attr-defined]
        assert all(math.isclose(r.changes[key][k], v, abs_tol=1e-9) for k, v in ch.items()), key
    same_entities(r.next_percepts, nxt)


def columns(percepts: list[Entity]) -> dict[str, object]:
    """The scene as the arrays a hand-written numpy cycle takes."""
    robot, objects = percepts[0], percepts[1:]
    return {
        "rr": float(robot.attrs["radius"]),  # type: ignore[arg-type]
        "distance": np.array([o.attrs["distance"] for o in objects], dtype=float),
        "angle": np.array([o.attrs["angle"] for o in objects], dtype=float),
        "radius": np.array([o.attrs["radius"] for o in objects], dtype=float),
        "obstacle": np.array([o.attrs["type"] == "obstacle" for o in objects]),
        "target": np.array([o.attrs["type"] == "target" for o in objects]),
        "ids": [o.id for o in objects],
    }


def hand_numpy(c: dict[str, object], target: int) -> dict[str, object]:
    """The same cycle written directly with numpy, for one robot and arrays of objects."""
    od, ang, orad = c["distance"], c["angle"], c["radius"]
    obstacle, tgt = c["obstacle"], c["target"]
    rr = c["rr"]
    d = od - (rr + orad)  # type: ignore[operator]
    at = np.clip(np.where(d > 10.0, 0.0, 1.0 - d / 10.0), 0.0, 1.0)
    facing = np.clip(
        np.where(ang < 0.0, 1.0 - ang / -180.0, np.where(ang > 0.0, 1.0 - ang / 180.0, 1.0)),
        0.0,
        1.0,  # type: ignore[operator]
    )
    approaching = np.where(
        obstacle, np.clip(np.where(d > 1.0, 0.0, np.where(d < 0.0, 1.0, 1.0 - d)), 0.0, 1.0), 0.0
    )
    overlap = od < rr + orad  # type: ignore[operator]
    near = ~overlap & (od < rr + orad + 0.1)  # type: ignore[operator]
    u_obstacle = np.where(obstacle & overlap, -20.0, 0.0) + np.where(obstacle & near, -1.0, 0.0)
    u_target = np.where(tgt & (od < rr + orad + 0.25), 10.0, 0.0)  # type: ignore[operator]
    ta = float(ang[target])  # type: ignore[index]
    move = 0.3 * (1.0 - float(at[target])) if -90 < ta < 90 else 0.0
    sign = 1.0 if ta > 0 else (-1.0 if ta < 0 else 0.0)
    turn = 5.0 * sign * (1.0 - float(facing[target]))
    move = min(max(move, 0.0), 0.2)  # the declared control limits
    turn = min(max(turn, -6.0), 6.0)
    rad = np.radians(ang)
    x = od * np.cos(rad) - move  # type: ignore[operator]
    y = od * np.sin(rad)  # type: ignore[operator]
    dd = np.hypot(x, y) - od  # type: ignore[operator]
    da = np.remainder(np.degrees(np.arctan2(y, x)) - ang + 180.0, 360.0) - 180.0  # type: ignore[operator]
    da = da + -turn
    return {
        "at": at, "facing": facing, "approaching": approaching, "u_obstacle": u_obstacle,
        "u_target": u_target, "controls": (move, turn), "dd": dd, "da": da,
        "distance": od + dd, "angle": ang + da,  # type: ignore[operator]
    }  # fmt: skip


def check_numpy(interp: Interpreter, frame: Frame, c: dict[str, object], target: str) -> None:
    r = interp.cycle(frame, [Intention("move-to", ("R1", target)), Intention("turn-to", ("R1", target))])
    ids = c["ids"]
    h = hand_numpy(c, ids.index(target))  # type: ignore[attr-defined]
    assert interp.unsupported == "", interp.unsupported
    for pred, key in (("robot-at", "at"), ("robot-facing", "facing")):
        got = np.array([r.state.veracity((pred, ("R1", i))) for i in ids])  # type: ignore[attr-defined]
        assert np.allclose(got, h[key], rtol=0, atol=1e-9), pred  # type: ignore[call-overload]
    got = np.array([r.state.veracity(("approaching", ("R1", i))) for i in ids])  # type: ignore[attr-defined]
    assert np.allclose(got, h["approaching"], rtol=0, atol=1e-9)  # type: ignore[call-overload]
    for pred, key in (("approaching", "u_obstacle"), ("robot-at", "u_target")):
        got = np.array([r.utility((pred, ("R1", i))) for i in ids])  # type: ignore[attr-defined]
        assert np.allclose(got, h[key], rtol=0, atol=1e-12), pred  # type: ignore[call-overload]
    c_ = r.controls[("robot", "R1")]
    assert math.isclose(c_["move-rate"], h["controls"][0], abs_tol=1e-12)  # type: ignore[index]
    assert math.isclose(c_["turn-rate"], h["controls"][1], abs_tol=1e-12)  # type: ignore[index]
    nxt = r.next_percepts.tables["object"]  # type: ignore[attr-defined]
    assert np.allclose(nxt.numbers["distance"], h["distance"], rtol=0, atol=1e-9)
    assert np.allclose(nxt.numbers["angle"], h["angle"], rtol=0, atol=1e-9)


def check_same(interp: Interpreter, percepts: list[Entity], target: str) -> None:
    r = interp.cycle(percepts, [Intention("move-to", ("R1", target)), Intention("turn-to", ("R1", target))])
    h = hand_written(percepts, target)
    assert len(r.utility_totals()[0]) == sum(1 for u in h["utility"].values() if u != 0.0)  # type: ignore[attr-defined]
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
    same_entities(r.next_percepts, h["next"])  # type: ignore[arg-type]


def same_entities(got: Sequence[Entity], want: Sequence[Entity]) -> None:
    """The same entities in the same order, their attributes equal (numbers to 1e-9)."""
    for a, b in zip(got, want, strict=True):
        assert a.key == b.key and a.attrs.keys() == b.attrs.keys(), a.key
        for k, v in b.attrs.items():
            same = a.attrs[k] == v if isinstance(v, str) else math.isclose(a.attrs[k], v, abs_tol=1e-9)  # type: ignore[arg-type]
            assert same, (a.key, k)


def touch(r: CycleResult) -> object:
    """What the hand-written cycles return, read from a result that makes some of it when read."""
    return r.state, r.utility_totals(), r.controls, r.changes, r.next_percepts


def touch_arrays(r: CycleResult) -> object:
    """What the hand-written numpy cycle returns (arrays), read from a result."""
    return r.controls, r.next_percepts


def best_times(fns: Sequence[Callable[[], object]], budget: float) -> list[float]:
    """Each function's fastest batch, the batches of all the functions taken in turn (so that a
    busy spell of the machine falls on all of them alike), each batch lasting ~2 ms, for about
    ``budget`` seconds per function.  The minimum is the figure least disturbed by other work.
    """
    calls, batch = [], 0.0
    for fn in fns:
        t0 = time.perf_counter()
        fn()
        one = max(time.perf_counter() - t0, 1e-7)
        calls.append(max(1, int(0.002 / one)))
        batch += calls[-1] * one
    best = [math.inf] * len(fns)
    gc.collect()
    gc.disable()  # a collection landing in one side's batch and not the other's is noise, not speed
    try:
        for _ in range(max(3, int(budget * len(fns) / batch))):
            for k, (fn, n) in enumerate(zip(fns, calls, strict=True)):
                t0 = time.perf_counter()
                for _ in range(n):
                    fn()
                best[k] = min(best[k], (time.perf_counter() - t0) / n)
    finally:
        gc.enable()
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter timings")
    ap.add_argument("--sizes", type=int, nargs="+", default=[4, 100, 1000, 10000], help="numbers of objects")
    args = ap.parse_args()
    budget = 0.3 if args.quick else 1.5
    t0 = time.perf_counter()
    kb = load(KB_FILES)
    t1 = time.perf_counter()
    scalar = Interpreter(kb, backend="scalar")
    t2 = time.perf_counter()
    columnar = Interpreter(kb, backend="columnar")
    auto = Interpreter(kb)
    for interp in (scalar, auto):  # a scene's function written once it is seen again (checked below)
        interp.scenes.after = 1
    print(f"load {1e3 * (t1 - t0):.1f} ms, compile {1e3 * (t2 - t1):.1f} ms (the scalar backend's code)")
    print("the scalar backend writes a scene's function once the scene is seen again (scenes.after = 1)")
    rows = []
    edge = edge_scene()
    check_same(scalar, edge, "O0")
    check_result(scalar, edge, [Intention("move-to", ("R1", "O0")), Intention("turn-to", ("R1", "O0"))])
    check_numpy(columnar, Frame.of(edge), columns(edge), "O0")
    for n in args.sizes:
        percepts = scene(n)
        target = "O0"
        intentions = [Intention("move-to", ("R1", target)), Intention("turn-to", ("R1", target))]
        check_same(scalar, percepts, target)
        check_result(scalar, percepts, intentions)
        check_result(scalar, percepts, intentions)  # (the scene seen again: its function's result)
        frame = Frame.of(percepts)
        c = columns(percepts)
        check_numpy(columnar, frame, c, target)
        t_sc, t_hand, t_res = best_times(
            [
                lambda p=percepts, i=intentions: touch(scalar.cycle(p, i, record=False)),
                lambda p=percepts, t=target: hand_written(p, t),
                lambda p=percepts, i=intentions: hand_written_result(p, i),
            ],
            budget,
        )
        t_gen, t_hand2 = best_times(  # (in a run of their own: each cycle's code evicts the other's)
            [
                lambda p=percepts, i=intentions: touch(scalar.backend.cycle(p, i, record=False)),
                lambda p=percepts, t=target: hand_written(p, t),
            ],
            budget / 2,
        )
        t_col, t_np = best_times(
            [
                lambda f=frame, i=intentions: touch_arrays(columnar.cycle(f, i, record=False)),
                lambda c=c: hand_numpy(c, 0),
            ],
            budget,
        )
        t_sent, t_cent, t_sfr, t_auto = best_times(
            [
                lambda p=percepts, i=intentions: touch_arrays(scalar.cycle(p, i, record=False)),
                lambda p=percepts, i=intentions: touch_arrays(columnar.cycle(p, i, record=False)),
                lambda f=frame, i=intentions: touch_arrays(scalar.cycle(f, i, record=False)),
                lambda p=percepts, i=intentions: touch_arrays(auto.cycle(p, i, record=False)),
            ],
            budget / 2,
        )
        rows.append((n, t_sc, t_hand, t_col, t_np, t_auto, t_sent, t_cent, t_sfr, t_res, (t_gen, t_hand2)))
    print("one full cycle of robot2d (infer, utilities, controls, predictions); same numbers checked equal")
    head = ("objects", "scalar", "hand Py", "ratio", "columnar", "hand np", "ratio", "auto")
    print(" ".join(f"{h:>9}" for h in head) + "   (microseconds; columnar on a frame, the rest on entities)")
    for n, ts, th, tc, tn, ta, _, _, _, _, _ in rows:
        print(
            f"{n:>9} {ts * 1e6:>9.1f} {th * 1e6:>9.1f} {ts / th:>9.2f} {tc * 1e6:>9.1f} {tn * 1e6:>9.1f} "
            f"{tc / tn:>9.2f} {ta * 1e6:>9.1f}"
        )
    print("where the columnar backend overtakes the scalar one (scalar time / columnar time; > 1: columnar)")
    print(f"{'objects':>9} {'entities':>9} {'frame':>9}   (controls and next percepts read, 'auto' too)")
    for n, _, _, tc, _, _, tse, tce, tsf, _, _ in rows:
        print(f"{n:>9} {tse / tce:>9.2f} {tsf / tc:>9.2f}")
    print(
        "the hand-written Python cycle that makes what the scalar result holds (its instances with their"
        " attributes, a result per intention, ...), timed beside the two above"
    )
    print(" ".join(f"{h:>9}" for h in ("objects", "hand res", "/hand Py", "scalar/")) + "   (microseconds)")
    for n, ts, th, _, _, _, _, _, _, tr, _ in rows:
        print(f"{n:>9} {tr * 1e6:>9.1f} {tr / th:>9.2f} {ts / tr:>9.2f}")
    print(
        f"the scalar backend's general cycle beside it: what a cycle costs on a scene of more than"
        f" {pyscene.MAX_PERCEPTS} percepts, or before its scene function is written"
    )
    print(" ".join(f"{h:>9}" for h in ("objects", "general", "/hand Py", "scene fn")) + "   (microseconds)")
    for n, _, _, _, _, _, _, _, _, _, (tg, th) in rows:
        fast = "yes" if n + 1 <= pyscene.MAX_PERCEPTS else "no"
        print(f"{n:>9} {tg * 1e6:>9.1f} {tg / th:>9.2f} {fast:>9}")
    written = []
    for n in (4, 16, 30):
        percepts = scene(n)
        intentions = [Intention("move-to", ("R1", "O0")), Intention("turn-to", ("R1", "O0"))]
        codegen._COMPILED.clear()  # (a source written before is compiled once: time a first one)
        t0 = time.perf_counter()
        pyscene.scene_function(scalar.columnar, scalar.backend, percepts, intentions)
        written.append(f"{n} objects {1e3 * (time.perf_counter() - t0):.1f} ms")
    print("writing a scene function (grounding, source, token check, compile): " + ", ".join(written))
    print(
        f"chosen: COLUMNAR_FROM = {pug_cycle.COLUMNAR_FROM} (entities), "
        f"COLUMNAR_FRAME_FROM = {pug_cycle.COLUMNAR_FRAME_FROM} (a frame)"
    )
    fixed_and_marginal(scalar, budget)


def fixed_and_marginal(scalar: Interpreter, budget: float) -> None:
    """A small scene's cycle as a cost per cycle plus a cost per object, of the scalar backend and
    of the hand-written function, from scenes of 1 and of 16 objects timed side by side."""
    fns: list[Callable[[], object]] = []
    for n in (1, 16):
        percepts = scene(n)
        intentions = [Intention("move-to", ("R1", "O0")), Intention("turn-to", ("R1", "O0"))]
        fns.append(lambda p=percepts, i=intentions: touch(scalar.cycle(p, i, record=False)))
        fns.append(lambda p=percepts: hand_written(p, "O0"))
    # the floor: a cycle of the same 4 objects with no rules (only the controls declared) and no
    # intentions, what the hand-written function returns read: checking the percepts, the working
    # memory, the control totals, the next percepts, the result and its belief state
    bare = Interpreter(loads("(controls (robot ^move-rate ^turn-rate))"), backend="scalar")
    bare.scenes.after = scalar.scenes.after
    four = scene(4)
    fns.append(lambda: touch(bare.cycle(four, [], record=False)))
    fns.append(lambda: hand_written(four, "O0"))
    s1, h1, s16, h16, floor, h4 = best_times(fns, budget)
    ms, mh = (s16 - s1) / 15, (h16 - h1) / 15
    print("a small scene's cycle: a cost per cycle and one per object (from 1 and 16 objects)")
    print(f"{'':>9} {'scalar':>9} {'hand Py':>9} {'ratio':>9}   (microseconds)")
    print(f"{'per cycle':>9} {(s1 - ms) * 1e6:>9.1f} {(h1 - mh) * 1e6:>9.1f} {(s1 - ms) / (h1 - mh):>9.2f}")
    print(f"{'object':>9} {ms * 1e6:>9.2f} {mh * 1e6:>9.2f} {ms / mh:>9.2f}")
    print(
        f"a cycle with no rules and no intentions, 4 objects: {floor * 1e6:.1f} us, "
        f"{floor / h4:.2f} times the hand-written function's whole cycle ({h4 * 1e6:.1f} us)"
    )


if __name__ == "__main__":
    main()
