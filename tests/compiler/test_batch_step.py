"""The generated step of a batch (compiler/npstep.py): what it sums, and how, against the general
step (Grounding.step) to the bit; and what a batch of rollouts keeps (compiler/colrollouts.py)."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from pug_agent.compiler.colgrounding import Grounding
from pug_agent.cycle import Interpreter, columnar_backend
from pug_agent.knowledge import load, loads, parse_percepts, read_percepts
from pug_agent.skills import parse_intentions

from ..conftest import ROBOT2D, TABLE1

PLAN = "(move-to R1 O3) (turn-to R1 O3) (avoid-on-left R1 O1) (avoid-on-right R1 O2)"
ERRORS = {"over": "raise", "invalid": "raise", "divide": "raise", "under": "ignore"}


def grounding(kb_text: str | None, percepts: str | None, plan: str) -> tuple[Interpreter, Grounding]:
    interp = Interpreter(load(ROBOT2D) if kb_text is None else loads(kb_text))
    scene = read_percepts(TABLE1) if percepts is None else parse_percepts(percepts)
    return interp, columnar_backend(interp.kb).ground(scene, parse_intentions(plan), steps=True)


def both_ways(g: Grounding, include: np.ndarray, threshold: float) -> tuple[object, object]:
    """One step of every row by the generated step and by the general one, each on its own copy
    of the working array (the general step writes the controls into its own)."""
    _, step, prepare = g.fused()
    b = include.shape[0]
    w = np.broadcast_to(g.initial, (b, g.width)).copy(order="F")
    w2 = w.copy(order="F")
    with np.errstate(**ERRORS):  # type: ignore[arg-type]  # numpy's modes
        fast = step(w, include, threshold, b, prepare(w, include, b))
    slow = g.step(w2, include, threshold)
    return fast, slow


def bits(x: np.ndarray, g: Grounding) -> bytes:
    """The bits of the perceived entities' columns (a simulation's instance blocks are written
    where some rule reads them only)."""
    return np.ascontiguousarray(x[:, : g.percept_width]).tobytes()


def stp_source(g: Grounding) -> str:
    text = g.fused()[0]
    return text[text.index("def stp(") :]


def test_a_batch_s_step_of_figure_1_sums_only_the_written_controls_and_writes_no_float_literal() -> None:
    interp, g = grounding(None, None, PLAN)
    stp = stp_source(g)
    # the controls: no whole array summed first; each control column (the move's, the turn's)
    # written once, summed and limited, by the clamp itself into wc
    assert "_zl(" not in stp and "_scatter(" not in stp and "tot" not in stp
    assert not [line for line in stp.splitlines() if line.strip().startswith("wc[:, ")]
    assert len(re.findall(r"^ *_vmin\(_vmax\(.*\), c[0-9]+, out=wc\[:, c[0-9]+\]\)$", stp, re.M)) == 2
    # the changes land on wc's copy block by block, no array of deltas
    assert "dl" not in stp and stp.count("nx[:, ") == 2
    # applicability: one concatenation, no array written column by column
    assert "app[:, " not in stp and stp.count("app = _hcat([") == 1
    # masks that hold in every row are left out: the concepts' blocks are written as computed
    assert not [line for line in stp.splitlines() if re.match(r"\s*w\[:, c[0-9]+\] = _where\(", line)]
    # numbers are read from constants (0-d arrays, so numpy converts no Python float per call)
    assert not re.search(r"(?<![A-Za-z0-9_])[0-9]+\.[0-9]", stp)
    fast, slow = both_ways(g, np.ones((3, 4)), interp.threshold)
    assert fast.controls is None  # type: ignore[attr-defined]  # a Step
    for name in ("wc", "next"):
        assert bits(getattr(fast, name), g) == bits(getattr(slow, name), g), name
    assert np.array_equal(fast.applicable, slow.applicable)  # type: ignore[attr-defined]  # a Step


# Two skills of the same column whose controls are -0.0 where ?v is 0 (their sum from +0.0 is +0.0,
# as the general step's scatter makes it), a third whose control lands on two columns, a percept
# of -0.0 (the general step writes the controls into the working array, which keeps it), and a
# process whose change of y reads the summed control.
ZEROS = """
(controls (a ^u ^k))
(concepts ((c ^id ?x) :elements ((a ^id ?x ^x ?v)) :veracity 0.0))
(skills
  ((s0 ?r) :elements ((a ^id ?r ^x ?v)) :control ((a ^id ?r ^u (* -1.0 ?v))) :target ((c ^id ?r)))
  ((s1 ?r) :elements ((a ^id ?r ^x ?v)) :control ((a ^id ?r ^u (* -2.0 ?v))) :target ((c ^id ?r)))
  MORE)
