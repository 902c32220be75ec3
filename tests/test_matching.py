"""The matcher: shared variables, ^id lists, tests, binds; property tests with Hypothesis.

Matching is defined by the reference semantics (``compiler.reference.matches``) over a rule
lowered to the IR; the backends are held to it by tests/compiler/test_differential.py.
"""

from __future__ import annotations

import itertools

from hypothesis import given, settings
from hypothesis import strategies as st

from pug_agent.compiler import ir
from pug_agent.compiler.reference import matches
from pug_agent.cycle import Interpreter
from pug_agent.knowledge import loads
from pug_agent.memory import Entity, Memory

KB = loads(
    """
    (concepts
      ((pair ^id (?a ?b) ^sum ?s)
       :elements ((node ^id ?a ^color ?c ^w ?x)
                  (node ^id ?b ^color ?c ^w ?y))
       :tests    ((< ?x ?y))
       :binds    (?s (+ ?x ?y))
       :veracity 1.0))
    """
)
CONCEPT = KB.program().strata[0].rules[0]


class Plan:
    """A rule's matches as environments, with its variables' slots (what tests look at)."""

    def __init__(self, rule: ir.Rule) -> None:
        self.rule = rule
        self.slots = {name: i for i, name in enumerate(rule.slots)}

    def matches(self, memory: Memory) -> list[list[object]]:
        return list(matches(self.rule, memory, []))


def plan() -> Plan:
    return Plan(CONCEPT)


nodes = st.lists(
    st.tuples(st.sampled_from(["red", "blue", "green"]), st.integers(-5, 5).map(float)),
    min_size=0,
    max_size=7,
)


def entities(spec: list[tuple[str, float]]) -> list[Entity]:
    return [Entity("node", f"N{i}", {"color": c, "w": w}) for i, (c, w) in enumerate(spec)]


def brute_force(ents: list[Entity]) -> set[tuple[str, str, float]]:
    out = set()
    for a, b in itertools.product(ents, ents):
        if a.attrs["color"] == b.attrs["color"] and a.attrs["w"] < b.attrs["w"]:
            out.add((a.id, b.id, a.attrs["w"] + b.attrs["w"]))  # type: ignore[arg-type,operator]
    return out


def found(p: Plan, ents: list[Entity]) -> set[tuple[str, str, float]]:
    s = p.slots
    return {(e[s["?a"]], e[s["?b"]], e[s["?s"]]) for e in p.matches(Memory(ents))}


@settings(max_examples=150, deadline=None)
@given(nodes)
def test_bindings_are_consistent(spec: list[tuple[str, float]]) -> None:
    ents = entities(spec)
    by_id = {e.id: e for e in ents}
    p = plan()
    for env in p.matches(Memory(ents)):
        a, b = by_id[env[p.slots["?a"]]], by_id[env[p.slots["?b"]]]
        # the shared variable ?c is one value across both elements
        assert a.attrs["color"] == b.attrs["color"] == env[p.slots["?c"]]
        assert env[p.slots["?x"]] == a.attrs["w"] and env[p.slots["?y"]] == b.attrs["w"]
        assert env[p.slots["?x"]] < env[p.slots["?y"]]
        assert env[p.slots["?s"]] == env[p.slots["?x"]] + env[p.slots["?y"]]
    assert found(p, ents) == brute_force(ents)


@settings(max_examples=150, deadline=None)
@given(nodes, st.randoms(use_true_random=False))
def test_matching_does_not_depend_on_percept_order(spec: list[tuple[str, float]], rnd) -> None:  # type: ignore[no-untyped-def]
    ents = entities(spec)
    shuffled = list(ents)
    rnd.shuffle(shuffled)
    assert found(plan(), ents) == found(plan(), shuffled)


@settings(max_examples=80, deadline=None)
@given(nodes, st.randoms(use_true_random=False))
def test_inference_does_not_depend_on_percept_order(spec: list[tuple[str, float]], rnd) -> None:  # type: ignore[no-untyped-def]
    ents = entities(spec)
    shuffled = list(ents)
    rnd.shuffle(shuffled)
    for backend in ("scalar", "columnar"):
        interp = Interpreter(KB, backend=backend)
        a = interp.cycle(ents).state.instances
        b = interp.cycle(shuffled).state.instances
        assert a == b


def test_id_lists_match_compound_ids_only() -> None:
    kb = loads(
        """
        (concepts
          ((linked ^id ?x)
           :elements ((edge ^id (?x ?y)))
           :veracity 1.0))
        """
    )
    p = Plan(kb.program().strata[0].rules[0])
    mem = Memory([Entity("edge", ("A", "B"), {}), Entity("edge", "C", {}), Entity("edge", ("D",), {})])
    assert [e[p.slots["?x"]] for e in p.matches(mem)] == ["A"]


def test_constants_in_elements_filter() -> None:
    kb = loads(
        """
        (concepts
          ((hot ^id ?x)
           :elements ((thing ^id ?x ^kind stove ^t 3))
           :veracity 1.0))
        """
    )
    p = Plan(kb.program().strata[0].rules[0])
    mem = Memory(
        [
            Entity("thing", "a", {"kind": "stove", "t": 3.0}),
            Entity("thing", "b", {"kind": "sink", "t": 3.0}),
            Entity("thing", "c", {"kind": "stove", "t": 4.0}),
            Entity("thing", "d", {"kind": "stove"}),  # a missing attribute never matches
        ]
    )
    assert [e[p.slots["?x"]] for e in p.matches(mem)] == ["a"]


def test_a_bound_id_is_looked_up_not_scanned() -> None:
    kb = loads(
        """
        (concepts
          ((near ^id (?r ?o))
           :elements ((robot ^id ?r) (object ^id ?o) (seen ^id (?r ?o)))
           :veracity 1.0))
        """
    )
    _, obj, seen = kb.program().strata[0].rules[0].join.matches
    assert seen.ids is not None and seen.lookup
    assert obj.ids is not None and not obj.lookup
