"""The columnar backend: chosen for large scenes, leaving to the scalar one what it does not run."""

from __future__ import annotations

import pytest

from pug_agent import cycle
from pug_agent.compiler.columnar import ColumnarBackend
from pug_agent.compiler.ground import Unsupported
from pug_agent.compiler.reference import Reference
from pug_agent.cycle import Interpreter
from pug_agent.frame import Frame
from pug_agent.knowledge import load, loads, parse_percepts, read_percepts
from pug_agent.skills import parse_intentions

from ..conftest import FIXTURES, ROBOT2D, TABLE1
from .compare import assert_same

PLAN = "(move-to R1 O3) (turn-to R1 O3) (avoid-on-left R1 O1) (avoid-on-right R1 O2)"


def test_large_scenes_run_on_the_columnar_backend(robot_kb, monkeypatch: pytest.MonkeyPatch) -> None:  # type: ignore[no-untyped-def]
    percepts = read_percepts(TABLE1)
    monkeypatch.setattr(cycle, "COLUMNAR_FROM", len(percepts))
    interp = Interpreter(robot_kb)
    big = interp.cycle(percepts, parse_intentions(PLAN))
    assert big.state.origin is interp.columnar
    assert isinstance(big.next_percepts, Frame)
    small = interp.cycle(percepts[:-1], parse_intentions(PLAN))
    assert small.state.origin is interp.backend
    scalar = Interpreter(robot_kb, backend="scalar").cycle(percepts, parse_intentions(PLAN))
    assert scalar.state.origin is interp.backend
    assert_same(scalar, big)


def test_a_frame_of_percepts_goes_columnar_sooner(robot_kb, monkeypatch: pytest.MonkeyPatch) -> None:  # type: ignore[no-untyped-def]
    percepts = read_percepts(TABLE1)
    monkeypatch.setattr(cycle, "COLUMNAR_FROM", len(percepts) + 1)
    monkeypatch.setattr(cycle, "COLUMNAR_FRAME_FROM", len(percepts))
    interp = Interpreter(robot_kb)
    assert interp.cycle(percepts, parse_intentions(PLAN)).state.origin is interp.backend
    framed = interp.cycle(Frame.of(percepts), parse_intentions(PLAN))
    assert framed.state.origin is interp.columnar
    assert interp.cycle(Frame.of(percepts[:-1]), parse_intentions(PLAN)).state.origin is interp.backend


def test_a_frame_of_the_next_percepts_goes_on_cycling(robot_kb) -> None:  # type: ignore[no-untyped-def]
    col = Interpreter(robot_kb, backend="columnar")
    sca = Interpreter(robot_kb, backend="scalar")
    a = b = read_percepts(TABLE1)
    intentions = parse_intentions(PLAN)
    for _ in range(30):
        x, y = sca.cycle(a, intentions), col.cycle(b, intentions)
        assert_same(x, y)
        assert col.unsupported == ""
        a, b = x.next_percepts, y.next_percepts


def test_what_the_columnar_backend_does_not_run_goes_to_the_scalar_one() -> None:
    kb = load(FIXTURES / "knowledge" / "recursive.lisp")
    links = parse_percepts(
        "(link ^id L1 ^from a ^to b ^quality 0.9) (link ^id L2 ^from b ^to c ^quality 0.8)"
    )
    interp = Interpreter(kb, backend="columnar")
    r = interp.cycle(links)
    assert interp.columnar.unsupported == "recursive concepts"
    assert r.state.origin is interp.backend and r.state.veracity(("reach", ("a", "c"))) == pytest.approx(0.72)


@pytest.mark.parametrize(
    ("knowledge", "percepts", "reason"),
    [
        ("(concepts ((c ^id ?x) :elements ((t ^id ?x ^v ?v)) :veracity (+ ?v 1)))",
         "(t ^id A ^v p)", "holds names where a number is needed"),
        ("(concepts ((c ^id ?x) :elements ((t ^id ?x ^v ?v)) :veracity 1.0))",
         "(t ^id A ^v p) (t ^id B ^v 1.0)", "holds numbers and names"),
        ("(concepts ((t ^id ?x) :elements ((t ^id ?x)) :veracity 1.0))", "(t ^id A)", "recursive"),
        ("(concepts ((c ^id ?x) :elements ((t ^id ?x)) :veracity 1.0))"
         "(concepts ((t ^id ?x) :elements ((c ^id ?x)) :veracity 1.0))", "(u ^id A)", "recursive"),
    ],
)  # fmt: skip
def test_unsupported_knowledge_and_scenes_say_why(knowledge: str, percepts: str, reason: str) -> None:
    backend = ColumnarBackend(loads(knowledge).program())
    with pytest.raises(Unsupported, match=reason):
        backend.cycle(parse_percepts(percepts), [])


