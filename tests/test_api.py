"""The public API, as the README shows it."""

from __future__ import annotations

import runpy

import pytest

import pug_agent as pug

from .conftest import ROBOT2D, ROOT, TABLE1


def test_embedding_example_runs(capsys: pytest.CaptureFixture[str]) -> None:
    runpy.run_path(str(ROOT / "examples" / "embed.py"), run_name="__main__")
    out = capsys.readouterr().out
    assert "(robot-at ^id (R1 O1) ^distance 2.0) [0.855]" in out
    assert "goal ('robot-at', ('R1', 'O3'))" in out
    distance = float(out.rsplit("distance to O3 after 11 cycles:", 1)[1])
    assert 3.0 < distance < 6.0


def test_agent_carries_paid_achievements_across_cycles() -> None:
    kb = pug.load(ROBOT2D)
    near = pug.parse_percepts(
        "(robot ^id R1 ^radius 0.15 ^move-rate 0.0 ^turn-rate 0.0)"
        "(object ^id O3 ^type target ^distance 0.6 ^angle 0.0 ^radius 0.4)"
    )
    agent = pug.Agent(kb)
    assert agent.step(near).utility(("robot-at", ("R1", "O3"))) == 10.0
    assert agent.step(near).utility(("robot-at", ("R1", "O3"))) == 0.0


def test_entities_can_be_built_in_code() -> None:
    kb = pug.load(ROBOT2D)
    percepts = [
        pug.Entity("robot", "R1", {"radius": 0.15, "move-rate": 0.0, "turn-rate": 0.0}),
        pug.Entity("object", "O1", {"type": "target", "distance": 2.0, "angle": 30.0, "radius": 0.4}),
    ]
    r = pug.Agent(kb).step(percepts, [pug.Intention("turn-to", ("R1", "O1"))])
    assert r.controls[("robot", "R1")]["turn-rate"] == pytest.approx(5.0 * (30.0 / 180.0))
    assert pug.read_percepts(TABLE1)[0].id == "R1"
