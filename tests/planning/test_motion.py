"""The motion planner: the paper's Figure 1 and the issue's scenes."""

from __future__ import annotations

import itertools

import pytest

from pug_agent.cycle import Interpreter
from pug_agent.knowledge import read_percepts
from pug_agent.planning.motion import MotionParams, intentions_about, plan_motion
from pug_agent.planning.rollout import BatchEvaluator, InterpreterEvaluator
from pug_agent.simulation import simulate
from pug_agent.skills import Intention

from ..conftest import TABLE1
from .scenes import FIGURE1, Obj, distances, mirrored, path, scene, y_at

AT_O3 = ("robot-at", ("R1", "O3"))


@pytest.fixture(scope="module")
def interp(robot_kb):  # type: ignore[no-untyped-def]
    return Interpreter(robot_kb)


def _i(text: str) -> Intention:
    skill, *args = text.strip("()").split()
    return Intention(skill, tuple(args))


def _plan_and_fly(interp, objects: list[Obj]):  # type: ignore[no-untyped-def]
    percepts = scene(objects)
    mp = plan_motion(interp, percepts)
    traj = simulate(interp, percepts, mp.intentions, 400, until=set(mp.goals))
    return mp, traj


@pytest.fixture(scope="module")
def figure1(interp):  # type: ignore[no-untyped-def]
    percepts = read_percepts(TABLE1)
    mp = plan_motion(interp, percepts)
    return mp, simulate(interp, percepts, mp.intentions, 400, until=set(mp.goals))


def test_figure1_plan_has_the_papers_intentions(figure1) -> None:  # type: ignore[no-untyped-def]
    mp, _ = figure1
    assert set(mp.intentions) >= {
        _i("(move-to R1 O3)"),
        _i("(turn-to R1 O3)"),
        _i("(avoid-on-left R1 O1)"),
        _i("(avoid-on-right R1 O2)"),
    }
    assert _i("(avoid-on-right R1 O1)") not in mp.intentions
    assert _i("(avoid-on-left R1 O2)") not in mp.intentions


def test_figure1_reaches_o3_and_the_achievement_pays(figure1) -> None:  # type: ignore[no-untyped-def]
    mp, traj = figure1
    assert traj.stopped == "goals"
    assert traj.running.get(AT_O3) == 10.0
    assert distances(traj, "O3")[-1] < 0.15 + 0.4 + 0.25
    assert mp.utility == pytest.approx(traj.total_utility)


def test_figure1_never_overlaps_an_obstacle(figure1) -> None:  # type: ignore[no-untyped-def]
    _, traj = figure1
    for ident in ("O1", "O2"):
        assert min(distances(traj, ident)) > 0.15 + 0.4
    assert all(u >= 0 for s in traj.steps for u in s.utilities.values())


def test_figure1_skirts_o1_on_the_left_and_o2_on_the_right(figure1) -> None:  # type: ignore[no-untyped-def]
    _, traj = figure1
    poses = path(traj)
    y2, y4 = y_at(poses, 2.0), y_at(poses, 4.0)
    assert y2 is not None and y2 > 0.55
    assert y4 is not None and y4 < 0.45
    # the dead-reckoned path agrees with what the robot perceives of O3 at the end
    x, y, _ = poses[-1]
    assert ((6.0 - x) ** 2 + y**2) ** 0.5 == pytest.approx(
        float(next(e.attrs["distance"] for e in traj.final_percepts if e.id == "O3")), abs=1e-6
    )


