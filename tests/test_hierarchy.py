"""Composite skills: parts in sequence or in parallel, checked at load time, run by the cycle,
planned, explained, executed live and monitored (knowledge/delivery)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import pytest

from pug_agent.cycle import Interpreter
from pug_agent.errors import ErrorList
from pug_agent.hierarchy import leaves, place, progress
from pug_agent.knowledge import load, loads, read_percepts
from pug_agent.memory import Entity
from pug_agent.motives import Ledger
from pug_agent.pid import Memory, Track
from pug_agent.planning.motion import plan_motion
from pug_agent.planning.rollout import BatchEvaluator, Budget, InterpreterEvaluator
from pug_agent.planning.task import plan_task
from pug_agent.skills import Intention, IntentionResult
from pug_sim.closed_loop import LoopOptions, run_closed_loop
from pug_sim.faults import Fault
from pug_sim.world import load_world

from .conftest import KNOWLEDGE
from .test_pid import live_run

DELIVERY = [KNOWLEDGE / "robot2d", KNOWLEDGE / "delivery"]
OFFICE = KNOWLEDGE / "delivery" / "scenes" / "office.percepts.lisp"
OFFICE_WORLD = KNOWLEDGE / "delivery" / "scenes" / "office.world.lisp"
DELIVER = Intention("deliver", ("R1", "P", "S", "D"))
DELIVERED = ("delivered", ("R1", "P", "S", "D"))


@pytest.fixture(scope="module")
def interp() -> Interpreter:
    return Interpreter(load(DELIVERY))


def under_way(r: IntentionResult) -> list[str]:
    return [place(path, r) for path, _ in leaves(r)]


def run(interp: Interpreter, intentions: Sequence[Intention], steps: int) -> list[list[IntentionResult]]:
    return [r.intentions for r in interp.simulate(read_percepts(OFFICE), intentions, steps)]


# ----------------------------------------------------------------------------- loading


ROBOT = """
(controls (robot ^move-rate ^turn-rate))
(concepts ((near ^id (?r ?o)) :elements ((robot ^id ?r) (object ^id ?o ^distance ?d))
           :veracity (- 1.0 (/ ?d 10.0))))
(skills
  ((go ?r ?o) :elements ((robot ^id ?r) (object ^id ?o)) :control ((robot ^id ?r ^move-rate 0.1))
   :target ((near ^id (?r ?o))))
  ((wander ?r) :elements ((robot ^id ?r) (object ^id ?o)) :control ((robot ^id ?r ^turn-rate 1.0))
   :target ((near ^id (?r ?o)))))