(processes ((p ?r) :elements ((a ^id ?r ^x ?v ^u ?u ^y ?y)) :changes ((a ^id ?r ^y (* ?u -1.0)))))
"""
# a skill whose control lands on every a's u (A1's and A2's, one run), beside the skills landing on
# A1's only: sets of columns that overlap
OVERLAP = """
  ((s2 ?r) :elements ((a ^id ?o ^x ?v)) :control ((a ^id ?o ^u (* -3.0 ?v))) :target ((c ^id ?r)))
"""


@pytest.mark.parametrize("overlap", [False, True], ids=["grouped", "overlapping"])
def test_a_batch_s_step_sums_negative_zeros_as_the_general_step_does(overlap: bool) -> None:
    text = ZEROS.replace("MORE", OVERLAP if overlap else "")
    plan = "(s0 A1) (s1 A1)" + (" (s2 A1)" if overlap else "")
    scene = "(a ^id A1 ^x 0.0 ^u 0.0 ^k 0.0 ^y -0.0) (a ^id A2 ^x 0.0 ^u 0.0 ^k 0.0 ^y 0.0)"
    interp, g = grounding(text, scene, plan)
    stp = stp_source(g)
    # where the columns some controls land on overlap without being the same, a whole array
    assert ("tot = _zl(w)" in stp) is overlap
    n = len(g.intentions)
    include = np.array([[1.0] * n, [0.0] * n, [1.0, 0.0] + [1.0] * (n - 2)])
    fast, slow = both_ways(g, include, interp.threshold)
    for name in ("wc", "next"):
        assert bits(getattr(fast, name), g) == bits(getattr(slow, name), g), name
    assert np.array_equal(fast.applicable, slow.applicable)  # type: ignore[attr-defined]  # a Step
    col = g.sources["a"].numbers["u"][0]  # A1's
    assert [math.copysign(1.0, x) for x in fast.wc[:, col]] == [1.0, 1.0, 1.0]  # type: ignore[attr-defined]  # a Step
    ycol = g.sources["a"].numbers["y"][0]
    assert math.copysign(1.0, float(fast.wc[0, ycol])) == -1.0  # type: ignore[attr-defined]  # the percept as it is


def test_a_batch_of_plans_of_different_lengths_stops_each_on_its_goals() -> None:
    # whether a goal is left is read off the achievements waiting; what is pending at the end only
    # for the rows that end
    from pug_agent.motives import Ledger
    from pug_agent.planning.rollout import BatchEvaluator, Budget, InterpreterEvaluator

    interp = Interpreter(load(ROBOT2D))
    percepts = read_percepts(TABLE1)
    full = tuple(parse_intentions(PLAN))
    plans = [full, full[:2], full[1:2], ()]
    until = [("robot-at", ("R1", "O3"))]
    args = (percepts, Ledger(), plans, 200, until, Budget(200, 10**6))
    got = BatchEvaluator(interp, min_batch=1).rollouts(*args)
    want = InterpreterEvaluator(interp).rollouts(*args)
    assert [r.steps for r in got] == [r.steps for r in want]
    assert len({r.steps for r in got}) > 1  # some stop sooner than others
    assert [(r.utility, r.pending) for r in got] == [(r.utility, r.pending) for r in want]
