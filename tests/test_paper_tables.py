"""The numbers printed in the paper's Tables 1 to 4 and their text."""

from __future__ import annotations

import pytest

from pug_agent.cycle import Interpreter
from pug_agent.knowledge import parse_percepts, read_percepts
from pug_agent.skills import parse_intentions

from .conftest import TABLE1


def _veracity(result, pred, *ident):  # type: ignore[no-untyped-def]
    return result.state.veracity((pred, tuple(ident)))


def test_table1_beliefs(robot_kb) -> None:  # type: ignore[no-untyped-def]
    state = Interpreter(robot_kb).infer(read_percepts(TABLE1))
    v = lambda *k: state.veracity((k[0], tuple(k[1:])))
    assert v("robot-at", "R1", "O1") == pytest.approx(0.855, abs=1e-9)
    assert v("robot-at", "R1", "O2") == pytest.approx(0.6427, abs=1e-4)
    assert v("robot-facing", "R1", "O1") == pytest.approx(1.0)
    assert v("robot-facing", "R1", "O2") == pytest.approx(0.922, abs=1e-3)
    assert v("robot-at", "R1", "O3") == pytest.approx(0.455, abs=1e-9)
    held = {(b.type, b.id) for b in state.beliefs()}
    assert ("robot-at", ("R1", "O1")) in held
    assert ("robot-at", ("R1", "O3")) not in held
    attrs = {b.key: b.attrs for b in state.beliefs()}
    assert attrs[("robot-at", ("R1", "O2"))] == {"distance": 4.123}
    assert attrs[("robot-facing", ("R1", "O2"))] == {"angle": 14.032}


def test_threshold_is_configurable(robot_kb) -> None:  # type: ignore[no-untyped-def]
    state = Interpreter(robot_kb, threshold=0.4).infer(read_percepts(TABLE1))
    assert ("robot-at", ("R1", "O3")) in {b.key for b in state.beliefs()}
    state = Interpreter(robot_kb, threshold=0.9).infer(read_percepts(TABLE1))
    assert ("robot-at", ("R1", "O1")) not in {b.key for b in state.beliefs()}


def test_skill_text_move_rate_from_veracity_0_518(robot_kb) -> None:  # type: ignore[no-untyped-def]
    # robot-at veracity 0.518 means a gap of 4.82: distance 4.82 + 0.15 + 0.4
    percepts = parse_percepts(
        "(robot ^id R1 ^radius 0.15 ^move-rate 0.0 ^turn-rate 0.0)"
        "(object ^id O1 ^type target ^distance 5.37 ^angle 0.0 ^radius 0.4)"
    )
    r = Interpreter(robot_kb).cycle(percepts, parse_intentions("(move-to R1 O1)"))
    assert r.state.veracity(("robot-at", ("R1", "O1"))) == pytest.approx(0.518)
    (i,) = r.intentions
    assert i.applicable and i.activation == pytest.approx(0.482)
    assert r.controls[("robot", "R1")]["move-rate"] == pytest.approx(0.1446, abs=1e-4)
    assert round(r.controls[("robot", "R1")]["move-rate"], 3) == 0.145
    assert r.controls[("robot", "R1")]["turn-rate"] == 0.0  # declared, set by nobody


def test_process_text_changes(robot_kb) -> None:  # type: ignore[no-untyped-def]
    percepts = parse_percepts(
        "(robot ^id R1 ^radius 0.15 ^move-rate 0.145 ^turn-rate 0.0)"
        "(object ^id O1 ^type obstacle ^distance 5.105 ^angle 33.189 ^radius 0.4)"
    )
    r = Interpreter(robot_kb).cycle(percepts, [])
    # no intention sets move-rate, so the cycle's control is 0: use the process directly
    assert r.changes[("object", "O1")]["distance"] == pytest.approx(0.0)
    from pug_agent.compiler.builtins import delta_angle, delta_distance

    assert delta_distance(5.105, 33.189, 0.145) == pytest.approx(-0.121, abs=0.002)
    assert delta_angle(5.105, 33.189, 0.145) == pytest.approx(0.913, abs=0.002)


def test_process_changes_through_the_cycle(robot_kb) -> None:  # type: ignore[no-untyped-def]
    # move-to sets move-rate 0.3 * mismatch: a gap of 4.8333 gives mismatch 0.48333, move rate 0.145
    percepts = parse_percepts(
        "(robot ^id R1 ^radius 0.15 ^move-rate 0.0 ^turn-rate 0.0)"
        "(object ^id O3 ^type target ^distance 5.383333 ^angle 0.0 ^radius 0.4)"
        "(object ^id O1 ^type obstacle ^distance 5.105 ^angle 33.189 ^radius 0.4)"
    )
    r = Interpreter(robot_kb).cycle(percepts, parse_intentions("(move-to R1 O3)"))
    m = r.controls[("robot", "R1")]["move-rate"]
    assert m == pytest.approx(0.145, abs=1e-6)
    ch = r.changes[("object", "O1")]
    assert ch["distance"] == pytest.approx(-0.121, abs=0.002)
    assert ch["angle"] == pytest.approx(0.913, abs=0.002)
    nxt = {e.id: e for e in r.next_percepts}
    assert nxt["O1"].attrs["distance"] == pytest.approx(5.105 + ch["distance"])
    assert nxt["R1"].attrs["move-rate"] == pytest.approx(m)  # controls written onto the robot
