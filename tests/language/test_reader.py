from __future__ import annotations

import pytest

from pug_agent.errors import LanguageError
from pug_agent.language.reader import Number, SList, Symbol, read_text


def test_positions_of_atoms_and_lists() -> None:
    (form,) = read_text("\n  (a ^id\n    (?r ?o) 1.5)", "f.lisp")
    assert isinstance(form, SList)
    assert form.span is not None and form.span.where() == "f.lisp:2:3"
    ident = form.items[2]
    assert isinstance(ident, SList) and ident.span is not None and ident.span.where() == "f.lisp:3:5"
    num = form.items[3]
    assert isinstance(num, Number) and num.value == 1.5
    assert num.span is not None and num.span.where() == "f.lisp:3:13"


def test_t_and_nil_stay_symbols() -> None:
    (form,) = read_text("(cond (t 1) (nil 2))")
    assert isinstance(form, SList)
    clause = form.items[1]
    assert isinstance(clause, SList) and clause.items[0] == Symbol("t")
    clause = form.items[2]
    assert isinstance(clause, SList) and clause.items[0] == Symbol("nil")


def test_comments_are_skipped() -> None:
    forms = read_text("; a comment\n(a) ; another\n(b)")
    assert [str(f) for f in forms] == ["(a)", "(b)"]


@pytest.mark.parametrize("token", ["nan", "inf", "-inf", "1e999", "Infinity"])
def test_non_finite_numbers_are_errors(token: str) -> None:
    with pytest.raises(LanguageError) as info:
        read_text(f"(object ^id O1 ^distance {token})", "p.lisp")
    assert info.value.headline() == f"p.lisp:1:26: error: {token} is not a finite number"


def test_finite_numbers_in_any_notation() -> None:
    assert read_text("1e3 -2 .5") == [Number(1000.0), Number(-2.0), Number(0.5)]


def test_spans_do_not_take_part_in_equality() -> None:
    assert read_text("(a b)", "x") == read_text("\n\n   (a   b)", "y")


@pytest.mark.parametrize(
    ("text", "where", "message"),
    [
        ("(a (b)", "1:1", "never closed"),
        ("(a))", "1:4", "unexpected ')'"),
        ('(a "b)', "1:4", "unterminated string"),
        ("(a 'b)", "1:4", "quote"),
    ],
)
def test_reader_errors_have_locations(text: str, where: str, message: str) -> None:
    with pytest.raises(LanguageError) as info:
        read_text(text, "t.lisp")
    assert info.value.span is not None
    assert info.value.span.where() == f"t.lisp:{where}"
    assert message in info.value.message
