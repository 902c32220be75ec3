"""Expression syntax: what the form builder makes of an expression, before its meaning is checked.

An expression is read into a small tree (:class:`Const`, :class:`Var`,
:class:`Mismatch`, :class:`TrueLit`, :class:`Call`, :class:`Cond`) with the span
of every node.  Only the shape is checked here (a list starts with an operator
name, a ``cond`` clause is ``(TEST VALUE)``, no strings); which functions exist,
Function names are looked up in the one table of builtins
(:mod:`pug_agent.compiler.builtins`); how many arguments they take and what types
they need is checked when the knowledge is lowered (:mod:`pug_agent.compiler.lower`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pug_agent.compiler.builtins import BUILTINS
from pug_agent.errors import LanguageError, Span
from pug_agent.language.reader import Node, Number, String, Symbol

MISMATCH = "$mismatch"
INTEGRAL = "$mismatch-integral"  # the mismatch summed over the intention's cycles (docs/semantics.md)
RATE = "$mismatch-rate"  # this cycle's mismatch less the previous cycle's
SKILL_TERMS = (MISMATCH, INTEGRAL, RATE)


@dataclass(frozen=True, slots=True)
class Const:
    """A number, or a bare name (a constant only where a name may stand: ``(= ?kind target)``)."""

    value: float | str
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class Var:
    name: str  # with its leading '?'
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class Mismatch:
    """``$mismatch``: one minus the veracity of a skill's target instance; or, by ``name``, its
    integral (``$mismatch-integral``) or its rate (``$mismatch-rate``) over the intention's cycles."""

    span: Span | None = field(default=None, compare=False, repr=False)
    name: str = MISMATCH


@dataclass(frozen=True, slots=True)
class TrueLit:
    """``t``: the truth value "always" (the last test of a ``cond``)."""

    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class Call:
    op: str
    args: tuple[Expr, ...]
    span: Span | None = field(default=None, compare=False, repr=False)
    op_span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class Cond:
    clauses: tuple[tuple[Expr, Expr], ...]
    span: Span | None = field(default=None, compare=False, repr=False)


Expr = Const | Var | Mismatch | TrueLit | Call | Cond


def children(expr: Expr) -> tuple[Expr, ...]:
    if isinstance(expr, Call):
        return expr.args
    if isinstance(expr, Cond):
        return tuple(x for clause in expr.clauses for x in clause)
    return ()


def variables(expr: Expr) -> list[Var]:
    """Every variable occurrence in an expression, in reading order."""
    if isinstance(expr, Var):
        return [expr]
    return [v for c in children(expr) for v in variables(c)]


def uses_mismatch(expr: Expr, name: str | None = None) -> Mismatch | None:
    """The first ``$mismatch`` term in ``expr`` (of that ``name``, when given), or None."""
    if isinstance(expr, Mismatch) and (name is None or expr.name == name):
        return expr
    for c in children(expr):
        found = uses_mismatch(c, name)
        if found is not None:
            return found
    return None


def build(node: Node, errors: list[LanguageError], *, allow_mismatch: bool) -> Expr:
    """Build an expression from a reader node, appending every problem of shape to ``errors``."""
    if isinstance(node, Number):
        return Const(node.value, node.span)
    if isinstance(node, String):
        errors.append(LanguageError("strings are not values in expressions", node.span))
        return Const(0.0, node.span)
    if isinstance(node, Symbol):
        name = node.name
        if name.startswith("?") and len(name) > 1:
            return Var(name, node.span)
        if name in SKILL_TERMS:
            if not allow_mismatch:
                errors.append(LanguageError(f"{name} may only appear in a skill's :control", node.span))
            return Mismatch(node.span, name)
        if name == "t":
            return TrueLit(node.span)
        if name.startswith(("$", "^", ":", "?")):
            errors.append(
                LanguageError(f"unknown name '{name}' in an expression (variables start with '?')", node.span)
            )
            return Const(0.0, node.span)
        return Const(name, node.span)  # a bare name: the lowering says where one may stand
    if len(node.items) == 0 or node.bracket != "(":
        errors.append(LanguageError("expected an expression, found an empty list", node.span))
        return Const(0.0, node.span)
    head = node.items[0]
    if not isinstance(head, Symbol):
        errors.append(LanguageError(f"expected an operator name, found {head}", head.span))
        return Const(0.0, node.span)
    rest = node.items[1:]
    if head.name == "cond":
        clauses = []
        for clause in rest:
            if isinstance(clause, (Number, String, Symbol)) or len(clause.items) != 2:
                errors.append(LanguageError("a cond clause is (TEST VALUE)", clause.span))
                continue
            test = build(clause.items[0], errors, allow_mismatch=allow_mismatch)
            value = build(clause.items[1], errors, allow_mismatch=allow_mismatch)
            clauses.append((test, value))
        if not rest:
            errors.append(LanguageError("cond needs at least one clause", node.span))
        return Cond(tuple(clauses), node.span)
    if head.name not in BUILTINS:
        errors.append(LanguageError(f"unknown function '{head.name}'", head.span))
        return Const(0.0, node.span)  # its arguments are not looked at: it names nothing pug runs
    args = tuple(build(a, errors, allow_mismatch=allow_mismatch) for a in rest)
    return Call(head.name, args, node.span, head.span)
