"""A scene seen again runs as its own generated function (pug_agent.compiler.pyscene), and gives
what the scalar backend's general cycle gives: on random knowledge and random scenes, on the
next percepts of a cycle (the same scene, new numbers), and on other scenes, which it refuses."""

from __future__ import annotations

import collections
import random
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pug_agent.compiler import pyscene
from pug_agent.compiler.codegen import check_tokens
from pug_agent.compiler.columnar import ColumnarBackend
from pug_agent.compiler.ground import Unsupported
from pug_agent.compiler.pyrollout import ERRORS
from pug_agent.compiler.pyscene import scene_function, shape
from pug_agent.compiler.scalar import ScalarBackend
from pug_agent.cycle import Interpreter
from pug_agent.errors import PugError
from pug_agent.knowledge import load, loads, read_percepts
from pug_agent.memory import Entity, check_percepts
from pug_agent.motives import Ledger
from pug_agent.runtime.cascade import compile_levels
from pug_agent.skills import Intention

from .compare import assert_same
from .strategies import World, intentions, scene, worlds

SCENES: collections.Counter[str] = collections.Counter()


def _renumbered(percepts: list[Entity], rnd: random.Random) -> list[Entity]:
    """The same scene with other numbers."""
    return [
        Entity(
            e.type,
            e.id,
            {
                k: v if isinstance(v, str) else v * rnd.choice([0.5, 1.0, 2.0, -1.0]) + rnd.random()
                for k, v in e.attrs.items()
            },
            e.veracity,
        )
        for e in percepts
    ]


def compare_scenes(world: World, data: st.DataObject, threshold: float) -> collections.Counter[str]:
    """Scene functions of random scenes against the general cycle: on the scene, its next
    percepts and the scene with other numbers, then on the other scenes, which they refuse."""
    counts: collections.Counter[str] = collections.Counter()
    kb = loads(world.text)
    scalar = ScalarBackend(kb.program())
    columnar = ColumnarBackend(kb.program())
    rnd = data.draw(st.randoms(use_true_random=False))
    others: list[tuple[list[Entity], list[Intention]]] = []
    fns = []
    for _ in range(5):
        percepts = check_percepts(scene(rnd))
        plan = intentions(rnd, world)
        others.append((percepts, plan))
        try:
            scalar.cycle(percepts, plan, None, threshold, record=False)
        except PugError:  # a cycle the general way refuses (an intention of the wrong arity)
            continue
        try:
            text, fn = scene_function(columnar, scalar, percepts, plan)
        except Unsupported as exc:
            counts[f"not written: {str(exc).split(':')[-1].strip()}"] += 1
            continue
        check_tokens(text)
        counts["written"] += 1
        fns.append(fn)
        ledger = Ledger()
        cur = percepts
        for step in range(3):  # the scene, its next percepts, and the scene with other numbers
            want = scalar.cycle(cur, plan, ledger, threshold, record=False)
            p = check_percepts(cur)
            try:
                out = fn(p, plan, threshold, ledger.paid)
            except ERRORS:
                counts["raised: the general way"] += 1
                break
            if out is None:  # the next percepts gained an attribute (a control): another scene
                assert shape(p, plan) != shape(percepts, plan), "a scene function refused its own scene"
                break
            got = scalar.result(p, threshold, ledger, out)
            assert_same(want, got)
            assert got.utility_totals() == want.utility_totals()
            counts["cycles agreed"] += 1
            counts["cycles agreed on other numbers"] += step > 0
            ledger = want.ledger
            cur = want.next_percepts if step == 0 else _renumbered(percepts, rnd)
    for fn in fns:  # another scene: refused, unless it is the same scene
        for percepts, plan in others:
            try:
                out = fn(percepts, plan, threshold, None)
            except ERRORS:
                continue
            if out is None:
                counts["other scenes refused"] += 1
                continue
            want = scalar.cycle(percepts, plan, None, threshold, record=False)
            assert_same(want, scalar.result(percepts, threshold, None, out))
    return counts


