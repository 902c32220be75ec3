from __future__ import annotations

import math

import pytest

from pug_agent import expressions as ex
from pug_agent.errors import LanguageError
from pug_agent.language.reader import read_text


def run(text: str, **values: float) -> object:
    errors: list[LanguageError] = []
    (node,) = read_text(text)
    expr = ex.build(node, errors, allow_mismatch=True, symbols_ok=False)
    assert not errors, [e.headline() for e in errors]
    names = sorted({v.name for v in ex.variables(expr)} | {ex.MISMATCH})
    slots = {n: i for i, n in enumerate(names)}
    env = [values.get(n.lstrip("?$").replace("-", "_"), 0.0) for n in names]
    return ex.compile_expr(expr, slots)(env)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("(+ 1 2 3)", 6.0),
        ("(+)", 0.0),
        ("(- 5)", -5.0),
        ("(- 10 1 2)", 7.0),
        ("(* 2 3 4)", 24.0),
        ("(/ 8 2 2)", 2.0),
        ("(/ 4)", 0.25),
        ("(< 1 2 3)", True),
        ("(< 1 3 2)", False),
        ("(>= 2 2)", True),
        ("(= 1 1)", True),
        ("(/= 1 1)", False),
        ("(and (< 1 2) (> 1 2))", False),
        ("(or (< 1 2) (> 1 2))", True),
        ("(not (< 1 2))", False),
        ("(abs -3)", 3.0),
        ("(min 3 1 2)", 1.0),
        ("(max 3 1 2)", 3.0),
        ("(sqrt 16)", 4.0),
        ("(exp 0)", 1.0),
        ("(log 1)", 0.0),
        ("(sign -2)", -1.0),
        ("(sign 0)", 0.0),
        ("(cond ((> 1 2) 10) (t 20))", 20.0),
        ("(cond ((> 1 2) 10))", 0.0),
    ],
)
def test_builtins(text: str, expected: object) -> None:
    assert run(text) == expected


def test_variables_and_mismatch() -> None:
    assert run("(* 0.3 $mismatch)", mismatch=0.482) == pytest.approx(0.1446)
    assert run("(- ?od (+ ?rr ?ob))", od=2.0, rr=0.15, ob=0.4) == pytest.approx(1.45)


def test_geometry_helpers_match_the_paper() -> None:
    assert run("(*dd ?d ?a ?m)", d=5.105, a=33.189, m=0.145) == pytest.approx(-0.121, abs=0.002)
    assert run("(*da ?d ?a ?m)", d=5.105, a=33.189, m=0.145) == pytest.approx(0.913, abs=0.002)


def test_geometry_helpers_are_exact_trigonometry() -> None:
    # an object dead ahead comes closer by exactly the move; one abeam turns behind
    assert ex.delta_distance(3.0, 0.0, 0.5) == pytest.approx(-0.5)
    assert ex.delta_angle(3.0, 0.0, 0.5) == 0.0
    assert ex.delta_distance(1.0, 90.0, 1.0) == pytest.approx(math.sqrt(2) - 1)
    assert ex.delta_angle(1.0, 90.0, 1.0) == pytest.approx(45.0)
    # angles stay within [-180, 180]: an object just behind on the right
    assert ex.delta_angle(1.0, -179.0, 0.5) + -179.0 >= -180.0


def test_constants_are_folded_at_load_time() -> None:
    errors: list[LanguageError] = []
    (node,) = read_text("(+ 1 (* 2 3))")
    expr = ex.build(node, errors, allow_mismatch=False)
    assert ex._operand(expr, {}) == (ex._CONST, 7.0)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("(frob 1)", "unknown function 'frob'"),
        ("(sqrt 1 2)", "'sqrt' takes 1 argument, got 2"),
        ("(*dd 1 2)", "'*dd' takes 3 arguments, got 2"),
        ("(+ 1 pi)", "unknown name 'pi'"),
        ('(+ 1 "x")', "strings are not values"),
        ("()", "empty list"),
        ("(cond)", "cond needs at least one clause"),
        ("(cond (t))", "a cond clause is (TEST VALUE)"),
    ],
)
def test_bad_expressions(text: str, message: str) -> None:
    errors: list[LanguageError] = []
    (node,) = read_text(text, "e.lisp")
    ex.build(node, errors, allow_mismatch=False)
    assert errors and message in errors[0].message
    assert errors[0].span is not None and errors[0].span.where().startswith("e.lisp:1:")


def test_mismatch_only_where_allowed() -> None:
    errors: list[LanguageError] = []
    (node,) = read_text("(* 2 $mismatch)")
    ex.build(node, errors, allow_mismatch=False)
    assert errors and "$mismatch" in errors[0].message