def test_over_several_steps_numbers_may_not_appear(robot_kb) -> None:  # type: ignore[no-untyped-def]
    # one cycle can give an entity a control attribute it lacked; a rollout cannot ground that
    percepts = parse_percepts(
        "(robot ^id R1 ^radius 0.15) (object ^id O1 ^type target ^distance 3.0 ^angle 0.0 ^radius 0.4)"
    )
    backend = ColumnarBackend(robot_kb.program())
    with pytest.raises(Unsupported, match="move-rate"):
        backend.ground(percepts, parse_intentions("(move-to R1 O1)"), steps=True)
    one = backend.cycle(percepts, parse_intentions("(turn-to R1 O1)"))
    assert set(one.next_percepts[0].attrs) == {"radius", "move-rate", "turn-rate"}  # written on
    assert_same(
        Interpreter(robot_kb, backend="scalar").cycle(percepts, parse_intentions("(turn-to R1 O1)")), one
    )


NOWHERE = """
(controls (a ^u))
(concepts ((c2 ^id (?x ?x)) :elements ((a ^id ?x ^x ?v)) :veracity 0.5))
(skills
  ((s0 ?r) :elements ((b ^id ?o ^z ?z)) :control ((a ^id ?o ^u (* ?z ?z))) :target ((c2 ^id (?r ?r))))
  ((s1 ?r) :elements ((a ^id ?r ^x ?v)) :control ((a ^id ?r ^u (* 2.0 ?v))) :target ((c2 ^id (?r ?r)))))
(processes ((p0 ?r) :elements ((a ^id ?r ^x ?v ^u ?u)) :changes ((a ^id ?r ^x ?u))))
"""


@pytest.mark.parametrize("z", [1e200, 3.0])
def test_a_batch_s_generated_step_computes_what_lands_nowhere_where_it_may_fail(z: float) -> None:
    # s0's control lands on no entity (no a has B1's id), so nothing reads its value; yet where
    # it overflows, the match fails and the intention is not applicable, as one cycle says
    from pug_agent.motives import Ledger
    from pug_agent.planning.rollout import BatchEvaluator, Budget, InterpreterEvaluator

    interp = Interpreter(loads(NOWHERE))
    percepts = parse_percepts(f"(a ^id A1 ^x 1.0 ^u 0.0)\n(b ^id B1 ^z {z!r})")
    plans = [tuple(parse_intentions("(s0 A1) (s1 A1)")), tuple(parse_intentions("(s0 A1)"))]
    args = (percepts, Ledger(), plans, 3, None, Budget(60, 10**6))
    batch = BatchEvaluator(interp, min_batch=1)
    got = batch.rollouts(*args)
    want = InterpreterEvaluator(interp).rollouts(*args)
    assert not batch.fallbacks
    assert [r.applicable for r in got] == [r.applicable for r in want]
    assert {i.skill for i in got[0].applicable} == ({"s1"} if z > 1e100 else {"s0", "s1"})
    assert [r.final_percepts[0].attrs["x"] for r in got] == [r.final_percepts[0].attrs["x"] for r in want]


def test_a_simulation_on_new_percepts_of_the_same_entities_reuses_their_grounding(robot_kb) -> None:  # type: ignore[no-untyped-def]
    import numpy as np

    from pug_agent.compiler import pyrollout
    from pug_agent.cycle import columnar_backend
    from pug_agent.memory import Entity

    first = read_percepts(TABLE1)
    moved = [  # new objects, the same entities and names, other numbers (as a planner's next call)
        Entity(e.type, e.id, {k: v + 0.5 if k == "distance" else v for k, v in e.attrs.items()}, e.veracity)
        for e in first
    ]
    intentions = parse_intentions(PLAN)
    backend = columnar_backend(robot_kb)
    g1 = backend.ground(first, intentions, steps=True)
    g2 = backend.ground(moved, intentions, steps=True)
    assert g2.frame.tables["object"].ids is g1.frame.tables["object"].ids  # the first's, renumbered
    assert pyrollout.rollout_function(g2, 1.0) is pyrollout.rollout_function(g1, 1.0)  # its code made once
    fresh = ColumnarBackend(robot_kb.program()).ground(moved, intentions, steps=True)
    assert np.array_equal(g2.initial, fresh.initial) and not np.array_equal(g1.initial, g2.initial)
    assert [(e.key, e.attrs, e.veracity) for e in g2.frame] == [(e.key, e.attrs, e.veracity) for e in moved]
    # a planner's rollouts on them are a fresh process's
    from pug_agent.motives import Ledger
    from pug_agent.planning.rollout import BatchEvaluator, Budget

    plans = [tuple(intentions), tuple(intentions[:2])]
    args = (moved, Ledger(), plans, 40, None, Budget(60, 10**6))
    for min_batch in (1, 10**6):  # a columnar batch, generated rollouts
        got = BatchEvaluator(Interpreter(robot_kb), min_batch=min_batch).rollouts(*args)
        want = BatchEvaluator(Interpreter(load(ROBOT2D)), min_batch=min_batch).rollouts(*args)
        assert [(r.utility, r.steps, r.final_percepts[1].attrs) for r in got] == [
            (r.utility, r.steps, r.final_percepts[1].attrs) for r in want
        ]
    # a name that differs is another grounding
    renamed = [Entity(e.type, e.id, {**e.attrs, "type": "target"}) if e.id == "O1" else e for e in moved]
    g3 = backend.ground(renamed, intentions, steps=True)
    assert g3.frame.tables["object"].ids is not g1.frame.tables["object"].ids
    assert g3.frame.vocab.values[int(g3.frame.tables["object"].names["type"][0])] == "target"