@settings(
    max_examples=1300,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(world=worlds(), data=st.data(), threshold=st.sampled_from([0.5, 0.3, 0.8]))
def test_a_scene_function_gives_what_the_general_cycle_gives(
    world: World, data: st.DataObject, threshold: float
) -> None:
    SCENES.update(compare_scenes(world, data, threshold))
    SCENES["worlds"] += 1


def test_the_scene_comparison_covered_enough_cases() -> None:
    # (runs after the test above, in file order)
    if SCENES["worlds"]:
        assert SCENES["cycles agreed"] >= 2000, SCENES
        assert SCENES["cycles agreed on other numbers"] >= 800, SCENES  # not those it was written from
        assert SCENES["other scenes refused"] >= 200, SCENES


ROBOT = ["knowledge/robot2d/concepts.lisp", "knowledge/robot2d/motives.lisp",
         "knowledge/robot2d/skills.lisp", "knowledge/robot2d/processes.lisp"]  # fmt: skip


def _robot_scene(distance: float, objects: int = 3) -> list[Entity]:
    out = [Entity("robot", "R1", {"radius": 0.5, "move-rate": 0.0, "turn-rate": 0.0})]
    for n in range(objects):
        kind = "target" if n == 0 else "obstacle"
        out.append(
            Entity(
                "object",
                f"O{n}",
                {"type": kind, "distance": distance + n, "angle": 10.0 * n - 5.0, "radius": 0.3},
            )
        )
    return out


def test_the_interpreter_writes_a_scene_seen_again_and_runs_it_while_it_lasts() -> None:
    kb = load(ROBOT)
    it = Interpreter(kb, backend="scalar")
    it.scenes.after = 1  # written once seen again
    general = ScalarBackend(kb.program())
    plan = [Intention("move-to", ("R1", "O0")), Intention("turn-to", ("R1", "O0"))]
    percepts = _robot_scene(4.0)
    assert_same(general.cycle(percepts, plan, record=False), it.cycle(percepts, plan, record=False))
    assert it.scenes.fast == 0  # seen once: the general way
    r = it.cycle(percepts, plan, record=False)
    assert it.scenes.fast == 1  # seen again: written, and run
    for _ in range(5):  # the next percepts: the same scene
        want = general.cycle(r.next_percepts, plan, record=False)
        r = it.cycle(r.next_percepts, plan, record=False)
        assert_same(want, r)
        # the same sums in the same order: the same numbers to the bit
        assert r.controls == want.controls and r.changes == want.changes
        assert [(e.key, e.attrs) for e in r.next_percepts] == [(e.key, e.attrs) for e in want.next_percepts]
        assert r.state.stores == want.state.stores and r.utility_totals() == want.utility_totals()
    assert it.scenes.fast == 6
    other = _robot_scene(4.0, objects=4)  # another scene: the general way, the same result
    assert_same(general.cycle(other, plan, record=False), it.cycle(other, plan, record=False))
    assert it.scenes.fast == 6
    assert_same(general.cycle(percepts, [plan[1]], record=False), it.cycle(percepts, [plan[1]], record=False))
    assert it.scenes.fast == 6  # other intentions: another scene too
    r = it.cycle(percepts, plan, record=True)  # predictions asked for: the general way
    assert it.scenes.fast == 6 and r.predictions


def test_a_scene_function_that_raises_leaves_the_cycle_to_the_general_way() -> None:
    kb = loads(
        """
        (concepts
          ((far ^id (?r ?o)) :elements ((robot ^id ?r) (object ^id ?o ^distance ?d))
           :veracity (/ 1.0 (- ?d 3.0))))
        (processes
          ((drift ?o) :elements ((object ^id ?o ^distance ?d))
           :changes ((object ^id ?o ^distance (* ?d 1e300)))))
        """
    )
    it = Interpreter(kb, backend="scalar")
    it.scenes.after = 1
    general = ScalarBackend(kb.program())
    ok = [Entity("robot", "R1", {}), Entity("object", "O1", {"distance": 5.0})]
    for _ in range(2):
        it.cycle(ok, (), record=False)
    assert it.scenes.fast == 1
    for bad in (3.0, 1e10):  # a division by 0; a change that overflows
        percepts = [Entity("robot", "R1", {}), Entity("object", "O1", {"distance": bad})]
        want = general.cycle(percepts, (), record=False)
        got = it.cycle(percepts, (), record=False)
        assert want.diagnostics and [d.message for d in got.diagnostics] == [
            d.message for d in want.diagnostics
        ]
        assert_same(want, got)
    assert it.scenes.fell_back == 2 and it.scenes.fast == 1


def test_a_scene_function_sums_utilities_with_the_achievements_already_paid() -> None:
    kb = load(ROBOT)
    it = Interpreter(kb, backend="scalar")
    it.scenes.after = 1
    general = ScalarBackend(kb.program())
    plan = [Intention("move-to", ("R1", "O0"))]
    near = _robot_scene(0.1)  # the robot at its target: the achievement pays
    ledger = Ledger()
    for _ in range(3):
        want = general.cycle(near, plan, ledger, record=False)
        got = it.cycle(near, plan, ledger, record=False)
        assert_same(want, got)
        assert got.utility_totals() == want.utility_totals()
        ledger = want.ledger
    assert it.scenes.fast == 2 and ledger.paid  # the last cycles ran on a ledger that had paid


def test_a_scene_not_written_is_looked_up_again_only_after_a_run_of_general_cycles(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    kb = loads(
        """
        (processes
          ((spin ?o) :elements ((object ^id ?o ^distance ?d))
           :changes ((object ^id ?o ^speed 1.0))))
        """
    )
    it = Interpreter(kb, backend="scalar")
    it.scenes.after = 1
    general = ScalarBackend(kb.program())
    percepts = [Entity("object", "O1", {"distance": 5.0})]  # no ^speed: a scene it does not write
    for _ in range(2):
        assert_same(general.cycle(percepts, (), record=False), it.cycle(percepts, (), record=False))
    assert it.scenes.written == 0 and len(it.scenes.why) == 1
    assert "a change to an attribute an entity lacks" in next(iter(it.scenes.why.values()))
    looked = []
    shape = pyscene.shape
    monkeypatch.setattr(pyscene, "shape", lambda p, i: looked.append(1) or shape(p, i))
    cycles = 2 * pyscene.LOOK_EVERY
    for _ in range(cycles):
        assert_same(general.cycle(percepts, (), record=False), it.cycle(percepts, (), record=False))
    assert len(looked) == cycles // pyscene.LOOK_EVERY == 2
    assert it.scenes.fast == 0 and it.scenes.written == 0


def test_scenes_that_change_all_the_time_stop_being_written() -> None:
    kb = load(ROBOT)
    it = Interpreter(kb, backend="scalar")
    it.scenes.after = 1
    for n in range(40):  # each scene twice (written), then never again
        percepts = _robot_scene(4.0)
        percepts[1] = Entity("object", f"O{n + 10}", percepts[1].attrs)
        for _ in range(2):
            it.cycle(percepts, [Intention("move-to", ("R1", f"O{n + 10}"))], record=False)
    assert it.scenes.written == pyscene.WRITTEN_FREELY  # then they had not paid for themselves


def test_a_cycle_writes_a_scene_function_once_the_scene_has_been_seen_a_thousand_times(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    kb = load(ROBOT)
    it = Interpreter(kb, backend="scalar")
    plan = [Intention("move-to", ("R1", "O0"))]
    percepts = _robot_scene(4.0)
    looked = []
    shape = pyscene.shape
    monkeypatch.setattr(pyscene, "shape", lambda p, i: looked.append(1) or shape(p, i))
    for _ in range(pyscene.WRITE_AFTER):  # as long as writing it would take: the general way
        it.cycle(percepts, plan, record=False)
    assert it.scenes.written == 0
    assert len(looked) == -(-pyscene.WRITE_AFTER // pyscene.LOOK_EVERY)  # looked at one cycle in 32
    cycles = pyscene.WRITE_AFTER
    while not it.scenes.written and cycles < pyscene.WRITE_AFTER + pyscene.LOOK_EVERY:
        it.cycle(percepts, plan, record=False)
        cycles += 1
    assert it.scenes.written == 1 and it.scenes.fast == 1
    assert cycles % pyscene.LOOK_EVERY == 1  # on a cycle it looked at


def test_the_live_levels_write_no_scene_functions() -> None:
    for interp in compile_levels(load(ROBOT), 0.5):
        for _ in range(3):
            interp.cycle(_robot_scene(4.0), [Intention("move-to", ("R1", "O0"))], record=False)
        interp.scenes.after = 1
        interp.cycle(_robot_scene(4.0), [Intention("move-to", ("R1", "O0"))], record=False)
        assert interp.scenes.written == 0 and interp.scenes.fast == 0


def test_the_intentions_of_pid_skills_always_go_the_general_way_without_a_key_each_cycle() -> None:
    kb = load(["knowledge/heating/heating.lisp"])
    percepts = read_percepts(Path("knowledge/heating/scenes/cold-room.percepts.lisp"))
    heater = next(e for e in percepts if e.type == "heater")
    general = ScalarBackend(kb.program())
    for skill in ("heat", "heat-pi"):
        it = Interpreter(kb, backend="scalar")
        it.scenes.after = 1
        plan = [Intention(skill, (str(heater.id), str(heater.attrs["room"])))]
        want = general.cycle(percepts, plan, record=False)
        r = it.cycle(percepts, plan, record=False)
        assert_same(want, r)
        for _ in range(2):
            want = general.cycle(want.next_percepts, plan, record=False, memory=want.memory)
            r = it.cycle(r.next_percepts, plan, record=False, memory=r.memory)
            assert_same(want, r)
        if skill == "heat":  # a plain skill: written once seen again
            assert it.scenes.fast == 2
        else:  # a PID skill: never looked up
            assert it.scenes.fast == 0 and not it.scenes.seen and not it.scenes.why


def test_knowledge_that_draws_always_goes_the_general_way() -> None:
    kb = loads(
        """
        (processes
          ((drift ?o) :elements ((object ^id ?o ^distance ?d))
           :changes ((object ^id ?o ^distance (uniform 0.0 1.0)))))
        """
    )
    it = Interpreter(kb, backend="scalar")
    percepts = [Entity("object", "O1", {"distance": 5.0})]
    it.scenes.after = 1
    for _ in range(3):
        it.cycle(percepts, (), record=False)
    assert it.scenes.fast == 0 and not it.scenes.enabled
