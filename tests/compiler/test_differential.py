"""Every backend agrees with the reference on random knowledge and random scenes.

Random knowledge bases x 5 random scenes (two chained cycles each, with intentions): at least
2,000 generated cases per backend, and batched rollouts against one plan after another.
bench/differential.py runs many more.

The columnar backend is compared on knowledge it runs (no recursion, no name where a number is
needed, no test before the last element, attributes holding numbers or names, not both) and
without exp, log, *dd and *da, which numpy computes differently from Python in the last bit:
there a comparison landing exactly on such a value could go either way.  The robot's knowledge,
which uses *dd and *da, is compared on random scenes in tests/planning/test_batch.py.
"""

from __future__ import annotations

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pug_agent.compiler.columnar import ColumnarBackend
from pug_agent.compiler.ground import Unsupported
from pug_agent.compiler.reference import Reference
from pug_agent.compiler.scalar import ScalarBackend
from pug_agent.knowledge import loads
from pug_agent.motives import Ledger
from pug_agent.pid import Track
from pug_agent.results import CycleResult

from .compare import assert_same
from .strategies import World, intentions, scene, worlds

SCENES_PER_WORLD = 5
CHECKED = {"cases": 0, "limited": 0, "remembered": 0}


def limited(result: CycleResult) -> bool:
    """Whether a declared limit changed a sum of this cycle's controls (the intentions' own
    controls are their unlimited contributions)."""
    sums: dict[object, float] = {}
    for r in result.intentions:
        for ent, values in r.controls.items():
            for name, v in values.items():
                sums[(ent, name)] = sums.get((ent, name), 0.0) + v
    return any(
        not math.isclose(sums.get((ent, name), 0.0), v, rel_tol=1e-9, abs_tol=1e-9)
        for ent, values in result.controls.items()
        for name, v in values.items()
        if not math.isnan(v)
    )


def cycles(world: World) -> int:
    """Cycles run one after another on a scene: three when PID skills carry a memory through them."""
    return 3 if "$mismatch-" in world.text else 2


def run_world(world: World, data: st.DataObject, threshold: float) -> int:
    kb = loads(world.text)  # well typed by construction: a load error is a bug here or in pug
    ref = Reference(kb.program(), threshold)
    scalar = ScalarBackend(kb.program())
    rnd = data.draw(st.randoms(use_true_random=False))
    for _ in range(SCENES_PER_WORLD):
        percepts = scene(rnd)
        plan = intentions(rnd, world)
        la = lb = Ledger()
        pa = pb = percepts
        ma = mb = None
        for _ in range(cycles(world)):
            a = ref.cycle(pa, plan, la, memory=ma)
            b = scalar.cycle(pb, plan, lb, threshold, memory=mb)
            assert_same(a, b)
            CHECKED["limited"] += limited(a)
            CHECKED["remembered"] += bool(ma)
            pa, pb, la, lb, ma, mb = a.next_percepts, b.next_percepts, a.ledger, b.ledger, a.memory, b.memory
    return SCENES_PER_WORLD


