"""Choices the paper leaves open, as recorded in docs/semantics.md; one test each."""

from __future__ import annotations

import pytest

from pug_agent.cycle import Interpreter
from pug_agent.knowledge import loads, parse_percepts
from pug_agent.skills import parse_intentions

THINGS = parse_percepts(
    """
    (thing ^id A ^size 4.0 ^kind big)
    (thing ^id B ^size 0.0 ^kind small)
    """
)


def test_veracity_is_clamped_to_0_1() -> None:
    kb = loads("(concepts ((big ^id ?x) :elements ((thing ^id ?x ^size ?s)) :veracity (- ?s 1.0)))")
    state = Interpreter(kb).infer(THINGS)
    assert state.veracity(("big", "A")) == 1.0  # 3.0 clamped
    assert state.veracity(("big", "B")) == 0.0  # -1.0 clamped


def test_one_instance_from_several_matches_takes_the_highest_veracity() -> None:
    kb = loads(
        """
        (concepts
          ((any-big ^id world ^size ?s)
           :elements ((thing ^id ?x ^size ?s))
           :veracity (/ ?s 4.0)))
        """
    )
    state = Interpreter(kb).infer(THINGS)
    inst = state.instances[("any-big", "world")]
    assert inst.veracity == 1.0 and inst.attrs == {"size": 4.0}  # attributes from the winning match


def test_a_failing_expression_skips_that_match_and_is_reported() -> None:
    text = "(concepts ((inv ^id ?x) :elements ((thing ^id ?x ^size ?s)) :veracity (/ 1.0 ?s)))"
    state = Interpreter(loads(text)).infer(THINGS)
    assert state.veracity(("inv", "A")) == 0.25
    assert ("inv", "B") not in state.instances
    (d,) = state.diagnostics
    assert d.where == f"<string>:1:{text.index('(/ 1.0') + 1}"  # the expression that failed
    assert "division by zero" in d.message


def test_comparing_a_name_with_a_number_is_an_evaluation_error_not_a_crash() -> None:
    kb = loads(
        "(concepts ((odd ^id ?x) :elements ((thing ^id ?x ^kind ?k)) :tests ((> ?k 1)) :veracity 1.0))"
    )
    state = Interpreter(kb).infer(THINGS)
    assert not state.instances and len(state.diagnostics) == 2


SKILLS = """
(controls (thing ^push))
(concepts ((moved ^id ?x) :elements ((thing ^id ?x ^size ?s)) :veracity (/ ?s 8.0)))
(skills
  ((push ?x)
   :elements ((thing ^id ?x))
   :control  ((thing ^id ?x ^push (* 2.0 $mismatch)))
   :target   ((moved ^id ?x)))
  ((nudge-all ?x)
   :elements ((thing ^id ?x) (thing ^id ?y ^size ?s))
   :control  ((thing ^id ?x ^push 1.0))
   :target   ((absent ^id ?x))))
"""


def test_a_target_never_inferred_has_veracity_0_so_mismatch_1() -> None:
    r = Interpreter(loads(SKILLS)).cycle(THINGS, parse_intentions("(nudge-all A)"))
    (i,) = r.intentions
    assert i.activation == 1.0


def test_an_intention_with_several_matches_sums_their_controls() -> None:
    r = Interpreter(loads(SKILLS)).cycle(THINGS, parse_intentions("(nudge-all A)"))
    assert r.controls[("thing", "A")]["push"] == 2.0  # one per thing matched by ?y
    assert r.controls[("thing", "B")]["push"] == 0.0  # declared, set by nobody


def test_controls_of_several_intentions_add_up() -> None:
    r = Interpreter(loads(SKILLS)).cycle(THINGS, parse_intentions("(push A) (push A) (nudge-all A)"))
    assert r.controls[("thing", "A")]["push"] == pytest.approx(2 * 2.0 * 0.5 + 2.0)


def test_inapplicable_intention_contributes_nothing_but_reports_its_mismatch() -> None:
    r = Interpreter(loads(SKILLS)).cycle(THINGS, parse_intentions("(push C)"))
    (i,) = r.intentions
    assert not i.applicable and i.activation == 1.0
    assert all(v == 0.0 for c in r.controls.values() for v in c.values())


