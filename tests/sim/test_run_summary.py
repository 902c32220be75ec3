"""``pug run``'s summary from what the processes answered, without starting any (the live runs are in
tests/runtime/test_live.py)."""

from __future__ import annotations

import argparse
import io
import json
import time
from pathlib import Path

from pug_sim.run import Runner, Watch
from tests.schema_util import validate


def summary(sim_values: dict[str, object], tmp_path: Path) -> dict[str, object]:
    runner = Runner(argparse.Namespace(json=True, quiet=True, lockstep=False), io.StringIO())
    watch = Watch({"O3"}, "R1", arrived={"O3"})
    statuses = {"sim": {"values": sim_values}, "agent": None, "log": None}
    result = runner._summary(watch, time.monotonic(), tmp_path / "run.mcap", statuses, {"sim": 0}, True)
    validate(result, "cli/run.json")
    return result


def test_the_simulator_s_collision_count_is_an_integer_beside_the_list(tmp_path: Path) -> None:
    # a status carries its values as floats: the summary gives the count as the integer it is
    result = summary({"collisions": 0.0}, tmp_path)
    assert result["collisions"] == []
    assert type(result["sim_collisions"]) is int and result["sim_collisions"] == 0
    assert '"sim_collisions": 0,' in json.dumps(result)
    assert summary({"collisions": 3.0}, tmp_path)["sim_collisions"] == 3


def test_the_simulator_s_clamped_controls_are_counted(tmp_path: Path) -> None:
    assert summary({"collisions": 0.0, "clamped_controls": 0.0}, tmp_path)["sim_clamped"] == 0
    result = summary({"collisions": 0.0, "clamped_controls": 12.0}, tmp_path)
    assert type(result["sim_clamped"]) is int and result["sim_clamped"] == 12


def test_no_answer_from_the_simulator_is_null(tmp_path: Path) -> None:
    assert summary({}, tmp_path)["sim_collisions"] is None
    assert summary({}, tmp_path)["sim_clamped"] is None
