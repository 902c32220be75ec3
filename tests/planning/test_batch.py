"""Batched rollouts on the columnar backend agree with the scalar backend's, plan after plan."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pug_agent.compiler.ground import Unsupported
from pug_agent.cycle import Interpreter, columnar_backend
from pug_agent.knowledge import load, loads, parse_percepts, read_percepts
from pug_agent.motives import Ledger
from pug_agent.planning.rollout import BatchEvaluator, Budget, InterpreterEvaluator
from pug_agent.skills import parse_intentions

from ..conftest import KNOWLEDGE, TABLE1
from .scenes import scene

PLANS = [
    "",
    "(move-to R1 O3) (turn-to R1 O3)",
    "(move-to R1 O3) (turn-to R1 O3) (avoid-on-left R1 O1)",
    "(move-to R1 O3) (turn-to R1 O3) (avoid-on-left R1 O1) (avoid-on-right R1 O2)",
    "(turn-to R1 O1) (move-to R1 O2)",
    "(avoid-on-right R1 O3) (move-to R1 O1)",
]


def _compare(interp, percepts, plans, horizon=250, ledger=None, until=None, min_batch=1, ev=None):  # type: ignore[no-untyped-def]
    ps = [tuple(parse_intentions(t)) for t in plans]
    ledger = ledger or Ledger()
    a = InterpreterEvaluator(interp).rollouts(percepts, ledger, ps, horizon, until, Budget(60, 10**8).start())
    ev = ev or BatchEvaluator(interp, min_batch=min_batch)
    b = ev.rollouts(percepts, ledger, ps, horizon, until, Budget(60, 10**8).start())
    assert ev.fallbacks == 0, ev.last_unsupported
    for x, y in zip(a, b, strict=True):
        assert x.plan == y.plan
        assert x.utility == y.utility
        assert x.steps == y.steps
        assert x.negative.keys() == y.negative.keys()
        for k in x.negative:
            assert x.negative[k][0] == y.negative[k][0]
            assert x.negative[k][1] == pytest.approx(y.negative[k][1])
        assert x.pending == y.pending
        assert x.applicable == y.applicable
        assert x.stopped == y.stopped
        assert x.final_ledger.paid == y.final_ledger.paid
        for e, f in zip(x.final_percepts, y.final_percepts, strict=True):
            assert e.key == f.key
            for k, v in e.attrs.items():
                if isinstance(v, float):
                    assert f.attrs[k] == pytest.approx(v, abs=1e-9)
                else:
                    assert f.attrs[k] == v


def test_figure1_candidates_agree(robot_kb) -> None:  # type: ignore[no-untyped-def]
    _compare(Interpreter(robot_kb), read_percepts(TABLE1), PLANS)


def test_figure1_candidates_agree_as_generated_scalar_rollouts(robot_kb) -> None:  # type: ignore[no-untyped-def]
    interp = Interpreter(robot_kb)
    ev = BatchEvaluator(interp, min_batch=10**9)  # every call one plan after another, generated
    _compare(interp, read_percepts(TABLE1), PLANS, ev=ev)
    assert ev.small == 1 and ev.careful == 0


def test_a_prepared_pool_is_grounded_once_and_grows_with_what_plans_add(robot_kb) -> None:  # type: ignore[no-untyped-def]
    interp = Interpreter(robot_kb)
    percepts = read_percepts(TABLE1)
    ev = BatchEvaluator(interp)
    ev.prepare(percepts, parse_intentions("(move-to R1 O3) (turn-to R1 O3) (avoid-on-left R1 O1)"))
    _compare(interp, percepts, PLANS[:4], ev=ev)
    assert ev.groundings == 1
    _compare(interp, percepts, PLANS[1:3], ev=ev)  # intentions of the pool only: the same grounding
    assert ev.groundings == 1
    _compare(interp, percepts, PLANS, ev=ev)  # two plans hold intentions outside it
    assert ev.groundings == 2
    _compare(interp, percepts, PLANS[4:], ev=ev)
    assert ev.groundings == 2
    _compare(interp, scene([("T", "target", 2.0, 0.0)]), [""], ev=ev)  # other percepts: their own
    assert ev.groundings == 3


def test_a_scene_too_large_to_write_out_is_batched_on_the_columnar_backend(robot_kb) -> None:  # type: ignore[no-untyped-def]
    from pug_agent.compiler import pyrollout

    interp = Interpreter(robot_kb)
    objects = [(f"O{k}", "obstacle", 1.0 + 0.2 * k, (-1.0) ** k) for k in range(60)] + [
        ("O99", "target", 3.0, 0.0)
    ]
    percepts = scene(objects)
    ev = BatchEvaluator(interp, min_batch=10**9)
    plans = ["(move-to R1 O99) (turn-to R1 O99)", "(move-to R1 O99) (turn-to R1 O99) (avoid-on-left R1 O1)"]
    _compare(interp, percepts, plans, horizon=30, ev=ev)
    assert ev.small == 0 and ev.fallbacks == 0  # one columnar batch, not 60-object code written out
    g = columnar_backend(robot_kb).ground(percepts, [], steps=True)
    assert not pyrollout.fits(g)
    small = columnar_backend(robot_kb).ground(read_percepts(TABLE1), [], steps=True)
    assert pyrollout.fits(small)


def test_a_motion_plan_grounds_its_rounds_once(robot_kb) -> None:  # type: ignore[no-untyped-def]
    from pug_agent.planning.motion import plan_motion

    interp = Interpreter(robot_kb)
    percepts = read_percepts(TABLE1)
    ev = BatchEvaluator(interp)
    got = plan_motion(interp, percepts, evaluator=ev)
    want = plan_motion(interp, percepts, evaluator=InterpreterEvaluator(interp))
    assert got.intentions == want.intentions and got.utility == want.utility
    assert got.simulated_steps == want.simulated_steps and got.candidates_considered == 9
    assert ev.groundings == 1 and ev.small >= 3  # three rounds, one grounding


def test_agree_with_a_paid_ledger_and_a_focus(robot_kb) -> None:  # type: ignore[no-untyped-def]
    interp = Interpreter(robot_kb)
    index = next(m.index for m in interp.utilities.motives if m.achievement)
    paid = Ledger({(index, ("robot-at", ("R1", "O3")))})
    _compare(interp, read_percepts(TABLE1), PLANS[1:4], horizon=60, ledger=paid)
    _compare(interp, read_percepts(TABLE1), PLANS[1:4], until=set())


def test_agree_on_a_crowded_scene(robot_kb) -> None:  # type: ignore[no-untyped-def]
    objects = [(f"O{i}", "obstacle", 1.0 + i, (-1) ** i * 0.3) for i in range(1, 6)]
    objects.append(("O9", "target", 7.0, 0.5))
    plans = [
        "(move-to R1 O9) (turn-to R1 O9) " + " ".join(f"(avoid-on-left R1 O{i})" for i in range(1, k))
        for k in range(1, 6)
    ]
    _compare(Interpreter(robot_kb), scene(objects), plans, horizon=120)


def test_agree_on_errands_with_a_process_that_changes_the_agent() -> None:
    interp = Interpreter(load([KNOWLEDGE / "robot2d", KNOWLEDGE / "errands"]))
    p = read_percepts(KNOWLEDGE / "errands" / "scenes" / "deliver.percepts.lisp")
    _compare(
        interp,
        p,
        [
            "(move-to R1 P) (turn-to R1 P)",
            "(move-to R1 D) (turn-to R1 D)",
            "(move-to R1 P) (turn-to R1 P) (move-to R1 D) (turn-to R1 D)",
        ],
    )


def test_threshold_matters_to_both(robot_kb) -> None:  # type: ignore[no-untyped-def]
    _compare(Interpreter(robot_kb, threshold=0.8), read_percepts(TABLE1), PLANS[1:4])


def test_batch_is_vectorised_over_candidates(robot_kb) -> None:  # type: ignore[no-untyped-def]
    interp = Interpreter(robot_kb)
    full = parse_intentions(PLANS[3])
    backend = columnar_backend(robot_kb)
    g = backend.ground(read_percepts(TABLE1), full, steps=True)
    include = np.ones((5, len(full)))
    include[1:, 2:] = 0.0  # four copies of the straight plan
    out = backend.rollouts(g, include, 250, Ledger(), None, interp.threshold)
    assert out["total"][0] == 10.0
    assert np.all(out["total"][1:] == out["total"][1])
    assert out["total"][1] < 0.0


def test_what_cannot_be_grounded_falls_back_to_the_interpreter() -> None:
    kb = loads(
        """
        (controls (agent ^speed))
        (concepts ((near ^id (?a ?b)) :elements ((agent ^id ?a) (thing ^id ?b ^d ?d))
                   :veracity (- 1.0 ?d)))
        (motives ((near ^id (?a ?b)) :conditions ((agent ^id ?a) (thing ^id ?b ^d ?d))
                  :utility (cond ((< ?d 0.1) 1.0) (t 0.0)) :type achievement))
        (skills ((go ?a ?b) :elements ((agent ^id ?a) (thing ^id ?b))
                 :control ((agent ^id ?a ^speed (* 0.1 $mismatch))) :target ((near ^id (?a ?b)))))
        (processes ((step ?a ?b) :elements ((agent ^id ?a ^speed ?s) (thing ^id ?b ^d ?d))
                    :changes ((thing ^id ?b ^d (- ?s)))))
        """
    )
    interp = Interpreter(kb)
    percepts = parse_percepts("(agent ^id A) (thing ^id B ^d 0.9)")  # no ^speed yet
    with pytest.raises(Unsupported, match="speed"):
        columnar_backend(interp.kb).ground(percepts, parse_intentions("(go A B)"), steps=True)
    ev = BatchEvaluator(interp, min_batch=1)
    plans = [tuple(parse_intentions("(go A B)"))]
    got = ev.rollouts(percepts, Ledger(), plans, 100, None, Budget(10, 10**6).start())
    want = InterpreterEvaluator(interp).rollouts(
        percepts, Ledger(), plans, 100, None, Budget(10, 10**6).start()
    )
    assert ev.fallbacks == 1
    assert got[0].utility == want[0].utility == 1.0
    assert got[0].steps == want[0].steps


def test_a_generated_rollout_whose_code_raises_is_simulated_on_the_columnar_backend() -> None:
    # a veracity that overflows once the thing is far enough: the reference fails that match (a
    # diagnostic), the generated code raises (its finiteness check), the columnar backend drops it
    kb = loads(
        """
        (controls (agent ^speed))
        (concepts ((near ^id (?a ?b)) :elements ((agent ^id ?a) (thing ^id ?b ^d ?d))
                   :veracity (- 1.0 (* ?d 1e300 1e300 ?d))))
        (motives ((near ^id (?a ?b)) :conditions ((agent ^id ?a) (thing ^id ?b ^d ?d))
                  :utility (cond ((< ?d 0.5) 1.0) (t -1.0)) :type maintenance))
        (skills ((go ?a ?b) :elements ((agent ^id ?a) (thing ^id ?b))
                 :control ((agent ^id ?a ^speed (* 0.1 $mismatch))) :target ((near ^id (?a ?b)))))
        (processes ((step ?a ?b) :elements ((agent ^id ?a ^speed ?s) (thing ^id ?b ^d ?d))
                    :changes ((thing ^id ?b ^d (- ?s)))))
        """
    )
    interp = Interpreter(kb)
    percepts = parse_percepts("(agent ^id A ^speed 0.0) (thing ^id B ^d 0.9)")
    ev = BatchEvaluator(interp, min_batch=10**9)
    plans = [tuple(parse_intentions("(go A B)")), ()]
    got = ev.rollouts(percepts, Ledger(), plans, 20, None, Budget(10, 10**6).start())
    one = InterpreterEvaluator(interp)
    want = one.rollouts(percepts, Ledger(), plans, 20, None, Budget(10, 10**6).start())
    assert ev.careful == 1 and ev.fallbacks == 0  # the plan with (go A B) reads the veracity; () does not
    for x, y in zip(want, got, strict=True):
        assert (x.utility, x.steps, x.negative) == (y.utility, y.steps, y.negative)
        assert x.applicable == y.applicable
        assert [e.attrs for e in x.final_percepts] == [e.attrs for e in y.final_percepts]


LAYERED = """
(controls (agent ^speed))
(concepts
  ((close ^id (?a ?b) ^d ?d) :elements ((agent ^id ?a) (thing ^id ?b ^d ?d)) :veracity (- 1.0 (/ ?d 5.0)))
  ((close ^id (?a ?b) ^d ?d) :elements ((agent ^id ?a) (thing ^id ?b ^d ?d ^bonus ?x))
   :veracity (- (+ 1.0 (* 0.1 ?x)) (/ ?d 4.0)))
  ((calm ^id ?a ^d ?d) :elements ((agent ^id ?a) (close ^id (?a ?b) ^d ?d ^veracity ?v))
   :tests ((> ?v 0.2)) :veracity (- 1.0 (/ ?d 5.0)))
  ((pair ^id (?b ?c)) :elements ((thing ^id ?b ^bonus ?x ^d ?d) (thing ^id ?c ^bonus ?x))
   :tests ((< ?d 2.0)) :veracity 1.0))
