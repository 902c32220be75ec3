"""A generated rollout (compiler/pyrollout.py) computes once, before its loop over steps, what is
made of columns no step writes (pycode.Steady), and gives the same rollouts as the scalar backend
one cycle after another all the same: where such a value is out of the ordinary, and where a draw
reads one."""

from __future__ import annotations

import re

import pytest

from pug_agent.compiler import pyrollout
from pug_agent.cycle import Interpreter, columnar_backend
from pug_agent.knowledge import load, loads, parse_percepts, read_percepts
from pug_agent.motives import Ledger
from pug_agent.planning.rollout import BatchEvaluator, Budget, InterpreterEvaluator
from pug_agent.skills import parse_intentions

from ..conftest import ROBOT2D, TABLE1

# A cart's width and goal are perceived and never change; its position is changed by its push (a
# control) and a drift made of its width (DRIFT: a draw of that spread, or that number).  `huge`
# tests against a product of the width that overflows: computed before the loop, it sends every
# plan to the careful path.
CART = """
(controls (cart ^push (-1 1)))
(concepts
  ((near ^id ?c)
   :elements ((cart ^id ?c ^x ?x ^w ?w ^goal ?g))
   :veracity (- 1.0 (abs (- ?x (+ ?g ?w))))))
(motives
  ((near ^id ?c)
   :conditions ((cart ^id ?c ^x ?x ^goal ?g ^w ?w))
   :utility (cond ((< ?x (+ ?g ?w 0.1)) 1.0) (t 0.0))
   :type maintenance))
(skills
  ((go ?c)
   :elements ((cart ^id ?c ^w ?w))
   :control ((cart ^id ?c ^push (* 0.5 $mismatch (+ ?w 1.0))))
   :target ((near ^id ?c)))
  HUGE)
(processes
  ((roll ?c)
   :elements ((cart ^id ?c ^push ?p ^w ?w))
   :changes ((cart ^id ?c ^x (+ (* ?p 0.1) DRIFT)))))
"""
HUGE = """((huge ?c)
   :elements ((cart ^id ?c ^x ?x ^w ?w))
   :tests ((< ?x (* ?w 1e300 1e300)))
   :control ((cart ^id ?c ^push -0.5))
   :target ((near ^id ?c)))"""
SCENE = "(cart ^id C1 ^x 0.0 ^w 0.2 ^goal 1.0 ^push 0.0)"
DRAW, NUMBER = "(normal 0.0 (* ?w 0.01))", "(* ?w 0.01)"


def cart(drift: str, huge: bool = False) -> str:
    return CART.replace("DRIFT", drift).replace("HUGE", HUGE if huge else "")


def made(kb_text: str | None, scene: str | None, plan: str) -> tuple[str, str, dict[str, str]]:
    """The rollout function's source before its loop, its loop, and what it computes before."""
    kb = load(ROBOT2D) if kb_text is None else loads(kb_text)
    percepts = read_percepts(TABLE1) if scene is None else parse_percepts(scene)
    g = columnar_backend(kb).ground(percepts, parse_intentions(plan), steps=True)
    roll = pyrollout._Roll(g, 1.0)
    text = roll.source()
    before, loop = text.split("for t in _rg(H):", 1)
    assert roll.code.steady is not None
    return before, loop, roll.code.steady.made


def agree(interp: Interpreter, scene: str | None, plans: list[str]) -> BatchEvaluator:
    """Generated rollouts of ``plans`` (one after another) against the scalar backend's."""
    percepts = read_percepts(TABLE1) if scene is None else parse_percepts(scene)
    ps = [tuple(parse_intentions(t)) for t in plans]
    args = (percepts, Ledger(), ps, 60, None)
    want = InterpreterEvaluator(interp).rollouts(*args, Budget(60, 10**8).start())
    ev = BatchEvaluator(interp, min_batch=10**9)  # every call one plan after another, generated
    got = ev.rollouts(*args, Budget(60, 10**8).start())
    for x, y in zip(want, got, strict=True):
        assert (x.utility, x.steps, x.pending, x.applicable) == (y.utility, y.steps, y.pending, y.applicable)
        for e, f in zip(x.final_percepts, y.final_percepts, strict=True):
            assert e.key == f.key and e.attrs == pytest.approx(f.attrs, abs=1e-9)
    return ev


def test_figure_1_s_rollout_sums_the_radii_once_before_its_loop() -> None:
    plan = "(move-to R1 O3) (turn-to R1 O3) (avoid-on-left R1 O1) (avoid-on-right R1 O2)"
    before, loop, steady = made(None, None, plan)
    # the robot's radius and each object's, with the margins the concepts and motives add
    assert len(steady) >= 6 and all(re.fullmatch(r"[(w0-9+ .)]+", code) for code in steady)
    for code, name in steady.items():
        assert f"{name} = {code}" in before
        assert code not in loop and re.search(rf"\b{name}\b", loop), code
    ev = agree(Interpreter(load(ROBOT2D)), None, ["", plan, "(move-to R1 O3) (turn-to R1 O3)"])
    assert ev.small == 1 and ev.careful == 0


def test_a_draw_is_made_at_every_step_though_its_spread_is_computed_before() -> None:
    before, loop, steady = made(cart(DRAW), SCENE, "(go C1)")
    assert any("0.01" in code for code in steady)  # the spread
    assert "_normal(" not in before and "_normal(" in loop
    before, loop, steady = made(cart(NUMBER), SCENE, "(go C1)")
    assert any("0.01" in code for code in steady)  # the same, a number: before the loop too
    ev = agree(Interpreter(loads(cart(NUMBER))), SCENE, ["", "(go C1)"])
    assert ev.small == 1 and ev.careful == 0


def test_a_value_made_before_the_loop_that_overflows_sends_the_plan_to_the_careful_path() -> None:
    kb = cart(NUMBER, huge=True)
    before, _, steady = made(kb, SCENE, "(go C1) (huge C1)")
    (big,) = [name for code, name in steady.items() if "1e+300" in code]
    assert f"if {big} - {big}: raise _E" in before  # checked once, for every plan
    interp = Interpreter(loads(kb))
    both = parse_intentions("(go C1) (huge C1)")
    g = columnar_backend(interp.kb).ground(parse_percepts(SCENE), both, steps=True)
    with pytest.raises(pyrollout.ERRORS):  # even a plan without `huge`: the caller goes carefully
        pyrollout.rollout(g, [1.0, 0.0], 10, Ledger(), None, interp.threshold)
    ev = agree(interp, SCENE, ["", "(go C1)", "(huge C1)", "(go C1) (huge C1)"])
    assert ev.small == 1 and ev.careful == 4