@settings(
    max_examples=400,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(world=worlds(), data=st.data(), threshold=st.sampled_from([0.5, 0.3, 0.8]))
def test_the_scalar_backend_agrees_with_the_reference(
    world: World, data: st.DataObject, threshold: float
) -> None:
    CHECKED["cases"] += run_world(world, data, threshold)


def test_the_scalar_comparison_covered_limited_controls() -> None:
    # (runs after the test above, in file order): declared limits bound a sum in enough cases
    if CHECKED["cases"]:
        assert CHECKED["limited"] >= 100, CHECKED
        assert CHECKED["remembered"] >= 100, CHECKED  # cycles of PID intentions with a memory


COLUMNAR = {"cases": 0, "worlds": 0, "limited": 0, "remembered": 0}


@settings(
    max_examples=600,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(world=worlds(exact=True, names=False), data=st.data(), threshold=st.sampled_from([0.5, 0.3, 0.8]))
def test_the_columnar_backend_agrees_with_the_reference(
    world: World, data: st.DataObject, threshold: float
) -> None:
    kb = loads(world.text)
    ref = Reference(kb.program(), threshold)
    col = ColumnarBackend(kb.program())
    rnd = data.draw(st.randoms(use_true_random=False))
    COLUMNAR["worlds"] += 1
    for _ in range(SCENES_PER_WORLD):
        percepts = scene(rnd, names=False)
        plan = intentions(rnd, world)
        la = lb = Ledger()
        pa = pb = percepts
        ma = mb = None
        for _ in range(cycles(world)):
            a = ref.cycle(pa, plan, la, memory=ma)
            try:
                b = col.cycle(pb, plan, lb, threshold, memory=mb)
            except Unsupported:
                return
            assert_same(a, b)
            COLUMNAR["cases"] += 1
            COLUMNAR["limited"] += limited(a)
            COLUMNAR["remembered"] += bool(ma)
            pa, pb, la, lb, ma, mb = a.next_percepts, b.next_percepts, a.ledger, b.ledger, a.memory, b.memory


def test_the_columnar_comparison_covered_enough_cases() -> None:
    # (runs after the test above, in file order)
    if COLUMNAR["worlds"]:
        assert COLUMNAR["cases"] >= 2000, COLUMNAR
        assert COLUMNAR["limited"] >= 100, COLUMNAR
        assert COLUMNAR["remembered"] >= 100, COLUMNAR


def test_a_backend_that_computes_one_operation_differently_is_caught() -> None:
    # the guard can fail: generated code with (<= a b) written for (< a b) disagrees somewhere
    import random

    from pug_agent.compiler.builtins import BUILTINS

    text = """
    (concepts ((c0 ^id ?a) :elements ((a ^id ?a ^x ?x ^y ?y)) :veracity (cond ((< ?x ?y) 1.0) (t 0.25))))
    """
    kb = loads(text)
    lt = BUILTINS["<"]
    right = lt.code
    object.__setattr__(lt, "code", BUILTINS["<="].code)  # a frozen table entry, changed for this test
    try:
        wrong = ScalarBackend(kb.program())
    finally:
        object.__setattr__(lt, "code", right)
    ref = Reference(kb.program())
    caught = 0
    for seed in range(50):
        percepts = scene(random.Random(seed))
        try:
            assert_same(ref.cycle(percepts, []), wrong.cycle(percepts, []))
        except AssertionError:
            caught += 1
    assert caught > 0


ROLLOUTS = {
    "batched": 0, "scattered": 0, "worlds": 0, "generated": 0, "careful": 0, "limited": 0, "remembered": 0
}  # fmt: skip


@settings(
    max_examples=250,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(world=worlds(exact=True, names=False), data=st.data(), threshold=st.sampled_from([0.5, 0.3]))
def test_batched_rollouts_agree_with_one_plan_after_another(
    world: World, data: st.DataObject, threshold: float
) -> None:
    ROLLOUTS["worlds"] += 1
    ROLLOUTS["batched"] += compare_rollouts(world, data, threshold, min_batch=1)


@settings(
    max_examples=60,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(world=worlds(exact=True, names=False), data=st.data(), threshold=st.sampled_from([0.5, 0.3]))
def test_batched_rollouts_agree_when_the_generated_step_sums_by_one_scatter(
    world: World, data: st.DataObject, threshold: float
) -> None:
    # the generated step adds runs of controls and changes column block by column block; past
    # npstep.MAX_RUNS runs it sums them all by one scatter instead, as here for every grounding
    from pug_agent.compiler import npstep

    kept = npstep.MAX_RUNS
    npstep.MAX_RUNS = 0
    try:
        ROLLOUTS["scattered"] += compare_rollouts(world, data, threshold, min_batch=1)
    finally:
        npstep.MAX_RUNS = kept


@settings(
    max_examples=250,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(world=worlds(exact=True, names=False), data=st.data(), threshold=st.sampled_from([0.5, 0.3]))
def test_generated_scalar_rollouts_agree_with_one_plan_after_another(
    world: World, data: st.DataObject, threshold: float
) -> None:
    # every call too small to batch: each plan one generated rollout (pyrollout), the columnar
    # backend where its code raises
    ROLLOUTS["generated"] += compare_rollouts(world, data, threshold, min_batch=10**9)


def compare_rollouts(world: World, data: st.DataObject, threshold: float, min_batch: int) -> int:
    from pug_agent.cycle import Interpreter
    from pug_agent.planning.rollout import BatchEvaluator, Budget, InterpreterEvaluator

    interp = Interpreter(loads(world.text), threshold)
    rnd = data.draw(st.randoms(use_true_random=False))
    compared = 0
    for _ in range(2):
        percepts = scene(rnd, names=False)
        pool = intentions(rnd, world) or intentions(rnd, world)
        plans = [tuple(i for i in pool if rnd.random() < 0.6) for _ in range(rnd.randint(1, 4))]
        dt = rnd.choice((1.0, 1.0, 0.5))
        # PID intentions start now and then from a memory, as a planner's rollouts from the live one
        memory = {
            i: Track(rnd.choice((0.0, 0.25, 3.0)), rnd.choice((0.0, 0.5, 1.0)))
            for i in pool
            if interp.program.skills[i.skill].remembers and rnd.random() < 0.5
        }
        batch = BatchEvaluator(interp, min_batch=min_batch)
        got = batch.rollouts(percepts, Ledger(), plans, 6, None, Budget(60, 10**6), dt, memory=memory)
        one = InterpreterEvaluator(interp)
        want = one.rollouts(percepts, Ledger(), plans, 6, None, Budget(60, 10**6), dt, memory=memory)
        compared += len(plans) if not batch.fallbacks else 0
        ROLLOUTS["careful"] += batch.careful
        if not batch.fallbacks:  # plans whose rollout meets a limit
            ROLLOUTS["limited"] += sum(any(map(limited, interp.simulate(percepts, p, 6))) for p in plans)
        for x, y in zip(want, got, strict=True):
            assert x.plan == y.plan and x.steps == y.steps and x.stopped == y.stopped, (x, y)
            assert math.isclose(x.utility, y.utility, rel_tol=1e-9, abs_tol=1e-9), (x.utility, y.utility)
            assert x.negative.keys() == y.negative.keys()
            for k in x.negative:
                assert x.negative[k][0] == y.negative[k][0]
                assert math.isclose(x.negative[k][1], y.negative[k][1], rel_tol=1e-9, abs_tol=1e-9)
            assert x.pending == y.pending and x.applicable == y.applicable, (x, y)
            assert x.final_ledger.paid == y.final_ledger.paid
            assert x.final_memory.keys() == y.final_memory.keys(), (x.final_memory, y.final_memory)
            for k, t in x.final_memory.items():  # PID intentions' memory, carried through the steps
                u = y.final_memory[k]
                for a, b in ((t.integral, u.integral), (t.mismatch, u.mismatch), (t.rate, u.rate)):
                    assert math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9), (k, t, u)
                ROLLOUTS["remembered"] += x.steps > 1 or k in memory  # a memory carried, into or on
            for e, f in zip(x.final_percepts, y.final_percepts, strict=True):
                assert e.key == f.key and e.attrs.keys() == f.attrs.keys(), (e, f)
                for k, v in e.attrs.items():
                    assert v == f.attrs[k] or math.isclose(v, f.attrs[k], rel_tol=1e-9, abs_tol=1e-9), (e, f)
    return compared


def test_the_rollout_comparison_covered_enough_plans() -> None:
    if ROLLOUTS["worlds"]:
        assert ROLLOUTS["batched"] >= 300, ROLLOUTS
        assert ROLLOUTS["limited"] >= 20, ROLLOUTS
        assert ROLLOUTS["remembered"] >= 20, ROLLOUTS  # PID intentions' memory over several steps
    if ROLLOUTS["scattered"]:
        assert ROLLOUTS["scattered"] >= 60, ROLLOUTS
    if ROLLOUTS["generated"]:
        assert ROLLOUTS["generated"] >= 300, ROLLOUTS
        assert ROLLOUTS["careful"] > 0, ROLLOUTS  # generated code that raised, handed on