(motives
  ((pair ^id (?b ?c)) :conditions ((pair ^id (?b ?c))) :utility -0.5 :type maintenance)
  ((calm ^id ?a) :conditions ((agent ^id ?a) (calm ^id ?a ^d ?d))
   :utility (cond ((< ?d 1.5) -1.0) (t 0.0)) :type maintenance)
  ((close ^id (?a ?b)) :conditions ((agent ^id ?a) (thing ^id ?b ^d ?d))
   :utility (cond ((< ?d 0.5) 5.0) (t 0.0)) :type achievement))
(skills
  ((go ?a ?b) :elements ((agent ^id ?a) (thing ^id ?b))
   :control ((agent ^id ?a ^speed (* 0.2 $mismatch))) :target ((close ^id (?a ?b)))))
(processes
  ((approach ?a ?b) :elements ((agent ^id ?a ^speed ?s) (thing ^id ?b ^d ?d))
   :changes ((thing ^id ?b ^d (- ?s)))))
"""


@pytest.mark.parametrize("threshold", [0.3, 0.5, 0.7])
def test_agree_on_beliefs_built_on_beliefs(threshold: float) -> None:
    # two rules for one predicate, a concept over held beliefs with ^veracity, a motive on it
    interp = Interpreter(loads(LAYERED), threshold)
    percepts = parse_percepts(
        "(agent ^id A ^speed 0.0) (thing ^id B ^d 3.0 ^bonus 1.0) (thing ^id C ^d 4.0)"
        " (thing ^id D ^d 5 ^bonus 1.0)"
    )
    g = columnar_backend(interp.kb).ground(percepts, parse_intentions("(go A B) (go A C)"), steps=True)
    members = [m for level in g.concepts for run in level for m in run.members]
    members += [m for run in g.motives for m in run.members]
    assert any(not inst.unique for inst in g.instances.values())  # several matches give one instance
    assert any(m.held for m in members)  # a rule reads held beliefs
    assert any(m.equal for m in members)  # a numeric join
    _compare(interp, percepts, ["", "(go A B)", "(go A C)", "(go A B) (go A C)"], horizon=80)


_coord = st.floats(min_value=-6.0, max_value=6.0, allow_nan=False)


_ROBOT: list[Interpreter] = []


@settings(max_examples=25, deadline=None, derandomize=True)
@given(
    obstacles=st.lists(st.tuples(_coord, _coord), min_size=0, max_size=4),
    goal=st.tuples(_coord, _coord),
    avoid=st.lists(
        st.tuples(st.sampled_from(["avoid-on-left", "avoid-on-right"]), st.integers(1, 4)), max_size=3
    ),
)
def test_agree_on_random_scenes(obstacles, goal, avoid) -> None:  # type: ignore[no-untyped-def]
    # repeated intentions included: the interpreter sums their controls, and so must the batch
    if not _ROBOT:
        _ROBOT.append(Interpreter(load(KNOWLEDGE / "robot2d")))
    objects = [(f"O{i + 1}", "obstacle", x, y) for i, (x, y) in enumerate(obstacles)]
    objects.append(("T", "target", goal[0] + 0.01, goal[1]))  # never exactly at the robot
    ids = {o[0] for o in objects}
    extra = " ".join(f"({s} R1 O{k})" for s, k in avoid if f"O{k}" in ids)
    plans = ["(move-to R1 T) (turn-to R1 T)", f"(move-to R1 T) (turn-to R1 T) {extra}", extra]
    _compare(_ROBOT[0], scene(objects), plans, horizon=60)


def test_repeated_intentions_count_twice(robot_kb) -> None:  # type: ignore[no-untyped-def]
    _compare(
        Interpreter(robot_kb), read_percepts(TABLE1), ["(turn-to R1 O2) (turn-to R1 O2) (move-to R1 O3)"]
    )


def test_agree_on_giving_up(robot_kb) -> None:  # type: ignore[no-untyped-def]
    interp = Interpreter(robot_kb)
    ps = [tuple(parse_intentions(t)) for t in PLANS[1:4]]
    near = ("approaching", ("R1", "O1"))
    floors = [(near, -40.0), (("approaching", ("R1", "O2")), -100.0), None]
    args = (read_percepts(TABLE1), Ledger(), ps, 250, None)
    a = InterpreterEvaluator(interp).rollouts(*args, Budget(60, 10**8), 1.0, floors)
    b = BatchEvaluator(interp, min_batch=1).rollouts(*args, Budget(60, 10**8), 1.0, floors)
    assert [r.stopped for r in a] == [r.stopped for r in b] == ["gave up", "gave up", "goals"]
    assert [r.steps for r in a] == [r.steps for r in b]
    assert [r.utility for r in a] == [r.utility for r in b]


def test_agree_on_a_large_batch(robot_kb) -> None:  # type: ignore[no-untyped-def]
    # more candidates than a few: the per-step arrays have many rows
    plans = (PLANS * 3)[:13]
    _compare(Interpreter(robot_kb), read_percepts(TABLE1), plans, horizon=120)


def test_agree_on_errands_in_a_large_batch() -> None:
    interp = Interpreter(load([KNOWLEDGE / "robot2d", KNOWLEDGE / "errands"]))
    p = read_percepts(KNOWLEDGE / "errands" / "scenes" / "deliver.percepts.lisp")
    plans = ["", "(move-to R1 P) (turn-to R1 P)", "(move-to R1 D) (turn-to R1 D)"] * 4
    plans.append("(move-to R1 P) (turn-to R1 P) (move-to R1 D) (turn-to R1 D)")
    _compare(interp, p, plans)


SUMMED = """
(controls (agent ^speed))
(concepts
  ((close ^id (?a ?b)) :elements ((agent ^id ?a) (thing ^id ?b ^d ?d)) :veracity (- 1.0 (/ ?d 5.0))))