"""


@pytest.mark.parametrize(
    ("skill", "message", "where"),
    [
        ("((c ?r ?o) :sequence ((fly ?r ?o)) :target ((near ^id (?r ?o))))", "no skill named 'fly'", "(fly"),
        ("((c ?r ?o) :sequence ((go ?r)) :target ((near ^id (?r ?o))))", "takes 2 argument(s)", "(go ?r)"),
        ("((c ?r ?o) :sequence ((go ?r ?x)) :target ((near ^id (?r ?o))))", "?x is not an argument", "?x"),
        ("((c ?r ?o) :sequence ((c ?r ?o)) :target ((near ^id (?r ?o))))", "is a part of itself (c > c)",
         "(c ?r ?o))"),
        ("((c ?r ?o) :sequence ((go ?r ?o)) :parallel ((go ?r ?o)) :target ((near ^id (?r ?o))))",
         "not both", "((go ?r ?o)) :target"),
        ("((c ?r ?o) :elements ((robot ^id ?r)) :sequence ((go ?r ?o)) :target ((near ^id (?r ?o))))",
         "a composite skill has no :elements", "((robot ^id ?r)) :seq"),
        ("((c ?r ?o) :parallel ((go ?r ?o) (wander ?r)) :target ((near ^id (?r ?o))))",
         "the :target of wander is named by its arguments", "(wander ?r)"),
        ("((c ?r ?o) :sequence () :target ((near ^id (?r ?o))))", "expected a list of parts", "()"),
    ],
)
def test_a_composite_skill_s_mistakes_are_load_errors_at_their_place(
    skill: str, message: str, where: str
) -> None:
    text = ROBOT + f"(skills {skill})"
    with pytest.raises(ErrorList) as got:
        loads(text, "kb.lisp")
    errors = [e for e in got.value.errors if message in str(e)]
    assert errors, [str(e) for e in got.value.errors]
    span = errors[0].span
    assert span is not None
    line = text.splitlines()[span.line - 1]
    assert line[span.col - 1 :].startswith(where), (line, span)


def test_two_composites_that_are_parts_of_each_other_are_refused() -> None:
    text = ROBOT + """(skills ((a ?r ?o) :sequence ((b ?r ?o)) :target ((near ^id (?r ?o))))
                              ((b ?r ?o) :sequence ((go ?r ?o) (a ?r ?o)) :target ((near ^id (?r ?o)))))"""
    with pytest.raises(ErrorList, match=r"skill a is a part of itself \(a > b > a\)"):
        loads(text, "kb.lisp")


def test_a_composite_skill_prints_as_it_reads() -> None:
    from pug_agent.language.printer import element

    kb = load(DELIVERY)
    deliver = kb.skill("deliver")
    assert deliver is not None and deliver.order == "sequence"
    text = element(deliver)
    assert ":sequence" in text and "((fetch ?r ?p ?s) (go-to ?r ?q))" in text
    reread = loads(ROBOT + "(concepts ((delivered ^id (?r ?p ?s ?q)) :veracity 1.0"
                   " :elements ((robot ^id ?r) (object ^id ?p) (object ^id ?s) (object ^id ?q))))"
                   "(skills ((fetch ?r ?p ?s) :sequence ((go ?r ?p)) :target ((near ^id (?r ?p))))"
                   " ((go-to ?r ?o) :parallel ((go ?r ?o)) :target ((near ^id (?r ?o))))"
                   f" {text})", "b.lisp")
    assert reread.skill("deliver") == deliver


# ----------------------------------------------------------------------------- the cycle


def test_a_sequence_runs_one_part_at_a_time_in_order_and_a_parallel_all_its_parts(
    interp: Interpreter,
) -> None:
    steps = run(interp, [DELIVER], 120)
    first = [under_way(rs[0]) for rs in steps]
    assert first[0] == [
        "(deliver R1 P S D) > 1 (fetch R1 P S) > 1 (go-to R1 S) > 1 (face R1 S)",
        "(deliver R1 P S D) > 1 (fetch R1 P S) > 1 (go-to R1 S) > 2 (head-for R1 S)",
    ]
    # the parts under way, in the order they came: the door, the package, the place, then nothing
    order = [w for n, w in enumerate(first) if n == 0 or w != first[n - 1]]
    goals = [[p.rsplit(" > ", 2)[-2] for p in w] for w in order]
    assert goals == [["1 (go-to R1 S)"] * 2, ["2 (go-to R1 P)"] * 2, ["2 (go-to R1 D)"] * 2, []]


def test_a_composite_s_controls_are_its_parts_sum_and_what_the_backend_sends(interp: Interpreter) -> None:
    r = interp.cycle(read_percepts(OFFICE), [DELIVER])
    (top,) = r.intentions
    ((_, fetch),) = top.parts
    ((_, goto),) = fetch.parts
    face, head = (p for _, p in goto.parts)
    assert face.applicable and not head.applicable  # the door is 90 degrees to the left: turn first
    assert top.applicable and top.controls == goto.controls == face.controls
    assert face.controls[("robot", "R1")] == {"turn-rate": 15.0}  # 30 x 0.5: asked for ...
    assert r.controls[("robot", "R1")] == {"move-rate": 0.0, "turn-rate": 6.0}  # ... sent within the limit
    assert top.activation == 1.0  # nothing delivered yet


def test_what_a_composite_has_done_is_memory_in_and_memory_out(interp: Interpreter) -> None:
    percepts = read_percepts(OFFICE)
    fresh = interp.cycle(percepts, [DELIVER])
    assert fresh.memory[DELIVER].done == ()
    # told that the fetch is done, the same percepts run the second part: toward the place D
    told: Memory = {DELIVER: Track(0.0, 1.0, 0.0, (0,))}
    later = interp.cycle(percepts, [DELIVER], memory=told)
    assert under_way(later.intentions[0])[0].startswith("(deliver R1 P S D) > 2 (go-to R1 D)")
    assert later.controls != fresh.controls
    assert later.memory[DELIVER].done == (0,)
    # memory naming parts a sequence cannot have done (not a prefix, out of range) is read as what it can
    odd = interp.cycle(percepts, [DELIVER], memory={DELIVER: Track(0.0, 1.0, 0.0, (1, 7))})
    assert odd.controls == fresh.controls


def test_a_part_is_done_when_its_target_is_paid_or_fully_true(interp: Interpreter) -> None:
    steps = run(interp, [DELIVER], 120)
    done_at = {}
    for n, rs in enumerate(steps):
        for i, d in progress(rs):
            for k in d:
                done_at.setdefault((i, k), n)
    fetch = Intention("fetch", ("R1", "P", "S"))
    # the door, then the package, then the delivery: each part done after the one before
    assert done_at[(fetch, 0)] < done_at[(fetch, 1)] == done_at[(DELIVER, 0)] < done_at[(DELIVER, 1)]
    sim = interp.simulate(read_percepts(OFFICE), [DELIVER], 120)
    paid = next(n for n, r in enumerate(sim) if r.ledger.paid)
    assert done_at[(DELIVER, 1)] == paid  # the delivery is paid on the cycle its part is done
    # reached the door: fully true (within reach); never paid, since no motive is about it
    door = ("reached", ("R1", "S"))
    assert sim[done_at[(fetch, 0)]].state.veracity(door) == 1.0
    assert sim[done_at[(fetch, 0)] - 1].state.veracity(door) < 1.0
    # once done, the composite runs nothing: the robot stops
    assert steps[-1][0].parts == () and not steps[-1][0].applicable
    assert sim[-1].controls[("robot", "R1")] == {"move-rate": 0.0, "turn-rate": 0.0}


def test_a_primitive_intention_beside_a_composite_runs_once(interp: Interpreter) -> None:
    face = Intention("face", ("R1", "S"))
    r = interp.cycle(read_percepts(OFFICE), [DELIVER, face])
    alone = interp.cycle(read_percepts(OFFICE), [face])
    assert [x.intention for x in r.intentions] == [DELIVER, face]
    assert r.controls == alone.controls  # the same face, under the composite and beside it: counted once


# ----------------------------------------------------------------------------- planning


def test_the_planners_expand_a_composite_and_the_evaluators_agree(interp: Interpreter) -> None:
    percepts = read_percepts(OFFICE)
    mp = plan_motion(interp, percepts)
    assert mp.intentions == (DELIVER,) and mp.rollout.utility == 20.0 and not mp.rollout.pending
    tp = plan_task(interp, percepts)
    assert [s.goal for s in tp.plans[0].segments] == [DELIVERED]
    outs = []
    for ev in (InterpreterEvaluator(interp), BatchEvaluator(interp), BatchEvaluator(interp, min_batch=1)):
        (ro,) = ev.rollouts(percepts, Ledger(), [(DELIVER,)], 250, None, Budget(60, 10**6))
        outs.append((ro.utility, ro.steps, ro.stages))
        if isinstance(ev, BatchEvaluator):
            assert ev.composite == 1
    assert outs[0] == outs[1] == outs[2]
    assert outs[0][1] == mp.rollout.steps


def test_plan_explain_says_which_part_ran_when(interp: Interpreter) -> None:
    mp = plan_motion(interp, read_percepts(OFFICE))
    text = mp.trace.render()
    assert "parts, in mental simulation:" in text
    (seed,) = mp.trace.rounds[0].candidates
    places = [s.place for s in seed.stages]
    assert places[:3] == [
        "(deliver R1 P S D) > 1 (fetch R1 P S)",
        "(deliver R1 P S D) > 1 (fetch R1 P S) > 1 (go-to R1 S)",
        "(deliver R1 P S D) > 1 (fetch R1 P S) > 1 (go-to R1 S) > 1 (face R1 S)",
    ]
    by_place = {s.place: s for s in seed.stages}
    fetch, door = by_place[places[0]], by_place[places[1]]
    place_d = by_place["(deliver R1 P S D) > 2 (go-to R1 D)"]
    assert fetch.start == door.start == 0 and door.end < fetch.end < place_d.start
    assert place_d.end == seed.steps - 1 and all(s.done for s in seed.stages)
    assert seed.to_json()["parts"][0] == fetch.to_json()


def test_the_plan_s_parts_in_mental_simulation_are_the_live_state_level_s(interp: Interpreter) -> None:
    seen, memories, _ = live_run(interp, read_percepts(OFFICE), [(0, [DELIVER])], 60)
    ev = InterpreterEvaluator(interp)
    (mid,) = ev.rollouts(seen[30], Ledger(), [(DELIVER,)], 30, None, Budget(60, 10**6), memory=memories[29])
    (whole,) = ev.rollouts(seen[0], Ledger(), [(DELIVER,)], 60, None, Budget(60, 10**6))
    assert mid.final_memory[DELIVER] == whole.final_memory[DELIVER] == memories[59][DELIVER]
    same = {e.id: e.attrs["distance"] for e in whole.final_percepts if e.type == "object"}
    got = {e.id: e.attrs["distance"] for e in mid.final_percepts if e.type == "object"}
    assert got == pytest.approx(same, abs=1e-12)
    # without the memory, the rollout from the middle starts the delivery again at the door
    (cold,) = ev.rollouts(seen[30], Ledger(), [(DELIVER,)], 30, None, Budget(60, 10**6))
    assert cold.final_memory[DELIVER] != memories[59][DELIVER]


# ----------------------------------------------------------------------------- live


def test_the_delivery_runs_live_to_completion_through_the_door_the_package_and_the_place() -> None:
    kb = load(DELIVERY)
    r = run_closed_loop(kb, load_world(OFFICE_WORLD), LoopOptions(max_time=30.0))
    assert r.reached and r.collisions == []
    assert [o for _, o in r.arrived] == ["S", "P", "D"]
    assert [e[2] for e in r.events if e[1] == "achieved"] == ["(delivered R1 P S D) achieved: paid +20"]
    assert "plan-failing" not in r.kinds()
    parts = [i for _, level, _, items in r.traces if level == "intentions" for i in items if i[0] == "part"]
    assert {(i[1], i[2]) for i in parts} >= {("fetch", ("R1", "P", "S")), ("head-for", ("R1", "D"))}
    assert all(i[3]["depth"] >= 1 and i[3]["position"] >= 1 for i in parts)
    # the plan's trace says which parts its simulation ran, from which step to which
    plans = [items for _, level, _, items in r.traces if level == "plans"]
    stages = [i for i in plans[0] if i[0] == "stage"]
    assert [(i[1], i[2], i[3]["depth"]) for i in stages[:2]] == [
        ("fetch", ("R1", "P", "S"), 1.0), ("go-to", ("R1", "S"), 2.0)
    ]
    assert all(i[3]["done"] == 1.0 and i[3]["start"] <= i[3]["end"] for i in stages)


def test_a_failure_inside_a_part_is_reported_with_its_place_and_the_delivery_goes_on() -> None:
    kb = load(DELIVERY)
    # turned about while heading for the place: head-for stops applying, far from its target
    turn = Fault("push", {"dheading": 180.0}, time=3.0)
    r = run_closed_loop(kb, load_world(OFFICE_WORLD), LoopOptions(max_time=30.0, faults=(turn,)))
    failing = [e[2] for e in r.events if e[1] == "plan-failing"]
    assert failing and failing[0].startswith(
        "inapplicable: (deliver R1 P S D) > 2 (go-to R1 D) > 2 (head-for R1 D) stopped applying"
    )
    assert r.reached and [o for _, o in r.arrived] == ["S", "P", "D"]  # not back to the door: progress kept



def test_parts_nested_too_deep_are_refused_at_load_time_without_exhausting_the_stack() -> None:
    chain = " ".join(
        f"((c{n} ?r ?o) :sequence (({'go' if n == 0 else f'c{n - 1}'} ?r ?o)) :target ((near ^id (?r ?o))))"
        for n in range(2000)
    )
    with pytest.raises(ErrorList, match=r"parts nest more than 32 deep"):
        loads(ROBOT + f"(skills {chain})", "deep.lisp")
    ok = " ".join(
        f"((c{n} ?r ?o) :sequence (({'go' if n == 0 else f'c{n - 1}'} ?r ?o)) :target ((near ^id (?r ?o))))"
        for n in range(32)
    )
    kb = loads(ROBOT + f"(skills {ok})", "ok.lisp")
    percepts = [Entity("robot", "R1", {"move-rate": 0.0}), Entity("object", "O", {"distance": 5.0})]
    r = Interpreter(kb).cycle(percepts, [Intention("c31", ("R1", "O"))])
    assert r.controls[("robot", "R1")]["move-rate"] == 0.1  # go, 32 composites down


def test_repairs_add_intentions_beside_a_composite(tmp_path: Path) -> None:
    (tmp_path / "reach.lisp").write_text(
        "(skills ((reach ?r ?o) :parallel ((turn-to ?r ?o) (move-to ?r ?o))"
        " :target ((robot-at ^id (?r ?o)))))"
    )
    interp = Interpreter(load([KNOWLEDGE / "robot2d", tmp_path / "reach.lisp"]))
    found = plan_motion(interp, read_percepts(KNOWLEDGE / "robot2d" / "scenes" / "table1.percepts.lisp"))
    assert Intention("reach", ("R1", "O3")) in found.intentions
    assert {Intention("avoid-on-left", ("R1", "O1")), Intention("avoid-on-right", ("R1", "O2"))} <= set(
        found.intentions
    )
    assert found.rollout.utility == 10.0 and not found.rollout.negative  # Figure 1's goal, no contact


def test_both_backends_run_the_parts_under_way_alike() -> None:
    kb = load(DELIVERY)
    start = read_percepts(OFFICE)
    runs = [Interpreter(kb, backend=b).simulate(start, [DELIVER], 80) for b in ("scalar", "columnar")]
    assert [r.controls for r in runs[0]] == [r.controls for r in runs[1]]
    assert [r.memory for r in runs[0]] == [r.memory for r in runs[1]]
    assert runs[0][-1].ledger.paid == runs[1][-1].ledger.paid != set()


def test_a_composite_intention_with_the_wrong_arguments_is_an_error_at_its_skill(interp: Interpreter) -> None:
    from pug_agent.errors import PugError

    for run_it in (
        lambda: interp.cycle(read_percepts(OFFICE), [Intention("deliver", ("R1",))]),
        lambda: interp.execution.check([Intention("deliver", ("R1",))]),
    ):
        with pytest.raises(PugError, match=r"skill deliver takes 4 argument\(s\) \(\?r \?p \?s \?q\), got 1"):
            run_it()
