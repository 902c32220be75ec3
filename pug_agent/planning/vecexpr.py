"""Expressions compiled into numpy functions over arrays of (candidates, matches).

The batch simulator's counterpart of :mod:`pug_agent.expressions`: the same
syntax trees and builtins, evaluated elementwise.  An operation that would
raise in the interpreter (division by zero, log of a negative) gives NaN, so
that the match it belongs to can be dropped (docs/semantics.md); at the root of
a result the caller checks for finiteness, infinity does as well, and is left.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from pug_agent import expressions as ex

Arr = np.ndarray
VecFn = Callable[[list[Any]], Any]


def _wrap180(x: Arr) -> Arr:
    return np.remainder(x + 180.0, 360.0) - 180.0


def _moved(d: Arr, a: Arr, m: Arr) -> tuple[Arr, Arr]:
    rad = np.radians(a)
    x = d * np.cos(rad) - m
    y = d * np.sin(rad)
    return np.hypot(x, y), np.degrees(np.arctan2(y, x))


def _reduce(fn: Callable[[Any, Any], Any]) -> Callable[..., Any]:
    def run(*xs: Any) -> Any:
        out = xs[0]
        for x in xs[1:]:
            out = fn(out, x)
        return out

    return run


def _sub(*xs: Any) -> Any:
    if len(xs) == 1:
        return np.negative(xs[0])
    return _reduce(np.subtract)(*xs)


def _div(*xs: Any) -> Any:
    if len(xs) == 1:
        return np.divide(1.0, xs[0])
    return _reduce(np.divide)(*xs)


def _chain(op: Callable[[Any, Any], Any]) -> Callable[..., Any]:
    def run(*xs: Any) -> Any:
        out = op(xs[0], xs[1])
        for i in range(1, len(xs) - 1):
            out = np.logical_and(out, op(xs[i], xs[i + 1]))
        return out

    return run


def _eq(a: Any, b: Any) -> Any:
    return np.equal(a, b) if not (isinstance(a, str) and isinstance(b, str)) else a == b


def _ne(a: Any, b: Any) -> Any:
    return np.logical_not(_eq(a, b))


VEC: dict[str, Callable[..., Any]] = {
    "+": lambda *xs: _reduce(np.add)(*xs) if xs else 0.0,
    "-": _sub,
    "*": lambda *xs: _reduce(np.multiply)(*xs) if xs else 1.0,
    "/": _div,
    "<": _chain(np.less),
    ">": _chain(np.greater),
    "<=": _chain(np.less_equal),
    ">=": _chain(np.greater_equal),
    "=": _chain(_eq),
    "/=": _chain(_ne),
    "not": np.logical_not,
    "abs": np.abs,
    "min": _reduce(np.minimum),
    "max": _reduce(np.maximum),
    "sqrt": np.sqrt,
    "exp": np.exp,
    "log": np.log,
    "sign": np.sign,
    "*dd": lambda d, a, m: _moved(d, a, m)[0] - d,
    "*da": lambda d, a, m: _wrap180(_moved(d, a, m)[1] - a),
    "and": _reduce(np.logical_and),
    "or": _reduce(np.logical_or),
}
if set(VEC) - {"and", "or"} != set(ex.BUILTINS):  # a builtin added to the language must be added here
    raise ImportError(f"batch simulator builtins out of date: {sorted(set(ex.BUILTINS) ^ set(VEC))}")


BINARY: dict[str, Callable[[Any, Any], Any]] = {
    "+": np.add,
    "-": np.subtract,
    "*": np.multiply,
    "/": np.divide,
    "<": np.less,
    ">": np.greater,
    "<=": np.less_equal,
    ">=": np.greater_equal,
    "min": np.minimum,
    "max": np.maximum,
    "and": np.logical_and,
    "or": np.logical_or,
}


FOLDED = frozenset({"+", "-", "*", "min", "max", "and", "or"})  # left folds of a binary operation


def truth(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x if x.dtype == bool else x.astype(bool)
    return bool(x)


RISKY = frozenset({"/", "log", "sqrt", "exp"})


def _node_may_fail(expr: ex.Call) -> bool:
    """This operation itself (not its arguments) could fail on finite inputs."""
    if expr.op == "/":
        rest = expr.args[1:] if len(expr.args) > 1 else expr.args
        return not all(isinstance(a, ex.Const) and a.value != 0 for a in rest)
    return expr.op in RISKY and not all(isinstance(a, ex.Const) for a in expr.args)


def may_fail(expr: ex.Expr) -> bool:
    """Could the expression give a non-finite value from finite inputs?

    Division by a non-zero constant cannot; division by anything else, ``log``,
    ``sqrt`` and ``exp`` of anything but a constant can.
    """
    if isinstance(expr, ex.Call):
        return _node_may_fail(expr) or any(may_fail(a) for a in expr.args)
    if isinstance(expr, ex.Cond):
        return any(may_fail(x) for clause in expr.clauses for x in clause)
    return False


def _failed_as_nan(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return np.where(np.isfinite(x), x, np.nan)
    return x if math.isfinite(x) else math.nan


def checked(ok: Any, v: Arr, risky: bool) -> Any:
    if not risky:
        return ok
    finite = np.isfinite(v)
    return finite if ok is True else np.logical_and(ok, finite)


def compile_vec(
    expr: ex.Expr, slots: dict[str, int], shared: dict[Any, Any] | None = None, *, checked: bool = False
) -> VecFn:
    """Compile an expression into ``f(values) -> array`` over per-match value arrays.

    ``checked``: the caller drops a match whose result is not finite (:func:`checked`), so an
    operation that fails at the root (or in a value of a ``cond`` there) may give infinity as well
    as NaN: nothing computes with it.

    Expressions compiled with one ``shared`` dict, and evaluated on the same ``values`` list (a
    list made afresh for each evaluation), compute a ``*dd`` and a ``*da`` of the same arguments
    once: both come from one displacement.
    """
    if isinstance(expr, ex.Const):
        v = expr.value
        return lambda vals: v
    if isinstance(expr, ex.TrueLit):
        return lambda vals: True
    if isinstance(expr, ex.Var):
        i = slots[expr.name]
        return lambda vals: vals[i]
    if isinstance(expr, ex.Mismatch):
        i = slots[ex.MISMATCH]
        return lambda vals: vals[i]
    if isinstance(expr, ex.Cond):
        pairs = [
            (compile_vec(t, slots, shared), compile_vec(v, slots, shared, checked=checked))
            for t, v in expr.clauses
        ]

        last_true = bool(expr.clauses) and isinstance(expr.clauses[-1][0], ex.TrueLit)
        rest = pairs[:-1] if last_true else pairs
        default: VecFn = pairs[-1][1] if last_true else (lambda vals: 0.0)

        def cond(vals: list[Any]) -> Any:
            # the first clause whose test holds: nested where, from the last clause back
            out = default(vals)
            for t, v in reversed(rest):
                out = np.where(t(vals), v(vals), out)
            return out

        return cond
    assert isinstance(expr, ex.Call)
    if expr.op in ("*dd", "*da") and shared is not None:
        return _displacement(expr, slots, shared)
    fn = VEC[expr.op]
    if len(expr.args) == 2 and expr.op in BINARY:
        fn = BINARY[expr.op]  # the ufunc itself: one Python call less per operation
    if _node_may_fail(expr) and not checked:
        # where the interpreter would raise (x/0, log of a negative), give NaN, which every
        # later arithmetic step keeps, so the match's result is not finite and it is dropped
        raw = fn
        fn = lambda *xs: _failed_as_nan(raw(*xs))
    if len(expr.args) == 1:
        (x,) = expr.args
        if isinstance(x, (ex.Var, ex.Mismatch)):
            i = slots[x.name if isinstance(x, ex.Var) else ex.MISMATCH]
            return lambda vals: fn(vals[i])
        a0 = compile_vec(x, slots, shared)
        return lambda vals: fn(a0(vals))
    if len(expr.args) == 2:
        return _binary(fn, expr.args[0], expr.args[1], slots, shared)
    if len(expr.args) > 2 and expr.op in FOLDED and not _node_may_fail(expr):
        # (+ a b c) as (+ (+ a b) c): the same operations in the same order, one call each
        head = ex.Call(expr.op, expr.args[:-1])
        return _binary(BINARY[expr.op], head, expr.args[-1], slots, shared)
    args = [compile_vec(a, slots, shared) for a in expr.args]
    return lambda vals: fn(*[a(vals) for a in args])


def _slot(expr: ex.Expr, slots: dict[str, int]) -> int | None:
    if isinstance(expr, ex.Var):
        return slots[expr.name]
    if isinstance(expr, ex.Mismatch):
        return slots[ex.MISMATCH]
    return None


def _binary(
    fn: Callable[[Any, Any], Any],
    x: ex.Expr,
    y: ex.Expr,
    slots: dict[str, int],
    shared: dict[Any, Any] | None,
) -> VecFn:
    """``fn(x, y)`` with variables and constants read in place: one Python call per operation."""

    def sub(e: ex.Expr) -> VecFn:
        return compile_vec(e, slots, shared)

    i, j = _slot(x, slots), _slot(y, slots)
    if i is not None and j is not None:
        return lambda vals: fn(vals[i], vals[j])
    if i is not None and isinstance(y, ex.Const):
        c = y.value
        return lambda vals: fn(vals[i], c)
    if j is not None and isinstance(x, ex.Const):
        c = x.value
        return lambda vals: fn(c, vals[j])
    if isinstance(y, ex.Const):
        c, a0 = y.value, sub(x)
        return lambda vals: fn(a0(vals), c)
    if isinstance(x, ex.Const):
        c, a1 = x.value, sub(y)
        return lambda vals: fn(c, a1(vals))
    if i is not None:
        a1 = sub(y)
        return lambda vals: fn(vals[i], a1(vals))
    if j is not None:
        a0 = sub(x)
        return lambda vals: fn(a0(vals), vals[j])
    a0, a1 = sub(x), sub(y)
    return lambda vals: fn(a0(vals), a1(vals))


def _displacement(expr: ex.Call, slots: dict[str, int], shared: dict[Any, Any]) -> VecFn:
    """``*dd`` or ``*da``, from a displacement computed once per ``values`` for the same arguments."""
    moved = shared.get(("*moved", expr.args))
    if moved is None:
        d_fn, a_fn, m_fn = (compile_vec(a, slots, shared) for a in expr.args)
        cell: list[Any] = [None, None]

        def moved(vals: list[Any]) -> Any:
            if cell[0] is not vals:
                d, a = d_fn(vals), a_fn(vals)
                cell[1] = (*_moved(d, a, m_fn(vals)), d, a)
                cell[0] = vals
            return cell[1]

        shared[("*moved", expr.args)] = moved
    if expr.op == "*dd":

        def dd(vals: list[Any]) -> Any:
            dist, _, d, _ = moved(vals)
            return dist - d

        return dd

    def da(vals: list[Any]) -> Any:
        _, ang, _, a = moved(vals)
        return _wrap180(ang - a)

    return da
