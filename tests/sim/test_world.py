"""The world file, the pure transition, percepts, collisions and arrivals."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from pug_agent.errors import PugError
from pug_agent.knowledge import read_percepts
from pug_sim.world import (
    Control,
    Limits,
    arrived,
    events,
    initial_events,
    load_world,
    parse_world,
    percepts,
    touching,
    transition,
    wrap180,
)

from ..conftest import ROBOT2D, TABLE1

FIGURE1 = ROBOT2D / "scenes" / "figure1.world.lisp"


def test_figure1_seen_from_the_robot_is_table1() -> None:
    seen = {e.key: e for e in percepts(load_world(FIGURE1))}
    table = {e.key: e for e in read_percepts(TABLE1)}
    assert seen.keys() == table.keys()
    for key, want in table.items():
        got = seen[key].attrs
        assert got.keys() == want.attrs.keys()
        for attr, value in want.attrs.items():
            if isinstance(value, float):
                assert got[attr] == pytest.approx(value, abs=5e-3), (key, attr)
            else:
                assert got[attr] == value


def test_units_are_per_agent_cycle() -> None:
    s = load_world(FIGURE1)
    # move-rate 0.05 per agent cycle at 20 Hz is 1 m/s: one second of 50 steps of 0.02 s moves 1 m
    for _ in range(50):
        s = transition(s, Control(0.05, 0.0), 0.02, agent_rate=20.0)
    assert s.robot.x == pytest.approx(1.0) and s.robot.y == pytest.approx(0.0, abs=1e-12)
    assert s.time == pytest.approx(1.0)
    # turn-rate 1 degree per agent cycle is 20 degrees per second, counter-clockwise
    s = transition(s, Control(0.0, 1.0), 1.0)
    assert s.robot.heading == pytest.approx(20.0)
    assert s.robot.turn_rate == 1.0 and s.robot.move_rate == 0.0


def test_the_world_declares_the_robots_limits_and_transition_clamps_into_them() -> None:
    s = load_world(FIGURE1)
    assert s.robot.limits == Limits((-0.2, 0.2), (-6.0, 6.0))
    fast = transition(s, Control(0.5, 22.5), 1 / 20)  # one agent cycle of what the robot cannot do
    held = transition(s, Control(0.2, 6.0), 1 / 20)
    assert fast == held and (fast.robot.move_rate, fast.robot.turn_rate) == (0.2, 6.0)
    back = transition(s, Control(-1.0, -30.0), 1 / 20)
    assert (back.robot.move_rate, back.robot.turn_rate) == (-0.2, -6.0)
    within = transition(s, Control(0.1, -2.5), 1 / 20)
    assert (within.robot.move_rate, within.robot.turn_rate) == (0.1, -2.5)
    # a world without (limits ...) applies what it gets
    free = parse_world("(world (robot ^id R1 ^x 0 ^y 0 ^heading 0 ^radius 0.15))")
    assert transition(free, Control(0.5, 22.5), 1 / 20).robot.turn_rate == 22.5
    only = parse_world("(world (robot ^id R1 ^x 0 ^y 0 ^heading 0 ^radius 0.15) (limits ^turn-rate (0 3)))")
    assert only.robot.limits.clamp(Control(9.0, -4.0)) == Control(9.0, 0.0)


def test_turning_left_moves_objects_right() -> None:
    s = load_world(FIGURE1)
    before = {e.id: e.attrs["angle"] for e in percepts(s)[1:]}
    after = {e.id: e.attrs["angle"] for e in percepts(transition(s, Control(0.0, 2.0), 1 / 20))[1:]}
    for ident, angle in before.items():  # turn-relative: the angle changes by -turn-rate per cycle
        assert after[ident] == pytest.approx(angle - 2.0)


@given(
    st.floats(-0.2, 0.2),
    st.floats(-10, 10),
    st.floats(0, 0.5),
)
def test_transition_is_pure_and_deterministic(move: float, turn: float, dt: float) -> None:
    s = load_world(FIGURE1)
    frozen = copy.deepcopy(s)
    a = transition(s, Control(move, turn), dt)
    b = transition(s, Control(move, turn), dt)
    assert a == b and s == frozen
    # integrating in pieces gives the same pose (exact unicycle integration)
    c = transition(transition(s, Control(move, turn), dt / 2), Control(move, turn), dt / 2)
    assert (c.robot.x, c.robot.y) == pytest.approx((a.robot.x, a.robot.y), abs=1e-9)
    assert wrap180(c.robot.heading - a.robot.heading) == pytest.approx(0.0, abs=1e-9)


def test_transition_rejects_nan() -> None:
    s = load_world(FIGURE1)
    with pytest.raises(ValueError, match="finite"):
        transition(s, Control(math.nan, 0.0), 0.02)


@pytest.mark.parametrize(("angle", "wrapped"), [(190, -170), (-180, 180), (540, 180), (-190, 170), (45, 45)])
def test_wrap180(angle: float, wrapped: float) -> None:
    assert wrap180(angle) == pytest.approx(wrapped)


def test_collision_then_arrival() -> None:
    s = load_world(FIGURE1)
    seen: list[tuple[str, str]] = []
    for _ in range(400):  # straight ahead at 1 m/s through O1 to O3
        after = transition(s, Control(0.05, 0.0), 0.02)
        seen += [(e.kind, e.object) for e in events(s, after)]
        s = after
        if arrived(s):
            break
    assert seen == [("collision", "O1"), ("arrival", "O3")]
    # the robot touches O1 from x = 2 - 0.55 and arrives within 0.15 + 0.4 + 0.35 of O3 (its ^arrival)
    assert s.robot.x == pytest.approx(6 - 0.9, abs=0.021)


def test_touching_and_initial_events() -> None:
    s = parse_world(
        "(world (robot ^id R ^x 0 ^y 0 ^heading 0 ^radius 0.5)"
        " (object ^id B ^type obstacle ^x 0.8 ^y 0 ^radius 0.4))"
    )
    assert touching(s) == {"B"}
    assert [(e.kind, e.object) for e in initial_events(s)] == [("collision", "B")]


BAD = [
    ("(robot ^id R1)", "<world>:1:1", "expected one (world"),
    ("(world (object ^id O1 ^type t ^x 0 ^y 0 ^radius 1))", "<world>:1:1", "no (robot"),
    ("(world (robot ^id R1 ^x 0 ^y 0 ^heading 0))", "<world>:1:8", "missing ^radius"),
    ("(world (robot ^id R1 ^x zero ^y 0 ^heading 0 ^radius 1))", "<world>:1:25", "^x expects a number"),
    (
        "(world (robot ^id R1 ^x 0 ^y 0 ^heading 0 ^radius 1 ^speed 3))",
        "<world>:1:53",
        "unknown attribute ^speed",
    ),
    ("(world (robot ^id R1 ^x 0 ^y 0 ^heading 0 ^radius -1))", "<world>:1:51", "^radius must be positive"),
    ("(world (robot ^id R1 ^x 0 ^y 0 ^heading 0 ^radius 1 ^x))", "<world>:1:53", "^x has no value"),
    (
        "(world (robot ^id R1 ^x 0 ^y 0 ^heading 0 ^radius 1) (wall))",
        "<world>:1:54",
        "expected (robot ...), (limits ...) or (object ...)",
    ),
    (
        "(world (robot ^id R1 ^x 0 ^y 0 ^heading 0 ^radius 1)\n (limits ^turn-rate (1 6)))",
        "<world>:2:21",
        "^turn-rate (1 6) must have LO <= 0 <= HI",
    ),
    (
        "(world (robot ^id R1 ^x 0 ^y 0 ^heading 0 ^radius 1)\n (limits ^turn-rate 6))",
        "<world>:2:21",
        "^turn-rate expects (LO HI), two numbers",
    ),
    (
        "(world (robot ^id R1 ^x 0 ^y 0 ^heading 0 ^radius 1)\n (limits ^speed (-1 1)))",
        "<world>:2:10",
        "expected ^move-rate or ^turn-rate",
    ),
    (
        "(world (robot ^id R1 ^x 0 ^y 0 ^heading 0 ^radius 1)\n"
        " (limits ^turn-rate (-1 1) ^turn-rate (-2 2)))",
        "<world>:2:28",
        "^turn-rate is given twice",
    ),
    (
        "(world (robot ^id R1 ^x 0 ^y 0 ^heading 0 ^radius 1)\n (limits) (limits))",
        "<world>:2:11",
        "one (limits ...) form; this is a second",
    ),
    (
        "(world (robot ^id R1 ^x 0 ^y 0 ^heading 0 ^radius 1)\n (object ^id R1 ^type t ^x 1 ^y 0 ^radius 1))",
        "<world>:2:2",
        "id R1 is given twice",
    ),
    ("(world (robot ^id R1 ^x 0 ^y 0 ^heading 0 ^radius 1)", "<world>:1:1", "unbalanced"),
    (
        "(world (robot ^id R1 ^x 0 ^y 0 ^heading 0 ^radius 1)\n"
        " (object ^id T ^type t ^x 1 ^y 0 ^radius 1 ^arrival -1))",
        "<world>:2:53",
        "^arrival must be 0 or more",
    ),
    (
        "(world (robot ^id R1 ^x 0 ^y 0 ^heading 0 ^radius 1 ^cargo x))",
        "<world>:1:60",
        "^cargo expects a number",
    ),
]


@pytest.mark.parametrize(("text", "where", "message"), BAD, ids=[b[2] for b in BAD])
def test_bad_world_files(text: str, where: str, message: str) -> None:
    with pytest.raises(PugError) as info:
        parse_world(text)
    assert info.value.headline().startswith(f"{where}: error: ")
    assert message in info.value.headline()


@given(
    st.floats(-10, 10),
    st.floats(-10, 10),
    st.floats(-1000, 1000),
)
def test_percepts_are_egocentric(x: float, y: float, heading: float) -> None:
    from dataclasses import replace

    s = load_world(FIGURE1)
    s = replace(s, robot=replace(s.robot, x=x, y=y, heading=wrap180(heading)))
    for e in percepts(s)[1:]:
        a = e.attrs["angle"]
        assert isinstance(a, float) and -180.0 <= a <= 180.0
        obj = next(o for o in s.objects if o.id == e.id)
        # the object lies at `distance` along heading + angle from the robot
        th = math.radians(s.robot.heading + a)
        d = e.attrs["distance"]
        assert isinstance(d, float)
        assert x + d * math.cos(th) == pytest.approx(obj.x, abs=1e-6)
        assert y + d * math.sin(th) == pytest.approx(obj.y, abs=1e-6)


WORLD_FILES = sorted((Path(__file__).resolve().parents[2] / "knowledge").rglob("*.world.lisp"))


@pytest.mark.parametrize("path", WORLD_FILES, ids=lambda p: p.name)
def test_world_files_round_trip_through_the_printer(path: Path) -> None:
    from pug_sim.world import format_world, load_world, parse_world

    state = load_world(path)
    text = format_world(state)
    assert parse_world(text) == state
    assert format_world(parse_world(text)) == text


def test_arrival_is_declared_in_the_world_and_destinations_never_collide() -> None:
    s = parse_world(
        "(world (robot ^id R ^x 0 ^y 0 ^heading 0 ^radius 0.15)"
        " (object ^id A ^type place ^x 1.0 ^y 0 ^radius 0.4 ^arrival 0.5)"
        " (object ^id B ^type obstacle ^x 0.5 ^y 0 ^radius 0.4)"
        " (object ^id T ^type target ^x 0.7 ^y 0 ^radius 0.4))"
    )
    assert [o.id for o in s.destinations] == ["A", "T"]  # declared, and a target by default
    assert s.objects[2].margin == 0.25 and s.objects[0].margin == 0.5 and s.objects[1].margin is None
    assert arrived(s) == {"A", "T"} and touching(s) == {"B"}  # A within 0.15 + 0.4 + 0.5 of 1.0


def test_a_robot_with_cargo_picks_a_package_up_on_arrival() -> None:
    s = parse_world(
        "(world (robot ^id R ^x 0 ^y 0 ^heading 0 ^radius 0.15 ^cargo 0)"
        " (object ^id P ^type package ^x 2 ^y 0 ^radius 0.4 ^arrival 0.25))"
    )
    assert percepts(s)[0].attrs["cargo"] == 0.0
    loads = []
    for _ in range(100):
        s = transition(s, Control(0.05, 0.0), 0.02)
        loads.append((bool(arrived(s)), s.robot.cargo))
        if s.robot.cargo == 1.0:
            break
    assert loads[-1] == (True, 1.0) and all(c == 0.0 for a, c in loads[:-1] if not a)
    assert percepts(s)[0].attrs["cargo"] == 1.0
    without = parse_world("(world (robot ^id R ^x 2 ^y 0 ^heading 0 ^radius 0.15)"
                          " (object ^id P ^type package ^x 2 ^y 0 ^radius 0.4 ^arrival 0.25))")  # fmt: skip
    assert transition(without, Control(), 0.02).robot.cargo is None  # no cargo declared: nothing loads
    assert "cargo" not in percepts(without)[0].attrs


def test_push_and_teleport_are_pure() -> None:
    from pug_sim.world import push, teleport

    s = load_world(FIGURE1)
    moved = push(s, 0.5, -0.25, 190.0)
    assert (moved.robot.x, moved.robot.y, moved.robot.heading) == (0.5, -0.25, -170.0)
    assert (s.robot.x, s.robot.y, s.robot.heading) == (0.0, 0.0, 0.0)
    there = teleport(moved, y=3.0)
    assert (there.robot.x, there.robot.y, there.robot.heading) == (0.5, 3.0, -170.0)
    with pytest.raises(ValueError, match="finite"):
        push(s, math.nan)
