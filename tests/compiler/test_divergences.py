"""Where the old interpreter and the old numpy batch disagreed: one answer, on every backend.

- ``(min e)`` with one argument is ``e`` (the interpreter raised on every match; the batch gave e);
- ``(and)`` is true and ``(or)`` false (the batch raised IndexError);
- a number that is not finite is never a value: the operation that makes one (here an
  overflowing product) fails that match, with a diagnostic at its location, so nothing
  downstream (``not``, a comparison) sees NaN (the interpreter gave 0.0, the batch 0.91).
"""

from __future__ import annotations

import pytest

from pug_agent.knowledge import loads, parse_percepts

from .backends import BACKENDS, Runner

ONE_ARG_MIN = """
(concepts ((small ^id ?x) :elements ((thing ^id ?x ^e ?e)) :veracity (min ?e)))
(motives ((rich ^id ?x) :conditions ((thing ^id ?x ^e ?e)) :utility (min (* 2.2 ?e)) :type maintenance))
"""
EMPTY_LOGIC = """
(concepts ((any ^id ?x) :elements ((thing ^id ?x)) :tests ((and)) :veracity 1.0)
          ((none ^id ?x) :elements ((thing ^id ?x)) :tests ((or)) :veracity 1.0))
"""
NAN_THROUGH_NOT = """
(concepts ((odd ^id ?x) :elements ((thing ^id ?x ^e ?e))
           :veracity (cond ((not (< (- (* ?e ?e) (* ?e ?e)) 1.0)) 0.91) (t 0.5))))
"""
THINGS = parse_percepts("(thing ^id A ^e 0.8) (thing ^id B ^e 1e200)")


@pytest.mark.parametrize("runner", BACKENDS)
def test_min_of_one_argument_is_that_argument(runner: Runner) -> None:
    r = runner(loads(ONE_ARG_MIN)).cycle(THINGS[:1], [])
    assert r.state.veracity(("small", "A")) == 0.8
    assert r.utility(("rich", "A")) == pytest.approx(1.76)
    assert not r.diagnostics


@pytest.mark.parametrize("runner", BACKENDS)
def test_empty_and_holds_empty_or_does_not(runner: Runner) -> None:
    r = runner(loads(EMPTY_LOGIC)).cycle(THINGS, [])
    assert r.state.veracity(("any", "A")) == 1.0 and r.state.veracity(("any", "B")) == 1.0
    assert ("none", "A") not in r.state.instances
    assert not r.diagnostics


@pytest.mark.parametrize("runner", BACKENDS)
def test_an_overflow_fails_its_match_before_nan_can_reach_not(runner: Runner) -> None:
    text = NAN_THROUGH_NOT
    r = runner(loads(text)).cycle(THINGS, [])
    assert r.state.veracity(("odd", "A")) == 0.5  # (not (< 0 1)) is false
    assert ("odd", "B") not in r.state.instances  # 1e200 * 1e200 overflows: no veracity at all
    (d,) = r.diagnostics
    line = text.splitlines()[2]
    assert d.where == f"<string>:3:{line.index('(* ?e ?e)') + 1}"
    assert d.message == "concept odd: the result of '*' is not a finite number (overflow)"
