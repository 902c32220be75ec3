"""The knowledge elements of PUG as frozen dataclasses.

These are what the form builder makes from the reader's nodes and what the
printer writes back.  Every element carries the span it was read from; spans
never take part in equality.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Literal

from pug_agent.errors import Span
from pug_agent.language import expressions as ex
from pug_agent.language.expressions import Const, Expr, Var

Term = Var | Const


@dataclass(frozen=True, slots=True)
class IdPattern:
    """The ``^id`` of an element: one term, or a list of terms such as ``(?r ?o)``."""

    terms: tuple[Term, ...]
    compound: bool  # written as a list
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class Pattern:
    """A typed element ``(TYPE ^id ID ^ATTR VALUE ...)``.

    In ``:elements``, ``:conditions`` and ``:target`` the values are variables or
    constants (matched); in heads, ``:control`` and ``:changes`` they are
    expressions (computed).
    """

    type: str
    id: IdPattern | None
    attrs: tuple[tuple[str, Expr], ...]
    span: Span | None = field(default=None, compare=False, repr=False)

    def attr_spans(self) -> Iterator[tuple[str, Expr]]:
        yield from self.attrs


@dataclass(frozen=True, slots=True)
class Bind:
    var: Var
    expr: Expr
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class Concept:
    head: Pattern
    elements: tuple[Pattern, ...]
    tests: tuple[Expr, ...]
    binds: tuple[Bind, ...]
    veracity: Expr
    span: Span | None = field(default=None, compare=False, repr=False)

    @property
    def name(self) -> str:
        return self.head.type


MotiveType = Literal["achievement", "maintenance"]


@dataclass(frozen=True, slots=True)
class Motive:
    head: Pattern
    conditions: tuple[Pattern, ...]
    tests: tuple[Expr, ...]
    utility: Expr
    type: MotiveType
    span: Span | None = field(default=None, compare=False, repr=False)

    @property
    def name(self) -> str:
        return self.head.type


@dataclass(frozen=True, slots=True)
class Part:
    """A part of a composite skill: another skill, its arguments the composite's variables or names."""

    skill: str
    args: tuple[Term, ...]
    span: Span | None = field(default=None, compare=False, repr=False)


Order = Literal["sequence", "parallel"]


@dataclass(frozen=True, slots=True)
class Skill:
    """A skill: primitive (``:elements``, ``:tests`` and ``:control``) or composite (``order`` and
    ``parts``: ``:sequence`` or ``:parallel``, its conditions those of its parts)."""

    name: str
    args: tuple[Var, ...]
    elements: tuple[Pattern, ...]
    tests: tuple[Expr, ...]
    control: tuple[Pattern, ...]
    target: Pattern
    span: Span | None = field(default=None, compare=False, repr=False)
    integral_limit: float | None = None  # the bound of $mismatch-integral (:integral-limit)
    order: Order | None = None  # a composite skill's: its parts one after another, or all at once
    parts: tuple[Part, ...] = ()

    def uses(self, name: str) -> ex.Mismatch | None:
        """The first use of the skill term ``name`` (``$mismatch-integral`` ...) in its :control."""
        for p in self.control:
            for _, e in p.attrs:
                found = ex.uses_mismatch(e, name)
                if found is not None:
                    return found
        return None


@dataclass(frozen=True, slots=True)
class Process:
    name: str
    args: tuple[Var, ...]
    elements: tuple[Pattern, ...]
    tests: tuple[Expr, ...]
    changes: tuple[Pattern, ...]
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class ControlLimit:
    """``^ATTR (LO HI)`` in a control declaration: the summed control is kept within [LO, HI]."""

    attr: str
    lo: float
    hi: float
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class ControlDecl:
    """``(TYPE ^ATTR [(LO HI)] ...)`` in a ``(controls ...)`` section: attributes skills may set,
    and the limits of those that have them."""

    type: str
    attrs: tuple[str, ...]
    limits: tuple[ControlLimit, ...] = ()
    span: Span | None = field(default=None, compare=False, repr=False)


Element = Concept | Motive | Skill | Process | ControlDecl


@dataclass(frozen=True, slots=True)
class Section:
    """A top-level ``(KIND ELEMENT ...)`` form, kept so the printer can write a file back."""

    kind: str
    elements: tuple[Element, ...]
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class KnowledgeFile:
    path: str
    sections: tuple[Section, ...]


@dataclass(frozen=True, slots=True)
class PerceptForm:
    """One percept as written in a percepts file: ``(TYPE ^id ID ^ATTR VALUE ...)``."""

    type: str
    id: str | tuple[str, ...]
    attrs: tuple[tuple[str, float | str], ...]
    span: Span | None = field(default=None, compare=False, repr=False)
