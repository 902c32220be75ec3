"""``pug log show``: a short line per message, the view's channels only with ``--all``."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest

from pug_agent.cli import main
from pug_agent.logger import McapLog
from pug_agent.logs.read import is_view
from pug_agent.transport import shown
from pug_agent.transport.codec import encode
from pug_agent.transport.counters import Counters
from pug_agent.transport.topics import Topics
from pug_agent.view.scene import NAMES, topic
from tests.view.scenes import figure1, moved, planned, world

T = Topics("R1")
PREFIX = len("    0.000  pug/R1/trace/trajectory #0      ")  # time, topic, seq


@pytest.fixture
def recorded(tmp_path: Path, robot_kb: Any) -> Path:
    """A log of a few world messages and the agent's trajectory (the logger adds the view's channels)."""
    path = tmp_path / "run.mcap"
    log = McapLog(path, "R1")
    _, trajectory = planned(robot_kb, percept_seq=0)
    assert len(trajectory.items) > shown.MANY
    msgs = [(T.world, world(n, n * 0.1, moved(figure1(), 0.1 * n, 0.0, 0.0))) for n in range(3)]
    msgs.insert(1, (T.trace("trajectory"), trajectory))
    counters = Counters()
    ns = time.time_ns()
    for n, (key, msg) in enumerate(msgs):
        log.sample(key, encode(msg), ns + n, counters)
    log.close()
    return path


def lines(argv: list[str], capsys: pytest.CaptureFixture[str]) -> list[str]:
    assert main(argv) == 0
    return capsys.readouterr().out.splitlines()[1:]  # after the header


def test_show_keeps_to_the_topics_and_short_lines(recorded: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = lines(["log", "show", str(recorded)], capsys)
    assert out and not [line for line in out if "/view/" in line]  # no view channel
    assert [line.split()[1] for line in out] == ["pug/R1/world", "pug/R1/trace/trajectory"] + [
        "pug/R1/world"
    ] * 2
    (traj,) = [line for line in out if "trace/trajectory" in line]
    assert "simulated:" in traj and " items" in traj  # the simulated states as their count
    assert all(len(line) <= PREFIX + shown.WIDTH + len(" ... (+999 more)") for line in out), out


def test_all_shows_the_view_s_channels_and_full_every_item(
    recorded: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    views = {line.split()[1] for line in lines(["log", "show", str(recorded), "--all"], capsys)}
    assert {topic("R1", "scene"), topic("R1", "tf")} <= views
    assert lines(["log", "show", str(recorded), "--topic", "view/scene"], capsys)  # asked for by name
    (full,) = [x for x in lines(["log", "show", str(recorded), "--full"], capsys) if "trajectory" in x]
    assert "items" not in full.split("simulated:")[1][:12] and len(full) > 4 * shown.WIDTH


def test_the_view_s_channels_are_known_by_their_name() -> None:
    assert all(is_view(topic("R1", name)) for name in NAMES)
    assert not any(is_view(k) for k in (T.world, T.trace("beliefs"), T.events, "pug/R1/view/x"))
