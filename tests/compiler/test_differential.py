"""Every backend agrees with the reference on random knowledge and random scenes.

400 random knowledge bases x 5 random scenes (two chained cycles each, with intentions): 2,000
generated cases per backend.  bench/differential.py runs many more.
"""

from __future__ import annotations

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pug_agent.compiler.reference import Reference
from pug_agent.compiler.scalar import ScalarBackend
from pug_agent.knowledge import loads
from pug_agent.motives import Ledger

from .compare import assert_same
from .strategies import World, intentions, scene, worlds

SCENES_PER_WORLD = 5
CHECKED = {"cases": 0}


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
        for _ in range(2):
            a = ref.cycle(pa, plan, la)
            b = scalar.cycle(pb, plan, lb, threshold)
            assert_same(a, b)
            pa, pb, la, lb = a.next_percepts, b.next_percepts, a.ledger, b.ledger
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
