"""Golden tests: each bad knowledge file under tests/fixtures/errors/ gives exactly its expected message."""

from __future__ import annotations

import ast
import builtins
from pathlib import Path
from typing import Any

import pytest

from pug_agent.cycle import Interpreter
from pug_agent.errors import ErrorList, PugError
from pug_agent.knowledge import load, loads, parse_percepts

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


def test_python_names_are_rejected_as_functions(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ERRORS)
    for name in ("__import__", "eval", "exec", "open", "getattr"):
        text = f"(concepts ((near ^id ?x) :elements ((thing ^id ?x)) :veracity ({name} ?x)))"
        with pytest.raises(PugError, match=f"unknown function '{name}'"):
            loads(text, "python.lisp")


def test_knowledge_and_percept_text_never_reaches_an_evaluator(monkeypatch: pytest.MonkeyPatch) -> None:
    """Symbols of a file are data: never imported, never part of any source that is evaluated."""
    seen: list[str] = []
    real = {name: getattr(builtins, name) for name in ("__import__", "eval", "exec", "compile")}

    def spy(name: str) -> Any:
        def call(*args: Any, **kwargs: Any) -> Any:
            seen.extend(repr(a) for a in args[:1])  # the module name, or the source text
            return real[name](*args, **kwargs)

        return call

    for name in real:
        monkeypatch.setattr(builtins, name, spy(name))
    kb = loads(
        "(concepts ((chosen ^id ?x) :elements ((thing ^id ?x ^tag ?t)) :tests ((= ?t antigravity))"
        " :veracity 1.0))"
    )
    percepts = parse_percepts("(thing ^id this ^tag antigravity) (thing ^id that ^tag other)")
    state = Interpreter(kb).infer(percepts)
    monkeypatch.undo()
    assert state.held(("chosen", "this")) and not state.held(("chosen", "that"))  # the symbols were used
    assert not [s for s in seen if "antigravity" in s or s == "'this'"], seen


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
    assert sorted(found) == [
        ("compiler/codegen.py", "compile_source", "compile"),
        ("compiler/codegen.py", "compile_source", "exec"),
    ]