UNUSED_BIND = """
(controls (a ^u))
(concepts ((c3 ^id ?x) :elements ((a ^id ?x ^x ?v)) :binds ((?q (sqrt (- ?v)))) :veracity 0.5))
(skills
  ((s2 ?r) :elements ((a ^id ?r ^x ?v)) :control ((a ^id ?r ^u (* 2.0 $mismatch))) :target ((c3 ^id ?r))))
"""


@pytest.mark.parametrize(("x", "u"), [(1.0, 2.0), (-1.0, 1.0)])
def test_a_batch_s_generated_step_computes_a_bind_no_value_reads(x: float, u: float) -> None:
    # c3's bind is read by nothing, yet where it fails (a square root of -1) the instance does
    # not exist, so s2's mismatch is 1
    from pug_agent.motives import Ledger
    from pug_agent.planning.rollout import BatchEvaluator, Budget, InterpreterEvaluator

    interp = Interpreter(loads(UNUSED_BIND))
    percepts = parse_percepts(f"(a ^id A1 ^x {x!r} ^u 0.0)")
    args = (percepts, Ledger(), [tuple(parse_intentions("(s2 A1)"))], 2, None, Budget(60, 10**6))
    batch = BatchEvaluator(interp, min_batch=1)
    (got,) = batch.rollouts(*args)
    (want,) = InterpreterEvaluator(interp).rollouts(*args)
    assert not batch.fallbacks
    assert got.final_percepts[0].attrs["u"] == want.final_percepts[0].attrs["u"] == u


AFTER_A_FAILURE = """
(controls (a ^u))
(concepts
  ((c4 ^id ?x) :elements ((a ^id ?x ^x ?v)) :veracity (/ ?v ?v))
  ((c5 ^id ?x) :elements ((c4 ^id ?x)) :veracity 1.0))
(motives
  ((c5 ^id ?x) :conditions ((c5 ^id ?x)) :utility 1.0 :type maintenance)
  ((c6 ^id ?x) :conditions ((a ^id ?x)) :utility 0.0 :type achievement))
(processes ((p4 ?x) :elements ((a ^id ?x ^x ?v)) :changes ((a ^id ?x ^x 1.0))))
"""


def test_a_batch_s_generated_step_after_a_step_gone_the_general_way() -> None:
    # at the first step c4's veracity fails (0/0): that step goes the general way, which writes
    # c4 A1 as not existing; from the second (x = 1) the generated step writes it again
    from pug_agent.motives import Ledger
    from pug_agent.planning.rollout import BatchEvaluator, Budget, InterpreterEvaluator

    interp = Interpreter(loads(AFTER_A_FAILURE))
    percepts = parse_percepts("(a ^id A1 ^x 0.0 ^u 0.0)")
    args = (percepts, Ledger(), [()], 4, None, Budget(60, 10**6))
    batch = BatchEvaluator(interp, min_batch=1)
    (got,) = batch.rollouts(*args)
    (want,) = InterpreterEvaluator(interp).rollouts(*args)
    assert not batch.fallbacks
    assert got.steps == want.steps == 4  # c6 never paid
    assert got.utility == want.utility == 3.0  # c5 from the second step on


CUT_RULES = FIXTURES / "knowledge" / "cut-rules.lisp"


def test_kernels_are_kept_only_for_rules_that_live_as_long_as_the_backend() -> None:
    """A kernel is kept by the identity of its rules; the rules a single cycle cuts to check the
    steps between elements are made once per backend, so no rule made for one grounding (gone with
    it) can leave its kernel to another that takes its place in memory."""
    kb = load([CUT_RULES])
    backend = ColumnarBackend(kb.program())
    scenes = [parse_percepts("(a ^id A1) (b ^id B1)"), parse_percepts("(a ^id A1 ^u 0.0) (b ^id B1)")]
    for n in range(20):  # more groundings than the backend keeps
        backend.cycle(scenes[n % 2], [], None, 0.3)
    alive = {id(r) for r in kb.program().rules()} | {id(c) for c in backend._cuts.values()}
    assert backend._cuts  # the world has rules with steps between elements
    assert all(id_ in alive for key in backend._kernels for id_, *_ in key)
    rule = next(r for r in kb.program().rules() if any(r.join.after[:-1]))
    k = next(k for k, steps in enumerate(rule.join.after[:-1]) if steps)
    assert backend.cut(rule, k) is backend.cut(rule, k)


def test_a_cycle_after_many_groundings_gives_the_reference_s_results() -> None:
    kb = load([CUT_RULES])
    backend, ref = ColumnarBackend(kb.program()), Reference(kb.program(), 0.3)
    scenes = [parse_percepts("(a ^id A1) (b ^id B1)"), parse_percepts("(a ^id A1 ^u 0.0) (b ^id B1)")]
    for n in range(20):
        assert_same(ref.cycle(scenes[n % 2], []), backend.cycle(scenes[n % 2], [], None, 0.3))
