"""What ``pug run`` says of the agent's loops at the end: the state loop (its period follows the
percepts) and the control clock (controls sent on deadlines of its own), each by its own name."""

from __future__ import annotations

import io
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from pug_agent.cli import parse_args
from pug_sim.run import Runner
from tests.schema_util import validate

STATE = {"rate_hz": 20.1, "overruns": 0, "jitter_median_ms": 0.03, "jitter_p99_ms": 12.3, "step_p99_ms": 1.2}
CLOCK = {"rate_hz": 20.0, "jitter_median_ms": 0.02, "jitter_p99_ms": 0.6, "runs": 200}


def summary(tmp_path: Path, argv: list[str], loops: dict[str, Any]) -> tuple[dict[str, Any], str]:
    out = io.StringIO()
    runner = Runner(parse_args(["run", *argv]), out)
    watch = SimpleNamespace(
        done=lambda: True, targets={"O3"}, arrived={"O3"}, collisions=[], sim_time=6.0, plans=3
    )  # what the summary reads of a run's watch
    statuses = {"agent": {"loops": loops}, "sim": None, "logger": None}
    r = runner._summary(watch, time.monotonic(), tmp_path / "run.mcap", statuses, {"agent": 0}, True)  # type: ignore[arg-type]
    validate(r, "cli/run.json")
    runner._print_summary(r)
    return r, out.getvalue()


def test_the_state_loop_and_the_control_clock_are_reported_each_by_its_name(tmp_path: Path) -> None:
    r, text = summary(tmp_path, [], {"state": STATE, "control": CLOCK})
    # figures made up for a status, no clock's: the state loop's under the key kept for them
    assert r["control_loop"] == STATE
    assert r["control_clock"] == {k: v for k, v in CLOCK.items() if k != "runs"}
    assert "state loop: 20.1 Hz, 0 overruns, jitter median 0.03 ms, p99 12.3 ms" in text
    assert "control clock: 20.0 Hz, jitter median 0.02 ms, p99 0.6 ms" in text
    assert "control loop:" not in text


def test_in_lockstep_there_is_no_control_clock(tmp_path: Path) -> None:
    r, text = summary(tmp_path, ["--lockstep"], {"state": STATE})
    assert r["control_clock"] is None
    assert "control clock" not in text and "in lockstep" in text
