"""The builtin table: each function's meaning, its checks at load time, constant folding."""

from __future__ import annotations

import math

import pytest

from pug_agent.compiler import builtins as bi
from pug_agent.compiler import ir
from pug_agent.compiler.builtins import Type
from pug_agent.compiler.lower import lower_expr
from pug_agent.compiler.reference import MatchError, evaluate
from pug_agent.errors import LanguageError, PugError
from pug_agent.language import expressions as ex
from pug_agent.language.reader import read_text


def lowered(text: str, variables: dict[str, Type] | None = None, name: str = "<expr>") -> ir.Expr:
    errors: list[LanguageError] = []
    (node,) = read_text(text, name)
    expr = ex.build(node, errors, allow_mismatch=True)
    assert not errors, [e.headline() for e in errors]
    names = sorted({v.name for v in ex.variables(expr)} | {ex.MISMATCH})
    out, problems = lower_expr(expr, variables or dict.fromkeys(names, Type.NUM))
    assert not problems, [e.headline() for e in problems]
    return out


def run(text: str, **values: float) -> object:
    errors: list[LanguageError] = []
    (node,) = read_text(text)
    expr = ex.build(node, errors, allow_mismatch=True)
    names = sorted({v.name for v in ex.variables(expr)} | {ex.MISMATCH})
    env = [values.get(n.lstrip("?$").replace("-", "_"), 0.0) for n in names]
    return evaluate(lowered(text), env)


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
    assert bi.delta_distance(3.0, 0.0, 0.5) == pytest.approx(-0.5)
    assert bi.delta_angle(3.0, 0.0, 0.5) == 0.0
    assert bi.delta_distance(1.0, 90.0, 1.0) == pytest.approx(math.sqrt(2) - 1)
    assert bi.delta_angle(1.0, 90.0, 1.0) == pytest.approx(45.0)
    # angles stay within [-180, 180]: an object just behind on the right
    assert bi.delta_angle(1.0, -179.0, 0.5) + -179.0 >= -180.0


def test_constants_are_folded_at_load_time() -> None:
    assert lowered("(+ 1 (* 2 3))") == ir.Const(7.0, Type.NUM)
    assert lowered("(cond ((> 1 2) ?x) (t (* 2 ?x)))", {"?x": Type.NUM}) == ir.Call(
        bi.BUILTINS["*"], (ir.Const(2.0, Type.NUM), ir.Var(0, "?x", Type.NUM))
    )


def test_a_constant_that_fails_is_left_for_run_time() -> None:
    e = lowered("(/ 1 0)")
    assert isinstance(e, ir.Call)
    with pytest.raises(MatchError, match="division by zero"):
        evaluate(e, [])


def _problems(text: str, variables: dict[str, Type] | None = None) -> list[PugError]:
    errors: list[LanguageError] = []
    (node,) = read_text(text, "e.lisp")
    expr = ex.build(node, errors, allow_mismatch=False)
    if errors:
        return list(errors)
    return lower_expr(expr, variables or {})[1]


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
    errors = _problems(text)
    assert errors and message in errors[0].message
    assert errors[0].span is not None and errors[0].span.where().startswith("e.lisp:1:")


@pytest.mark.parametrize(
    ("text", "variables", "message", "col"),
    [
        ("(+ 1 (< 2 3))", {}, "'+' expects a number, found a truth value", 6),
        (
            "(and ?x (< 1 2))",
            {"?x": Type.ANY},
            "'and' expects a truth value, found ?x, an attribute value",
            6,
        ),
        ("(not 1)", {}, "'not' expects a truth value, found a number", 6),
        ("(* 2 ?o)", {"?o": Type.NAME}, "'*' expects a number, found ?o, which is bound to an entity id", 6),
        ("(cond (?x 1))", {"?x": Type.NUM}, "a cond test expects a truth value, found a number", 8),
        ("(cond ((< 1 ?x) (< 2 ?x)))", {"?x": Type.NUM}, "the values of a cond are all truth values", 1),
        ("(= (< 1 ?x) ?x)", {"?x": Type.NUM}, "'=' compares truth values with other values", 1),
    ],
)
def test_type_errors_are_load_time_errors_with_their_location(
    text: str, variables: dict[str, Type], message: str, col: int
) -> None:
    (error,) = _problems(text, variables)
    assert message in error.message
    assert error.headline().startswith(f"e.lisp:1:{col}: error: ")


def test_names_are_constants_only_where_equality_is_asked() -> None:
    assert not _problems("(= ?kind target)", {"?kind": Type.ANY})
    assert not _problems("(/= target ?kind other)", {"?kind": Type.ANY})
    (error,) = _problems("(< ?kind target)", {"?kind": Type.ANY})
    assert "unknown name 'target'" in error.message


def test_mismatch_only_where_allowed() -> None:
    errors: list[LanguageError] = []
    (node,) = read_text("(* 2 $mismatch)")
    ex.build(node, errors, allow_mismatch=False)
    assert errors and "$mismatch" in errors[0].message


def test_every_builtin_has_every_part() -> None:
    for b in bi.BUILTINS.values():
        assert callable(b.scalar) and callable(b.vector) and callable(b.code), b.name
        assert b.absorbs in ("none", "all", "divisor"), b.name
        assert b.arg in (Type.NUM, Type.BOOL, Type.ANY) and b.result in (Type.NUM, Type.BOOL), b.name
