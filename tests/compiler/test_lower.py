"""Lowering: join plans, slots and types, strata, and the checks only the whole rule can make."""

from __future__ import annotations

import pytest

from pug_agent.compiler import ir
from pug_agent.compiler.builtins import Type
from pug_agent.errors import ErrorList
from pug_agent.knowledge import loads


def test_a_bound_id_is_looked_up_not_scanned() -> None:
    kb = loads(
        """
        (concepts
          ((near ^id (?r ?o))
           :elements ((robot ^id ?r) (object ^id ?o) (seen ^id (?r ?o)))
           :veracity 1.0))
        """
    )
    (stratum,) = kb.program().strata
    robot, obj, seen = stratum.rules[0].join.matches
    assert seen.lookup and not obj.lookup and not robot.lookup


def test_tests_and_binds_run_after_the_element_that_binds_their_last_variable() -> None:
    kb = loads(
        """
        (concepts
          ((c ^id ?a)
           :elements ((p ^id ?a ^x ?x) (q ^id ?b ^y ?y))
           :tests    ((> ?x 0) (> ?y ?d) (> 1 0))
           :binds    ((?d (* 2 ?x)))
           :veracity 1.0))
        """
    )
    join = kb.program().strata[0].rules[0].join
    assert join.before == ()  # (> 1 0) is folded away: it always holds
    kinds = [[type(s).__name__ for s in steps] for steps in join.after]
    assert kinds == [["Bind", "Test"], ["Test"]]


def test_slots_have_types() -> None:
    kb = loads(
        """
        (concepts
          ((c ^id (?a ?b) ^n ?n)
           :elements ((p ^id ?a ^x ?x) (q ^id ?b ^veracity ?v))
           :binds    ((?n (+ ?x ?v)) (?big (> ?x 3)))
           :tests    (?big)
           :veracity ?v))
        """
    )
    rule = kb.program().strata[0].rules[0]
    types = dict(zip(rule.slots, rule.types, strict=True))
    assert types == {"?a": Type.NAME, "?x": Type.ANY, "?b": Type.NAME, "?v": Type.NUM,
                     "?n": Type.NUM, "?big": Type.BOOL}  # fmt: skip


def test_a_variable_twice_in_one_element_means_equal_values() -> None:
    kb = loads("(concepts ((same ^id ?x) :elements ((pair ^id ?x ^a ?v ^b ?v)) :veracity 1.0))")
    (m,) = kb.program().strata[0].rules[0].join.matches
    assert [t.op for _, t in m.attrs] == [ir.Op.BIND, ir.Op.CHECK]


def test_concepts_are_stratified_dependencies_first() -> None:
    kb = loads(
        """
        (concepts
          ((top ^id ?x) :elements ((mid ^id ?x)) :veracity 1.0)
          ((mid ^id ?x) :elements ((thing ^id ?x)) :veracity 1.0)
          ((loop ^id ?x) :elements ((loop ^id ?x)) :veracity 1.0))
        """
    )
    strata = kb.program().strata
    assert [(s.predicates, s.recursive) for s in strata] == [
        (("mid",), False),
        (("top",), False),
        (("loop",), True),
    ]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("(concepts ((c ^id ?x ^n (< ?s 1)) :elements ((t ^id ?x ^s ?s)) :veracity 1.0))",
         "<string>:1:25: error: the attribute ^n is a number or a name, found a truth value"),
        ("(motives ((c ^id ?x) :conditions ((t ^id ?x ^s ?s)) :utility (> ?s 1) :type maintenance))",
         "<string>:1:62: error: a utility expects a number, found a truth value"),
        ("(concepts ((c ^id ?x) :elements ((t ^id ?x)) :veracity (+ ?x 1)))",
         "<string>:1:59: error: '+' expects a number, found ?x, which is bound to an entity id (a name)"),
        ("(processes ((p ?x ?y) :elements ((t ^id ?x)) :changes ((t ^id ?x ^s 1))))",
         "<string>:1:19: error: process argument ?y is not matched by any element"),
        ("(concepts ((c ^id (?x ?n)) :elements ((t ^id ?x ^s ?s)) :binds (?n (* 2 ?s)) :veracity 1.0))",
         "<string>:1:23: error: an ^id is made of names, found ?n, a number"),
    ],
)  # fmt: skip
def test_type_errors_of_whole_rules(text: str, message: str) -> None:
    with pytest.raises(ErrorList) as info:
        loads(text)
    assert info.value.headline() == message


def test_every_error_of_meaning_is_reported_with_the_form_errors() -> None:
    with pytest.raises(ErrorList) as info:
        loads(
            """
            (concepts ((c ^id ?x) :elements ((t ^id ?x)) :veracity (sqrt 1 2)))
            (beliefs)
            (concepts ((d ^id ?x) :elements ((t ^id ?x)) :veracity (+ ?q 1)))
            """
        )
    messages = [e.message for e in info.value.errors]
    assert messages == [
        "'sqrt' takes 1 argument, got 2",
        "unknown section 'beliefs' (expected one of concepts, motives, skills, processes, controls)",
        "unbound variable ?q",
    ]
