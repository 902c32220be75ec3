"""``pug agent`` and ``pug run`` refuse bad arguments with exit code 2 and say why (in-process)."""

from __future__ import annotations

from pathlib import Path

import pytest

from pug_agent.cli import main
from pug_agent.runtime.defaults import figure1_world, knowledge_dir


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["agent", "--state-rate", "0"], "--state-rate must be a positive number"),
        (["agent", "--motion-rate", "nan"], "--motion-rate must be a positive number"),
        (["agent", "--task-rate", "-1"], "--task-rate must be 0 or more"),
        (["agent", "--cfg", "nonsense"], "expected KEY:VALUE"),
        (["agent", "--control-nice", "-21"], "--control-nice must be a nice value from -20 to 19"),
        (["agent", "--control-realtime", "100"], "--control-realtime must be a priority from 1 to 99"),
        (["agent", "--switch-interval", "0"], "--switch-interval must be from 0.05 to 100 ms, got 0.0"),
        (["agent", "--switch-interval", "inf"], "--switch-interval must be from 0.05 to 100 ms"),
        (["agent", "--samples", "-1"], "samples must be 0 or more, got -1"),
        (["planner", "--tail", "1.5"], "tail must be within (0, 1], got 1.5"),
        (["run", "--timeout", "0"], "--timeout must be a positive number"),
        (["run", "--world", "/nonexistent/world.lisp"], "/nonexistent/world.lisp"),
    ],
)
def test_bad_arguments_exit_2(argv: list[str], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_bad_knowledge_exits_2_before_any_process_starts(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.lisp"
    bad.write_text("(concepts ((robot-at ^id ?r) :elements ((robot ^id ?r)) :veracity (frobnicate 1))))\n")
    assert main(["run", "--knowledge", str(bad), "--out", str(tmp_path / "out")]) == 2
    assert "bad.lisp:" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_the_embedded_defaults_are_found() -> None:
    assert (knowledge_dir("robot2d") / "skills.lisp").is_file()
    assert figure1_world().name == "figure1.world.lisp"
