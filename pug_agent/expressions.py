"""Expressions: a whitelisted operator language compiled into Python callables.

An expression is built once, at load time, from the reader's nodes into a small
syntax tree (:class:`Const`, :class:`Var`, :class:`Mismatch`, :class:`Call`,
:class:`Cond`), checked (known operator, arity, no ``$mismatch`` outside
``:control``), and compiled into a closure over an environment list: variable
``?x`` becomes slot ``i`` of that list.  Nothing here ever calls ``eval`` or
``exec``; only the operators in :data:`BUILTINS` can run.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

Value = float | str | bool
Env = list[Any]  # slot values: float | str | bool
Compiled = Callable[[Env], Any]


from pug_agent.language.expressions import (  # noqa: E402, F401  # the syntax, shared while this module lives
    MISMATCH,
    Call,
    Cond,
    Const,
    Expr,
    Mismatch,
    TrueLit,
    Var,
    build,
    uses_mismatch,
    variables,
)

# --------------------------------------------------------------------------- builtins


def _sign(x: float) -> float:
    return 1.0 if x > 0 else (-1.0 if x < 0 else 0.0)


def _wrap180(deg: float) -> float:
    return (deg + 180.0) % 360.0 - 180.0


def _moved(d: float, a: float, m: float) -> tuple[float, float]:
    """Polar position (distance, degrees left) of a point after the agent moves forward by ``m``."""
    rad = math.radians(a)
    x = d * math.cos(rad) - m
    y = d * math.sin(rad)
    return math.hypot(x, y), math.degrees(math.atan2(y, x))


def delta_distance(d: float, a: float, m: float) -> float:
    """``*dd``: change in an object's distance when the agent moves forward by ``m``."""
    return _moved(d, a, m)[0] - d


def delta_angle(d: float, a: float, m: float) -> float:
    """``*da``: change in an object's angle (degrees, positive left) when the agent moves by ``m``."""
    return _wrap180(_moved(d, a, m)[1] - a)


def _sub(*xs: float) -> float:
    if len(xs) == 1:
        return -xs[0]
    total = xs[0]
    for x in xs[1:]:
        total -= x
    return total


def _div(*xs: float) -> float:
    if len(xs) == 1:
        return 1.0 / xs[0]
    total = xs[0]
    for x in xs[1:]:
        total /= x
    return total


def _add(*xs: float) -> float:
    return math.fsum(xs) if len(xs) > 2 else sum(xs, 0.0)


def _mul(*xs: float) -> float:
    return math.prod(xs)


def _chain(op: Callable[[Value, Value], bool]) -> Callable[..., bool]:
    def compare(*xs: Value) -> bool:
        return all(op(xs[i], xs[i + 1]) for i in range(len(xs) - 1))

    return compare


@dataclass(frozen=True, slots=True)
class Builtin:
    name: str
    fn: Callable[..., Value]
    min_args: int
    max_args: int | None  # None: any number
    binary: Callable[[Value, Value], Value] | None = None  # fast path for two arguments
    unary: Callable[[Value], Value] | None = None  # fast path for one argument

    def arity_text(self) -> str:
        if self.max_args == self.min_args:
            n = self.min_args
            return f"{n} argument{'s' if n != 1 else ''}"
        if self.max_args is None:
            return f"at least {self.min_args} argument{'s' if self.min_args != 1 else ''}"
        return f"{self.min_args} to {self.max_args} arguments"


def _b(name: str, fn: Callable[..., Value], lo: int, hi: int | None, **fast: Callable[..., Value]) -> Builtin:
    return Builtin(name, fn, lo, hi, fast.get("binary"), fast.get("unary"))


BUILTINS: Mapping[str, Builtin] = {
    b.name: b
    for b in [
        _b("+", _add, 0, None, binary=operator.add, unary=float),
        _b("-", _sub, 1, None, binary=operator.sub, unary=operator.neg),
        _b("*", _mul, 0, None, binary=operator.mul, unary=float),
        _b("/", _div, 1, None, binary=operator.truediv),
        _b("<", _chain(operator.lt), 2, None, binary=operator.lt),
        _b(">", _chain(operator.gt), 2, None, binary=operator.gt),
        _b("<=", _chain(operator.le), 2, None, binary=operator.le),
        _b(">=", _chain(operator.ge), 2, None, binary=operator.ge),
        _b("=", _chain(operator.eq), 2, None, binary=operator.eq),
        _b("/=", _chain(operator.ne), 2, None, binary=operator.ne),
        _b("not", operator.not_, 1, 1, unary=operator.not_),
        _b("abs", abs, 1, 1, unary=abs),
        _b("min", min, 1, None, binary=min),
        _b("max", max, 1, None, binary=max),
        _b("sqrt", math.sqrt, 1, 1, unary=math.sqrt),
        _b("exp", math.exp, 1, 1, unary=math.exp),
        _b("log", math.log, 1, 1, unary=math.log),
        _b("sign", _sign, 1, 1, unary=_sign),
        _b("*dd", delta_distance, 3, 3),
        _b("*da", delta_angle, 3, 3),
    ]
}
SPECIAL_FORMS = ("and", "or", "cond")
COMPARISONS = frozenset({"<", ">", "<=", ">=", "=", "/="})
SYMBOL_ARGS = frozenset({"=", "/="})  # bare symbols are constants only where equality is asked