def test_figure1_slows_as_it_approaches_o3(figure1) -> None:  # type: ignore[no-untyped-def]
    _, traj = figure1
    poses = path(traj)
    step = [((b[0] - a[0]) ** 2 + (b[1] - a[1]) ** 2) ** 0.5 for a, b in itertools.pairwise(poses)]
    assert sum(step[-10:]) < 0.25 * sum(step[:10])
    tail = step[len(step) // 2 :]
    assert all(b <= a + 1e-12 for a, b in itertools.pairwise(tail))


def test_figure1_search_halts_by_itself_within_its_budget(figure1) -> None:  # type: ignore[no-untyped-def]
    # time is a benchmark (bench/planning.py); here: the search ends because nothing is left
    # to repair, not because a limit cut it, and its work is within the default budget
    mp, _ = figure1
    assert mp.halted == "nothing left to repair"
    assert mp.candidates_considered >= 9
    assert mp.simulated_steps <= MotionParams().max_steps


MIRROR_SCENES: list[list[Obj]] = [
    [("O1", "obstacle", 2.0, -0.15), ("O2", "obstacle", 4.0, 1.0), ("O3", "target", 6.0, 0.0)],
    [("O1", "obstacle", 2.5, 0.2), ("O3", "target", 5.0, 0.5)],
    [(f"O{k + 1}", "obstacle", 1.5 + 1.25 * k, 0.3 * (-1) ** k) for k in range(3)]
    + [("O9", "target", 6.25, 0.0)],
]


# outside the blocking band (an obstacle within 10 degrees of the heading and 14 of the way to the
# target, knowledge/robot2d/avoidance.lisp): the scene's mirror image is planned as its mirror image
MIRROR_EXACT: list[list[Obj]] = [
    [("O1", "obstacle", 2.0, -0.45), ("O2", "obstacle", 4.0, 1.0), ("O3", "target", 6.0, 0.0)],
    [("O1", "obstacle", 2.5, -0.35), ("O3", "target", 5.0, 0.5)],
    MIRROR_SCENES[2],
]
SWAP = {"avoid-on-left": "avoid-on-right", "avoid-on-right": "avoid-on-left"}


@pytest.mark.parametrize("objects", MIRROR_EXACT, ids=["two-wide", "one-wide", "slalom"])
def test_mirrored_scene_gives_the_mirrored_plan(interp, objects) -> None:  # type: ignore[no-untyped-def]
    a, ta = _plan_and_fly(interp, objects)
    b, tb = _plan_and_fly(interp, mirrored(objects))
    assert any(i.skill.startswith("avoid") for i in a.intentions)
    assert {Intention(SWAP.get(i.skill, i.skill), i.args) for i in a.intentions} == set(b.intentions)
    assert a.utility == b.utility == 10.0
    assert min(min(distances(ta, o[0])) for o in objects if o[1] == "obstacle") > 0.55
    pa, pb = path(ta), path(tb)
    assert len(pa) == len(pb)
    for (xa, ya, _), (xb, yb, _) in zip(pa, pb, strict=False):
        assert xb == pytest.approx(xa, abs=1e-9) and yb == pytest.approx(-ya, abs=1e-9)


@pytest.mark.parametrize("objects", MIRROR_SCENES[:2], ids=["two", "one"])
def test_an_obstacle_blocking_the_way_is_passed_on_its_left_in_the_mirror_too(interp, objects) -> None:  # type: ignore[no-untyped-def]
    # O1 lies within a few degrees of the heading and of the way to the target, on one side in the scene
    # and on the other in its mirror: a noisy reading could put it on either side, so it is passed on
    # its left both ways (the convention of an obstacle exactly on the way, widened to a band)
    for scene_objects in (objects, mirrored(objects)):
        mp, traj = _plan_and_fly(interp, scene_objects)
        assert _i("(avoid-on-left R1 O1)") in mp.intentions
        assert _i("(avoid-on-right R1 O1)") not in mp.intentions
        assert mp.utility == 10.0 and traj.stopped == "goals"
        assert min(distances(traj, "O1")) - 0.55 >= CLEARANCE
        ys = [y for x, y, _ in path(traj) if abs(x - scene_objects[0][2]) < 0.3]
        assert ys and min(ys) > scene_objects[0][3]  # the robot goes by O1 on O1's left (above it)


CLEARANCE = 0.1  # the near-miss motive's margin (knowledge/robot2d/motives.lisp)
CLEARANCE_SCENES: dict[str, list[Obj]] = {
    "figure1": FIGURE1,
    "figure1-mirrored": mirrored(FIGURE1),
    **dict(zip(["two", "one", "slalom3"], MIRROR_SCENES, strict=True)),
    **{n + "-mirrored": mirrored(o) for n, o in zip(["two", "one", "slalom3"], MIRROR_SCENES, strict=True)},
    "slalom4": [(f"O{k + 1}", "obstacle", 1.5 + 1.25 * k, 0.3 * (-1) ** k) for k in range(4)]
    + [("T", "target", 7.5, 0.0)],
    **dict(zip(["two-wide", "one-wide"], MIRROR_EXACT, strict=False)),
    **{n + "-mirrored": mirrored(o) for n, o in zip(["two-wide", "one-wide"], MIRROR_EXACT, strict=False)},
    "aside": [("O1", "obstacle", 3.0, 2.0), ("O3", "target", 6.0, 0.0)],
    "behind": [("O1", "obstacle", 2.0, 2.5), ("O3", "target", -4.0, 0.0)],
}


def clearance(traj, objects: list[Obj]) -> float:  # type: ignore[no-untyped-def]
    """The smallest gap between the robot's edge and an obstacle's along a trajectory."""
    return min(min(distances(traj, o[0])) - (0.15 + 0.4) for o in objects if o[1] == "obstacle")


@pytest.mark.parametrize("name", CLEARANCE_SCENES)
def test_planned_clearance_is_at_least_the_safety_margin(interp, name: str) -> None:  # type: ignore[no-untyped-def]
    objects = CLEARANCE_SCENES[name]
    mp, traj = _plan_and_fly(interp, objects)
    assert mp.utility == 10.0 and traj.stopped == "goals"
    assert clearance(traj, objects) >= CLEARANCE, clearance(traj, objects)
    # and the near-miss motive never had to charge the chosen plan
    assert all(u >= 0 for s in traj.steps for u in s.utilities.values())


def test_planned_controls_keep_within_the_declared_limits(robot_kb, figure1) -> None:  # type: ignore[no-untyped-def]
    limits = robot_kb.control_limits()["robot"]
    _, traj = figure1
    asked = sent = 0.0
    for s in traj.steps:
        for name, value in s.result.controls[("robot", "R1")].items():
            lo, hi = limits[name]
            assert lo <= value <= hi, (s.index, name, value)
        turn = [r.controls.get(("robot", "R1"), {}).get("turn-rate", 0.0) for r in s.result.intentions]
        asked = max(asked, abs(sum(turn)))
        sent = max(sent, abs(s.result.controls[("robot", "R1")]["turn-rate"]))
    assert asked > limits["turn-rate"][1] == sent  # the skills asked for more: the limit held them


def test_no_obstacle_in_the_way_adds_no_avoidance(interp) -> None:  # type: ignore[no-untyped-def]
    mp, traj = _plan_and_fly(interp, [("O1", "obstacle", 3.0, 2.0), ("O3", "target", 6.0, 0.0)])
    assert set(mp.intentions) == {_i("(move-to R1 O3)"), _i("(turn-to R1 O3)")}
    assert traj.running.get(AT_O3) == 10.0


def test_a_target_behind_is_still_reached(interp) -> None:  # type: ignore[no-untyped-def]
    _mp, traj = _plan_and_fly(interp, [("O1", "obstacle", 2.0, 2.5), ("O3", "target", -4.0, 0.0)])
    assert traj.running.get(AT_O3) == 10.0
    assert not any(
        s.index == 0 and r.applicable
        for s in traj.steps
        for r in s.result.intentions
        if r.intention.skill == "move-to"
    )  # move-to could not apply at first: turning came first


def test_unbeaten_repairs_are_abandoned_without_patience(interp) -> None:  # type: ignore[no-untyped-def]
    # Avoiding O1 on the left first makes things worse (O2 is hit); with no patience the
    # planner stops there and keeps the straight plan.
    mp = plan_motion(interp, read_percepts(TABLE1), params=MotionParams(patience=0))
    assert _i("(avoid-on-right R1 O2)") not in mp.intentions
    assert mp.utility < 10.0


def test_budget_bounds_the_search(interp) -> None:  # type: ignore[no-untyped-def]
    for limit in (150, 300):
        mp = plan_motion(interp, read_percepts(TABLE1), params=MotionParams(max_steps=limit))
        assert "simulated-step limit" in mp.halted
        seed_steps = mp.trace.rounds[0].candidates[0].steps
        assert mp.simulated_steps <= max(limit, seed_steps)
    free = plan_motion(interp, read_percepts(TABLE1))
    assert free.simulated_steps > 500  # so the limits above did cut the search
    hurried = plan_motion(interp, read_percepts(TABLE1), params=MotionParams(seconds=1e-6))
    assert "time limit" in hurried.halted and hurried.rounds == 0
    assert hurried.intentions  # the seed plan still comes back
    small = plan_motion(interp, read_percepts(TABLE1), params=MotionParams(max_intentions=3))
    assert len(small.intentions) <= 3
    one = plan_motion(interp, read_percepts(TABLE1), params=MotionParams(max_rounds=1))
    assert one.rounds == 1


def test_interpreter_and_batch_evaluators_plan_alike(interp) -> None:  # type: ignore[no-untyped-def]
    p = read_percepts(TABLE1)
    a = plan_motion(interp, p, evaluator=BatchEvaluator(interp, min_batch=1))
    b = plan_motion(interp, p, evaluator=InterpreterEvaluator(interp))
    assert a.intentions == b.intentions
    assert a.utility == b.utility
    assert [c.utility for r in a.trace.rounds for c in r.candidates] == [
        c.utility for r in b.trace.rounds for c in r.candidates
    ]


def test_intentions_about_matches_target_ids(robot_kb) -> None:  # type: ignore[no-untyped-def]
    got = intentions_about(robot_kb, ("robot-at", ("R1", "O3")))
    assert set(got) >= {_i("(move-to R1 O3)"), _i("(turn-to R1 O3)")}
    repairs = intentions_about(robot_kb, ("approaching", ("R1", "O1")), exclude_predicate=True)
    assert _i("(avoid-on-left R1 O1)") in repairs and _i("(avoid-on-right R1 O1)") in repairs
    assert intentions_about(robot_kb, ("robot-at", "R1")) == []  # no skill aims at a one-part id


def test_explanation_names_what_each_repair_removed(figure1) -> None:  # type: ignore[no-untyped-def]
    mp, _ = figure1
    chosen = [r.candidates[r.chosen] for r in mp.trace.rounds if r.chosen is not None]
    assert [c.added for c in chosen[1:]] == [_i("(avoid-on-left R1 O1)"), _i("(avoid-on-right R1 O2)")]
    assert [c.about for c in chosen[1:]] == [("approaching", ("R1", "O1")), ("approaching", ("R1", "O2"))]
    text = mp.trace.render()
    assert "add (avoid-on-left R1 O1) to remove (approaching (R1 O1))" in text
    assert "add (avoid-on-right R1 O2) to remove (approaching (R1 O2))" in text
    assert "[did not help]" in text
    assert text.count("Round ") == len(mp.trace.rounds) == 3


def test_planning_is_deterministic(interp) -> None:  # type: ignore[no-untyped-def]
    runs = [plan_motion(interp, read_percepts(TABLE1)) for _ in range(3)]
    assert len({r.intentions for r in runs}) == 1
    assert len({r.trace.render() for r in runs}) == 1


def test_motion_planner_has_the_runtime_signature(interp) -> None:  # type: ignore[no-untyped-def]
    from pug_agent.motives import Ledger
    from pug_agent.planning.motion import motion_planner

    got = motion_planner(read_percepts(TABLE1), interp, Ledger())
    assert _i("(avoid-on-left R1 O1)") in got and _i("(move-to R1 O3)") in got


def test_no_goal_gives_no_plan(interp) -> None:  # type: ignore[no-untyped-def]
    mp = plan_motion(interp, scene([("O1", "obstacle", 3.0, 0.0)]))
    assert mp.goals == [] and mp.intentions == ()


def test_giving_up_on_hopeless_repairs_changes_no_decision(interp) -> None:  # type: ignore[no-untyped-def]
    for objects in (
        FIGURE1,
        [(f"O{k + 1}", "obstacle", 1.5 + 1.25 * k, 0.3 * (-1) ** k) for k in range(4)]
        + [("T", "target", 7.5, 0.0)],
    ):
        fast = plan_motion(interp, scene(objects))
        slow = plan_motion(interp, scene(objects), params=MotionParams(give_up=False))
        assert fast.intentions == slow.intentions and fast.utility == slow.utility
        flags = [[(c.added, c.effective) for c in r.candidates] for r in fast.trace.rounds]
        assert flags == [[(c.added, c.effective) for c in r.candidates] for r in slow.trace.rounds]
        assert fast.simulated_steps < slow.simulated_steps
