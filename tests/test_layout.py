"""How the packages depend on each other and how ``pug`` finds its commands."""

from __future__ import annotations

import ast
import importlib.metadata
import tomllib
from pathlib import Path

import pytest

from pug_agent import cli

from .conftest import ROOT

PACKAGE = ROOT / "pug_agent"


def imported_modules(path: Path) -> set[str]:
    """Every module a source file imports, at any depth (functions' local imports too)."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


def test_pug_agent_never_imports_pug_sim() -> None:
    offenders = {
        str(p.relative_to(ROOT)): sorted(m for m in imported_modules(p) if m.split(".")[0] == "pug_sim")
        for p in sorted(PACKAGE.rglob("*.py"))
    }
    offenders = {k: v for k, v in offenders.items() if v}
    assert offenders == {}
    # the scan sees imports where they are: the simulator's own modules import pug_agent
    assert "pug_agent.transport.codec" in imported_modules(ROOT / "pug_sim" / "node.py")


def test_the_simulator_s_commands_come_through_entry_points() -> None:
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    declared = pyproject["project"]["entry-points"][cli.ENTRY_POINTS]
    assert declared == {
        "fault": "pug_sim.faults:register",
        "run": "pug_sim.run:register",
        "sim": "pug_sim.cli:register",
    }
    installed = {ep.name: ep.value for ep in importlib.metadata.entry_points(group=cli.ENTRY_POINTS)}
    assert installed == declared, "the installed metadata is stale: run scripts/setup.sh"


def test_every_command_is_registered(capsys: pytest.CaptureFixture[str]) -> None:
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    names = set(sub.choices or {})  # type: ignore[arg-type]  # the subparsers' table
    own = {"check", "infer", "step", "simulate", "agent", "watch", "reload", "status", "log", "plan"}
    assert names >= own | {"plot", "secure", "view", "run", "sim", "fault"}
    assert capsys.readouterr().err == ""  # every entry point loaded


def test_a_broken_add_on_is_left_out_with_a_warning(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    broken = importlib.metadata.EntryPoint("broken", "no_such_module_anywhere:register", cli.ENTRY_POINTS)

    def entry_points(group: str) -> list[importlib.metadata.EntryPoint]:
        return [broken] if group == cli.ENTRY_POINTS else []

    monkeypatch.setattr(importlib.metadata, "entry_points", entry_points)
    assert cli.plugins() == []
    err = capsys.readouterr().err
    assert "pug: commands 'broken' (no_such_module_anywhere:register) not loaded: ModuleNotFoundError" in err
    assert cli.main(["check", str(ROOT / "knowledge" / "robot2d")]) == 0  # the others still work


def test_one_module_per_level() -> None:
    levels = sorted(p.stem for p in (PACKAGE / "runtime" / "levels").glob("*.py") if p.stem != "__init__")
    assert levels == ["belief", "execution", "monitor", "motion", "state", "task"]
    for name in levels:  # the levels know nothing of Zenoh, tracing or the daemon that runs them
        used = imported_modules(PACKAGE / "runtime" / "levels" / f"{name}.py")
        assert not {m for m in used if m.startswith(("zenoh", "pug_agent.transport"))}, name
        assert "pug_agent.runtime.trace" not in used and "pug_agent.runtime.agent_node" not in used, name