LIMITED = """
(controls (thing ^push (-1 1.5)))
(concepts ((moved ^id ?x) :elements ((thing ^id ?x ^size ?s)) :veracity (/ ?s 8.0)))
(skills
  ((push ?x)
   :elements ((thing ^id ?x))
   :control  ((thing ^id ?x ^push (* 4.0 $mismatch)))
   :target   ((moved ^id ?x)))
  ((pull ?x)
   :elements ((thing ^id ?x))
   :control  ((thing ^id ?x ^push (* -4.0 $mismatch)))
   :target   ((moved ^id ?x))))
(processes
  ((pushed ?x)
   :elements ((thing ^id ?x ^push ?p ^size ?s))
   :changes  ((thing ^id ?x ^size ?p))))
"""


@pytest.mark.parametrize("backend", ["scalar", "columnar"])
def test_a_control_limit_bounds_the_sum_not_each_intention(backend: str) -> None:
    # A at size 4: mismatch 0.5, so push contributes 2 and pull -2; the sum 2 - 2 - 2 = -2 is held at
    # -1 (limiting each contribution first would give 1.5 - 1 - 1 = -0.5)
    interp = Interpreter(loads(LIMITED), backend=backend)
    r = interp.cycle(THINGS, parse_intentions("(push A) (pull A) (pull A)"))
    assert [i.controls[("thing", "A")]["push"] for i in r.intentions] == [2.0, -2.0, -2.0]
    assert r.controls[("thing", "A")]["push"] == -1.0
    r = interp.cycle(THINGS, parse_intentions("(push A) (push A) (pull B)"))
    assert r.controls[("thing", "A")]["push"] == 1.5  # 2 + 2
    assert r.controls[("thing", "B")]["push"] == -1.0  # B at size 0: mismatch 1, -4


@pytest.mark.parametrize("backend", ["scalar", "columnar"])
def test_predictions_and_mental_simulation_see_the_limited_controls(backend: str) -> None:
    interp = Interpreter(loads(LIMITED), backend=backend)
    steps = interp.simulate(THINGS, parse_intentions("(push A) (push A)"), 2)
    a0, a1 = ({e.id: e for e in s.next_percepts}["A"] for s in steps)
    assert a0.attrs["push"] == 1.5 and a0.attrs["size"] == 4.0 + 1.5  # predicted from the limited push
    assert steps[0].changes[("thing", "A")] == {"size": 1.5}
    # one cycle on: mismatch 1 - 5.5 / 8, two pushes of 1.25 each, 2.5 held at 1.5 again
    assert a1.attrs["size"] == 5.5 + 1.5
    _, changes, _ = interp.project(interp.infer(THINGS), {("thing", "A"): {"push": 1.0}})
    assert changes[("thing", "A")] == {"size": 1.0}  # controls given to project are taken as they are


PROCS = """
(processes
  ((grow ?x)
   :elements ((thing ^id ?x ^size ?s))
   :changes  ((thing ^id ?x ^size 1.0 ^age 1.0)
              (ghost ^id ?x ^size 5.0))))
"""


def test_a_change_to_a_missing_attribute_starts_from_0() -> None:
    r = Interpreter(loads(PROCS)).cycle(THINGS, [])
    a = next(e for e in r.next_percepts if e.id == "A")
    assert a.attrs["size"] == 5.0 and a.attrs["age"] == 1.0


def test_a_change_to_an_entity_not_perceived_is_predicted_but_not_applied() -> None:
    r = Interpreter(loads(PROCS)).cycle(THINGS, [])
    assert r.changes[("ghost", "A")] == {"size": 5.0}
    assert {e.type for e in r.next_percepts} == {"thing"}


def test_one_motive_matching_one_instance_twice_counts_its_best_match() -> None:
    kb = loads(
        """
        (motives
          ((rich ^id world)
           :conditions ((thing ^id ?x ^size ?s))
           :utility    ?s
           :type       maintenance))
        """
    )
    r = Interpreter(kb).cycle(THINGS, [])
    assert r.utility(("rich", "world")) == 4.0