# --------------------------------------------------------------------------- compiling

_SLOT, _CONST, _FN = 0, 1, 2
Operand = tuple[int, Any]


class EvaluationError(ArithmeticError):
    """An expression failed on the values of one match (division by zero, log of a negative)."""


def compile_expr(expr: Expr, slots: Mapping[str, int]) -> Compiled:
    """Compile an expression into ``f(env) -> value``; ``slots`` maps each variable to its index."""
    kind, payload = _operand(expr, slots)
    if kind == _SLOT:
        i = payload
        return lambda e: e[i]
    if kind == _CONST:
        c = payload
        return lambda e: c
    return payload


def _operand(expr: Expr, slots: Mapping[str, int]) -> Operand:
    if isinstance(expr, Const):
        return (_CONST, expr.value)
    if isinstance(expr, TrueLit):
        return (_CONST, True)
    if isinstance(expr, Var):
        return (_SLOT, slots[expr.name])
    if isinstance(expr, Mismatch):
        return (_SLOT, slots[MISMATCH])
    if isinstance(expr, Cond):
        return _compile_cond(expr, slots)
    assert isinstance(expr, Call)
    if expr.op in ("and", "or"):
        return _compile_logic(expr, slots)
    builtin = BUILTINS[expr.op]
    ops = [_operand(a, slots) for a in expr.args]
    if all(k == _CONST for k, _ in ops):  # fold constants at load time
        try:
            return (_CONST, builtin.fn(*[v for _, v in ops]))
        except (ArithmeticError, ValueError):
            pass  # leave the failure to run time, where it is reported per match
    if len(ops) == 2 and builtin.binary is not None:
        return (_FN, _binary(builtin.binary, ops[0], ops[1]))
    if len(ops) == 1 and builtin.unary is not None:
        return (_FN, _unary(builtin.unary, ops[0]))
    fns = [_as_fn(o) for o in ops]
    fn = builtin.fn
    if len(fns) == 3:
        f0, f1, f2 = fns
        return (_FN, lambda e: fn(f0(e), f1(e), f2(e)))
    return (_FN, lambda e: fn(*[f(e) for f in fns]))


def _as_fn(o: Operand) -> Compiled:
    kind, v = o
    if kind == _SLOT:
        return operator.itemgetter(v)
    if kind == _CONST:
        return lambda e: v
    return v


def _unary(op: Callable[[Value], Value], a: Operand) -> Compiled:
    ka, va = a
    if ka == _SLOT:
        return lambda e: op(e[va])
    fa: Compiled = va
    return lambda e: op(fa(e))


def _binary(op: Callable[[Value, Value], Value], a: Operand, b: Operand) -> Compiled:
    ka, va = a
    kb, vb = b
    if ka == _SLOT and kb == _SLOT:
        return lambda e: op(e[va], e[vb])
    if ka == _SLOT and kb == _CONST:
        return lambda e: op(e[va], vb)
    if ka == _CONST and kb == _SLOT:
        return lambda e: op(va, e[vb])
    fa, fb = _as_fn(a), _as_fn(b)
    if kb == _CONST:
        return lambda e: op(fa(e), vb)
    if ka == _CONST:
        return lambda e: op(va, fb(e))
    return lambda e: op(fa(e), fb(e))


def _compile_logic(expr: Call, slots: Mapping[str, int]) -> Operand:
    fns = [_as_fn(_operand(a, slots)) for a in expr.args]
    if expr.op == "and":
        return (_FN, lambda e: all(f(e) for f in fns))
    return (_FN, lambda e: any(f(e) for f in fns))


def _compile_cond(expr: Cond, slots: Mapping[str, int]) -> Operand:
    clauses = []
    for t, v in expr.clauses:
        clauses.append((_operand(t, slots), _operand(v, slots)))
        if clauses[-1][0] == (_CONST, True):
            break  # clauses after an always-true test can never be reached
    if clauses and clauses[0][0] == (_CONST, True):
        return clauses[0][1]
    pairs = [(_as_fn(t), _as_fn(v)) for t, v in clauses]
    otherwise: Compiled | None = None
    if clauses and clauses[-1][0] == (_CONST, True):
        otherwise = pairs.pop()[1]
    if len(pairs) == 1 and otherwise is not None:
        (t0, v0), v1 = pairs[0], otherwise
        return (_FN, lambda e: v0(e) if t0(e) else v1(e))
    if len(pairs) == 2 and otherwise is None:
        (t0, v0), (t1, v1) = pairs
        return (_FN, lambda e: v0(e) if t0(e) else (v1(e) if t1(e) else 0.0))
    if otherwise is not None:
        pairs.append((lambda e: True, otherwise))

    def cond(e: Env) -> Value:
        for test, value in pairs:
            if test(e):
                return value(e)
        return 0.0  # no clause held: documented in docs/semantics.md

    return (_FN, cond)