(motives
  ((close ^id (?a ?b)) :conditions ((agent ^id ?a) (thing ^id ?b ^d ?d))
   :utility (cond ((< ?d 0.5) 5.0) (t 0.0)) :type achievement)
  ((far ^id ?a) :conditions ((agent ^id ?a ^odo ?o)) :utility (cond ((> ?o 2.0) -1.0) (t 0.0))
   :type maintenance))
(skills
  ((go ?a ?b) :elements ((agent ^id ?a) (thing ^id ?b))
   :control ((agent ^id ?a ^speed (* 0.2 $mismatch))) :target ((close ^id (?a ?b)))))
(processes
  ((approach ?a ?b) :elements ((agent ^id ?a ^speed ?s) (thing ^id ?b ^d ?d))
   :changes ((thing ^id ?b ^d (- ?s)) (agent ^id ?a ^odo (* 0.1 ?s)))))
"""


def test_agree_when_several_matches_change_one_attribute() -> None:
    # three matches add to the agent's ^odo each step: the processes' changes are summed one
    # process after another, not in one product
    interp = Interpreter(loads(SUMMED))
    percepts = parse_percepts(
        "(agent ^id A ^speed 0.0 ^odo 0.0) (thing ^id B ^d 3.0) (thing ^id C ^d 4.0) (thing ^id D ^d 2.5)"
    )
    g = columnar_backend(interp.kb).ground(percepts, parse_intentions("(go A B) (go A C)"), steps=True)
    targets = np.concatenate([c for per_member in g.change_cols for outs in per_member for c in outs])
    assert np.bincount(targets[targets >= 0]).max() == 3  # the agent's ^odo, from three matches
    _compare(interp, percepts, ["", "(go A B)", "(go A C)", "(go A B) (go A C)"], horizon=80)


def test_robot_knowledge_takes_the_shared_paths(robot_kb) -> None:  # type: ignore[no-untyped-def]
    # what the agreement tests above cover on this knowledge: every concept in one level, on one
    # join with one kernel; both processes on one join
    g = columnar_backend(robot_kb).ground(read_percepts(TABLE1), parse_intentions(PLANS[3]), steps=True)
    assert len(g.concepts) == 1 and len(g.concepts[0]) == 1
    assert len(g.concepts[0][0].members) == len(robot_kb.concepts)
    assert len(g.processes) == 1 and len(g.processes[0].members) == 2
