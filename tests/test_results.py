"""A cycle's result: values the scalar backend makes only when they are read are the reference's,
whatever is read first, and each is the caller's own."""

from __future__ import annotations

import pytest

from pug_agent.compiler.reference import Reference
from pug_agent.cycle import Interpreter
from pug_agent.errors import PugError
from pug_agent.knowledge import KnowledgeBase, loads, parse_percepts
from pug_agent.motives import Ledger
from pug_agent.results import CycleResult
from pug_agent.skills import Intention

SCENE = """
(robot  ^id R1 ^radius 0.15 ^move-rate 0.0 ^turn-rate 0.0)
(object ^id O1 ^type target ^distance 0.7 ^angle 20.0 ^radius 0.4)
(object ^id O2 ^type obstacle ^distance 0.5 ^angle 10.0 ^radius 0.4)
(object ^id O3 ^type obstacle ^distance 0.6 ^angle -30.0 ^radius 0.4)
"""
INTENTIONS = [Intention("move-to", ("R1", "O1")), Intention("turn-to", ("R1", "O1"))]


def _summary(r: CycleResult, order: str) -> dict[str, object]:
    out: dict[str, object] = {}
    for part in order.split():
        if part == "ledger":
            out[part] = sorted(r.ledger.paid, key=str)
        elif part == "state":
            out[part] = sorted((k, e.veracity, e.attrs) for k, e in r.state.instances.items())
        elif part == "utilities":
            out[part] = sorted((k, e.utility, e.attrs, e.pending_achievement) for k, e in r.utilities.items())
        elif part == "totals":
            per, pending = r.utility_totals()
            out[part] = (sorted(per.items()), sorted(pending))
        elif part == "goals":
            out[part] = sorted(g.key for g in r.goals)
    return out


def test_values_made_when_read_are_the_reference_s_in_any_order(robot_kb: KnowledgeBase) -> None:
    percepts = parse_percepts(SCENE)
    ref = Reference(robot_kb.program())
    interp = Interpreter(robot_kb, backend="scalar")
    parts = "ledger state utilities totals goals"
    for ledger in (None, Ledger(), ref.cycle(percepts, INTENTIONS).ledger):
        want = _summary(ref.cycle(percepts, INTENTIONS, ledger), parts)
        assert want["ledger"] or ledger is not None  # the target is reached: the achievement pays
        for order in (parts, "goals totals utilities state ledger", "utilities ledger goals totals state"):
            got = _summary(interp.cycle(percepts, INTENTIONS, ledger), order)
            assert got == want, order


def test_reading_a_result_leaves_the_ledger_given_as_it_was(robot_kb: KnowledgeBase) -> None:
    percepts = parse_percepts(SCENE)
    interp = Interpreter(robot_kb, backend="scalar")
    given = Ledger()
    r = interp.cycle(percepts, INTENTIONS, given)
    assert r.ledger.paid and not given.paid
    assert r.ledger is r.ledger  # made once
    unset = interp.cycle(percepts, INTENTIONS)  # no ledger: nothing has paid
    assert unset.ledger.paid == r.ledger.paid
    unset.ledger.paid.clear()
    assert interp.cycle(percepts, INTENTIONS).ledger.paid == r.ledger.paid


def test_a_utility_entry_s_attributes_are_its_own() -> None:
    """A motive with no head attributes keeps one empty dict for all its matches in the generated
    code; an entry made from it (of an instance no concept infers) gets a copy, which its reader
    may change."""
    kb = loads(
        """
        (motives
          ((clear ^id (?r ?o))
           :conditions ((robot ^id ?r) (object ^id ?o ^distance ?d))
           :utility    ?d
           :type       maintenance))
        """
    )
    interp = Interpreter(kb, backend="scalar")
    percepts = parse_percepts(SCENE)
    first = interp.cycle(percepts).utilities
    keys = [("clear", ("R1", o)) for o in ("O1", "O2", "O3")]
    assert [first[k].utility for k in keys] == [0.7, 0.5, 0.6]
    first[keys[0]].attrs["mine"] = 1.0
    assert all(first[k].attrs == {} for k in keys[1:])
    again = interp.cycle(percepts).utilities
    assert all(again[k].attrs == {} for k in keys)


def test_the_scalar_backend_refuses_an_intention_the_reference_refuses(robot_kb: KnowledgeBase) -> None:
    percepts = parse_percepts(SCENE)
    ref = Reference(robot_kb.program())
    interp = Interpreter(robot_kb, backend="scalar")
    bad_ones = (
        Intention("fly-to", ("R1", "O1")),
        Intention("move-to", ("R1",)),
        Intention("turn-to", ("R1", "O1", "O2")),
    )
    for bad in bad_ones:
        for backend in (ref, interp):
            with pytest.raises(PugError) as got:
                backend.cycle(percepts, [INTENTIONS[0], bad])
            assert bad.skill in str(got.value)
    assert interp.cycle(percepts, INTENTIONS).intentions[1].intention == INTENTIONS[1]  # the well formed run
