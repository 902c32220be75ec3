"""The printer inverts the reader: every knowledge file round-trips."""

from __future__ import annotations

from pathlib import Path

import pytest

from pug_agent.knowledge import knowledge_paths, loads
from pug_agent.language import printer
from pug_agent.language.forms import Builder
from pug_agent.language.reader import read_file, read_text

from ..conftest import FIXTURES, KNOWLEDGE

FILES = [*knowledge_paths([KNOWLEDGE]), *sorted((FIXTURES / "knowledge").glob("*.lisp"))]


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(p.parents[2])))
def test_round_trip(path: Path) -> None:
    builder = Builder()
    original = builder.knowledge_file(str(path), read_file(path))
    assert not builder.errors
    text = printer.knowledge_file(original)
    again = Builder()
    reread = again.knowledge_file(str(path), read_text(text, str(path)))
    assert not again.errors, [e.render() for e in again.errors]
    assert reread == original
    # and printing is stable: the printed text prints to itself
    assert printer.knowledge_file(reread) == text


def test_there_are_knowledge_files_to_round_trip() -> None:
    assert len(FILES) >= 6


def test_printed_text_loads_to_an_equal_knowledge_base() -> None:
    path = KNOWLEDGE / "robot2d" / "concepts.lisp"
    kb = loads(path.read_text(), "a")
    text = printer.knowledge_file(kb.files[0])
    assert loads(text, "b").concepts == kb.concepts


def test_printer_layout_matches_the_paper() -> None:
    kb = loads(
        "(skills ((move-to ?r ?o) :elements ((robot ^id ?r) (object ^id ?o ^angle ?a))"
        " :tests ((> ?a -90)) :control ((robot ^id ?r ^move-rate (* 0.3 $mismatch)))"
        " :target ((robot-at ^id (?r ?o)))))"
        "(controls (robot ^move-rate))"
    )
    assert printer.element(kb.skills[0]) == (
        "((move-to ?r ?o)\n"
        "   :elements   ((robot ^id ?r)\n"
        "                (object ^id ?o ^angle ?a))\n"
        "   :tests      ((> ?a -90))\n"
        "   :control    ((robot ^id ?r ^move-rate (* 0.3 $mismatch)))\n"
        "   :target     ((robot-at ^id (?r ?o))))"
    )


PERCEPT_FILES = sorted(KNOWLEDGE.rglob("*.percepts.lisp"))


@pytest.mark.parametrize("path", PERCEPT_FILES, ids=lambda p: p.name)
def test_percept_files_round_trip(path: Path) -> None:
    builder = Builder()
    forms = builder.percepts(read_file(path))
    assert forms and not builder.errors
    text = "\n".join(printer.percept(f) for f in forms)
    again = Builder()
    assert again.percepts(read_text(text)) == forms and not again.errors


def test_control_limits_print_after_their_attributes() -> None:
    kb = loads("(controls (robot ^move-rate (0 0.15) ^lamp ^turn-rate (-8 8.5)))")
    (decl,) = kb.controls
    assert printer.element(decl) == "(robot ^move-rate (0 0.15) ^lamp ^turn-rate (-8 8.5))"
    assert kb.control_limits() == {"robot": {"move-rate": (0.0, 0.15), "turn-rate": (-8.0, 8.5)}}
