"""Golden tests: each bad knowledge file under tests/fixtures/errors/ gives exactly its expected message."""

from __future__ import annotations

import ast
import builtins
from pathlib import Path

import pytest

from pug_agent.errors import ErrorList, PugError
from pug_agent.knowledge import load

from ..conftest import FIXTURES

ERRORS = FIXTURES / "errors"
CASES = sorted(p.name for p in ERRORS.glob("*.lisp"))


def test_the_fixture_folder_covers_the_required_cases() -> None:
    for required in [
        "unbalanced.lisp",
        "unknown_function.lisp",
        "unbound_variable.lisp",
        "bad_motive_type.lisp",
        "skill_no_target.lisp",
        "python_import.lisp",
    ]:
        assert required in CASES


@pytest.mark.parametrize("name", CASES)
def test_error_message_is_exact(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ERRORS)
    expected = (ERRORS / name).with_suffix(".expected").read_text().rstrip("\n")
    with pytest.raises(PugError) as info:
        load(name)
    assert info.value.headline() == expected


def test_every_error_is_reported_not_just_the_first(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ERRORS)
    with pytest.raises(ErrorList) as info:
        load("several.lisp")
    assert len(info.value.errors) == 3


def test_rendered_error_shows_the_line_and_a_caret(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ERRORS)
    with pytest.raises(PugError) as info:
        load("unknown_function.lisp")
    lines = info.value.render().splitlines()
    assert lines[1].strip() == ":veracity (frobnicate ?s)))"
    assert lines[2].index("^") == lines[1].index("frobnicate")


def test_python_names_are_rejected_and_never_run(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ERRORS)
    calls: list[str] = []
    real_import = builtins.__import__

    def spy(name: str, *args: object, **kwargs: object) -> object:
        calls.append(name)
        return real_import(name, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(builtins, "__import__", spy)
    with pytest.raises(PugError, match="unknown function '__import__'"):
        load("python_import.lisp")
    assert "os" not in calls


def test_only_the_code_generator_compiles_and_runs_source() -> None:
    # Knowledge text never reaches eval or exec.  Python source generated from the checked IR
    # (no text of any file in it: tests/compiler/test_codegen.py checks every token) is compiled
    # and run in one function, compile_source, and nowhere else; eval and __import__ nowhere.
    package = Path(__file__).resolve().parents[2] / "pug_agent"
    found = []
    for path in sorted(package.rglob("*.py")):
        tree = ast.parse(path.read_text(), str(path))
        owner = {}
        for fn in ast.walk(tree):
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for node in ast.walk(fn):
                    owner.setdefault(node, fn.name)
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Name)
                and node.func.id in {"eval", "exec", "compile", "__import__"}
            ):
                rel = path.relative_to(package).as_posix()
                found.append((rel, owner.get(node, "<module>"), node.func.id))
    assert found == [
        ("compiler/codegen.py", "compile_source", "compile"),
        ("compiler/codegen.py", "compile_source", "exec"),
    ]
