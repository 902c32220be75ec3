"""Control limits over a whole live run: no control the agent sends, nor any the simulator applies, ever
exceeds the declared limits.

Each test runs ``pug run`` on Figure 1 and reads every control and every world sample back from the
run's log, so the check covers the whole run whatever the machine's load: limits are a property of
each message, not of timing.  Marked ``live``.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest

from pug_agent.knowledge import load
from pug_agent.logs.read import read_log
from pug_sim.world import load_world
from tests.schema_util import validate

from ..conftest import ROBOT2D
from .mesh import PUG
from .test_live import FIGURE1

pytestmark = pytest.mark.live


Controls = list[dict[str, float]]


def run(tmp_path: Path, knowledge: Path) -> tuple[dict[str, Any], Controls, Controls]:
    """``pug run`` on Figure 1: its summary, every control sent and every control the world applied."""
    out = tmp_path / "out"
    proc = subprocess.run(
        [
            *PUG,
            "run",
            "--lockstep",
            "--json",
            "--out",
            str(out),
            "--timeout",
            "45",
            "--knowledge",
            str(knowledge),
        ],
        capture_output=True,
        text=True,
        timeout=90,
        check=False,
    )
    result = json.loads(proc.stdout)
    validate(result, "cli/run.json")
    assert result["finished"] and result["reached"], proc.stdout + proc.stderr
    log = read_log(result["log"])
    sent = [r.data["controls"] for r in log.records if r.topic == "pug/R1/control"]
    applied = [
        e["attributes"]
        for r in log.records
        if r.topic == "pug/R1/world"
        for e in r.data["entities"]
        if e["type"] == "robot"
    ]
    assert len(sent) > 20 and len(applied) > 50
    return result, sent, applied


def beyond(controls: Controls, limits: dict[str, tuple[float, float]]) -> list[str]:
    """The controls beyond ``limits``, shown."""
    return [f"{k} {v}" for c in controls for k, v in c.items() if k in limits and not in_range(v, limits[k])]


def in_range(v: float, limit: tuple[float, float]) -> bool:
    return limit[0] <= v <= limit[1]


def test_no_control_sent_or_applied_exceeds_the_declared_limits(tmp_path: Path) -> None:
    declared = load(ROBOT2D).control_limits()["robot"]
    robot = load_world(FIGURE1).robot.limits
    physical = {"move-rate": robot.move_rate, "turn-rate": robot.turn_rate}
    result, sent, applied = run(tmp_path, ROBOT2D)
    assert beyond(sent, declared) == []
    assert beyond(applied, physical) == []
    # the limit bound what the skills asked for: turns at the limit, which unlimited were 22.5 a cycle
    lo, hi = declared["turn-rate"]
    assert any(c["turn-rate"] in (lo, hi) for c in sent)
    assert result["sim_clamped"] == 0  # the agent sent only what the robot can do
    assert result["collisions"] == []


def test_the_simulator_clamps_an_agent_that_declares_no_limits(tmp_path: Path) -> None:
    # the same knowledge with its limits taken out: the agent asks for more than the robot can do
    free = tmp_path / "robot2d"
    shutil.copytree(ROBOT2D, free, ignore=shutil.ignore_patterns("scenes"))
    skills = free / "skills.lisp"
    text = skills.read_text()
    assert "^move-rate (0 0.2) ^turn-rate (-6 6)" in text
    skills.write_text(text.replace("^move-rate (0 0.2) ^turn-rate (-6 6)", "^move-rate ^turn-rate"))
    assert load(free).control_limits() == {}
    robot = load_world(FIGURE1).robot.limits
    physical = {"move-rate": robot.move_rate, "turn-rate": robot.turn_rate}
    result, sent, applied = run(tmp_path, free)
    assert beyond(sent, physical) != []  # sent beyond what the robot can do ...
    assert beyond(applied, physical) == []  # ... and applied within it
    assert result["sim_clamped"] > 0
