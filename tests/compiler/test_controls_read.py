"""A cycle's skills see the percepts as perceived and its processes the controls the skills set.
The scalar backend's processes read the controls from the control totals (not from copies of the
percepts with the controls written on), and it makes the next percepts in one pass.  Each case
here gives the reference's results, including where that shortcut would not be the same and the
backend takes the long way."""

from __future__ import annotations

import pytest

from pug_agent.compiler import reference as ref
from pug_agent.compiler.reference import with_controls
from pug_agent.compiler.scalar import ScalarBackend, controlled_memory, next_percepts
from pug_agent.inference import Diagnostic
from pug_agent.knowledge import loads, parse_percepts
from pug_agent.memory import WorkingMemory
from pug_agent.skills import Intention

from .backends import BACKENDS, Runner, reference, scalar
from .compare import assert_same

SKILL = """
(controls (cart ^speed (-1.0 2.0)))
(concepts ((at ^id (?c ?p)) :elements ((cart ^id ?c ^x ?x) (post ^id ?p ^x ?g))
           :veracity (- 1.0 (abs (- ?g ?x)))))
(skills ((push ?c ?p) :elements ((cart ^id ?c) (post ^id ?p ^x ?g))
         :control ((cart ^id ?c ^speed (* 3.0 $mismatch)))
         :target ((at ^id (?c ?p)))))
(processes ((roll ?c) :elements ((cart ^id ?c ^speed ?s ^x ?x{reads}))
            :changes ((cart ^id ?c ^x {change}))))
"""
CARTS = "(cart ^id C1 ^x 0.0 ^speed 9.0 ^brake 0.25) (cart ^id C2 ^x 0.5 ^brake pq) (post ^id P ^x 1.0)"
PLAN = [Intention("push", ("C1", "P")), Intention("push", ("C2", "P"))]


def kb(reads: str = "", change: str = "(* 0.5 ?s)", more: str = ""):  # type: ignore[no-untyped-def]
    return loads(SKILL.format(reads=reads, change=change) + more)


def both(kbase, percepts: str = CARTS):  # type: ignore[no-untyped-def]
    p = parse_percepts(percepts)
    want = reference(kbase).cycle(p, PLAN)
    got = scalar(kbase).cycle(p, PLAN)
    assert_same(want, got)
    return got


def direct(kbase) -> bool:  # type: ignore[no-untyped-def]
    """Does the scalar backend's cycle read the controls from the totals?"""
    # the long way matches the processes against a working memory with the controls written on
    return "WW = _CW(W, C)" not in ScalarBackend(kbase.program()).compiled.source


def test_a_process_reads_the_limited_control_not_the_percept_s_value() -> None:
    r = both(kb())
    assert direct(kb())
    # C1 is 1.0 from P: mismatch 1.0 -> 3.0, limited to 2.0 (not the perceived 9.0); C2: 0.5 -> 1.5
    assert r.controls[("cart", "C1")]["speed"] == 2.0
    assert r.changes[("cart", "C1")]["x"] == 1.0 and r.changes[("cart", "C2")]["x"] == 0.75
    nxt = {p.id: p.attrs for p in r.next_percepts}
    assert nxt["C1"] == {"x": 1.0, "speed": 2.0, "brake": 0.25}  # the control written on, then the change
    assert nxt["C2"]["speed"] == 1.5 and nxt["P"] == {"x": 1.0}


def test_a_process_whose_match_fails_goes_the_reference_s_way_with_the_controls() -> None:
    # C2's ^brake is a name: (* ?b ?s) fails there and that match runs on the reference's code,
    # which must also see the control (1.5), not a percept without it
    k = kb(reads=" ^brake ?b", change="(+ (* 0.5 ?s) (* ?b ?s))")
    r = both(k)
    assert direct(k)
    assert r.changes[("cart", "C1")]["x"] == 1.5
    assert ("cart", "C2") not in r.changes
    assert [d.message for d in r.diagnostics] == ["process roll: '*' expects a number, found the name pq"]


def test_a_concept_named_as_a_control_type_takes_the_long_way() -> None:
    k = kb(more="(concepts ((cart ^id ?c) :elements ((post ^id ?c)) :veracity 1.0))")
    assert not direct(k)
    both(k)


def test_the_slow_path_s_memory_is_the_percepts_with_the_controls_written_on() -> None:
    p = parse_percepts(CARTS)
    controls = {("cart", "C1"): {"speed": 2.0}, ("cart", "C2"): {}, ("cart", "C9"): {"speed": 1.0}}
    got = controlled_memory(WorkingMemory(p), controls)
    want = WorkingMemory(with_controls(p, controls))
    for t in ("cart", "post"):
        assert [(e.id, e.attrs) for e in got.of_type(t)] == [(e.id, e.attrs) for e in want.of_type(t)]
    assert got.get("cart", "C1").attrs["speed"] == 2.0  # type: ignore[union-attr]
    assert p[0].attrs["speed"] == 9.0  # the percept itself untouched


def test_the_next_percepts_are_the_reference_s_for_a_missing_a_named_and_an_overflowing_attribute() -> None:
    p = parse_percepts("(cart ^id C1 ^x 1.0 ^tag red) (cart ^id C2 ^x 1e308) (post ^id P ^x 1.0)")
    controls = {("cart", "C1"): {"speed": 2.0}, ("cart", "C2"): {"speed": 0.0}}
    fine = {("cart", "C1"): {"x": 0.5, "y": 2.0, "tag": 1.0}, ("post", "P"): {"x": -1.0}}
    got = next_percepts(p, controls, fine, [])
    want = ref.apply_changes(with_controls(p, controls), fine, [])
    assert [(e.id, e.attrs) for e in got] == [(e.id, e.attrs) for e in want]
    assert got[0].attrs == {"x": 1.5, "tag": 1.0, "speed": 2.0, "y": 2.0}  # from 0: a name, a missing one
    over = {**fine, ("cart", "C2"): {"x": 1e308}}
    d1: list[Diagnostic] = []
    d2: list[Diagnostic] = []
    got = next_percepts(p, controls, over, d1)
    want = ref.apply_changes(with_controls(p, controls), over, d2)
    assert [(e.id, e.attrs) for e in got] == [(e.id, e.attrs) for e in want]
    assert got[1].attrs["x"] == 1e308 and [x.message for x in d1] == [x.message for x in d2] != []


PASS_ON = """
(controls (a ^u (-1.0 1.0)))
(concepts ((near ^id ?x) :elements ((a ^id ?x ^x ?v)) :veracity ?v))
(skills ((copy ?x) :elements ((a ^id ?y ^k ?k ^u ?u)) :control ((a ^id ?x ^u ?u)) :target ((near ^id ?x))))
"""


@pytest.mark.parametrize("runner", BACKENDS)
def test_an_intention_s_controls_are_what_its_match_read_before_controls_are_written(runner: Runner) -> None:
    # copy reads A3's perceived ^u (0.7), which the controls then overwrite with A3's total (0.0):
    # the intention's own controls stay 0.7 (the columnar backend once reported the overwritten 0.0)
    k = loads(PASS_ON)
    p = parse_percepts("(a ^id A1 ^x 0.2) (a ^id A3 ^x 0.5 ^k p ^u 0.7)")
    plan = [Intention("copy", ("A1",))]
    want = reference(k).cycle(p, plan)
    got = runner(k).cycle(p, plan)
    assert_same(want, got)
    assert got.intentions[0].controls == {("a", "A1"): {"u": 0.7}}
    assert got.controls[("a", "A3")] == {"u": 0.0}
