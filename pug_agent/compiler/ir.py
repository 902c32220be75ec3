"""The intermediate representation: checked knowledge, ready for a backend.

Knowledge is lowered once (:mod:`pug_agent.compiler.lower`) into a :class:`Program`:

- every rule (concept, motive, skill, process) is a :class:`Rule` whose variables are numbered
  *slots*; its :class:`Join` matches typed elements in the written order, each element a scan
  of the entities of its type or, when its ``^id`` is known by then, one lookup; every test and
  bind runs right after the element that binds its last variable;
- every expression is typed (:class:`~pug_agent.compiler.builtins.Type`) and built only of
  constants, slots, calls of the builtin table and ``cond``;
- concepts are grouped in :class:`Stratum` s, dependencies first.

Nothing here runs anything: :mod:`pug_agent.compiler.reference` defines what a program means,
and the backends (:mod:`~pug_agent.compiler.scalar`, :mod:`~pug_agent.compiler.columnar`)
compute the same thing faster.
"""

from __future__ import annotations

import enum
import functools
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field

from pug_agent.compiler.builtins import Builtin, Type
from pug_agent.errors import Span

# --------------------------------------------------------------------------- expressions


@dataclass(frozen=True, slots=True)
class Const:
    value: float | str | bool
    type: Type
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class Var:
    slot: int
    name: str
    type: Type
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class Call:
    fn: Builtin
    args: tuple[Expr, ...]
    span: Span | None = field(default=None, compare=False, repr=False)

    @property
    def type(self) -> Type:
        return self.fn.result


@dataclass(frozen=True, slots=True)
class Cond:
    """The value of the first clause whose test holds, else ``default`` (0 when no ``t`` clause)."""

    clauses: tuple[tuple[Expr, Expr], ...]
    default: Expr
    type: Type
    span: Span | None = field(default=None, compare=False, repr=False)


Expr = Const | Var | Call | Cond


def subexpressions(e: Expr) -> Iterator[Expr]:
    """``e`` and everything inside it, parents first."""
    yield e
    if isinstance(e, Call):
        for a in e.args:
            yield from subexpressions(a)
    elif isinstance(e, Cond):
        for t, v in e.clauses:
            yield from subexpressions(t)
            yield from subexpressions(v)
        yield from subexpressions(e.default)


def slots_of(e: Expr) -> set[int]:
    return {x.slot for x in subexpressions(e) if isinstance(x, Var)}


# --------------------------------------------------------------------------- joins


class Op(enum.IntEnum):
    """How one term of an element is matched against an entity."""

    CONST = 0  # equal to a constant
    CHECK = 1  # equal to a variable bound before
    BIND = 2  # binds a new variable


@dataclass(frozen=True, slots=True)
class Term:
    op: Op
    slot: int = -1  # CHECK and BIND
    value: float | str | None = None  # CONST


@dataclass(frozen=True, slots=True)
class Match:
    """One element: entities of ``type`` whose id and attributes match the terms, in written order.

    ``veracity`` among the attributes is the entity's veracity (1 for a percept).  An attribute
    the entity lacks never matches.  With ``lookup`` every id term is known before the element
    (constants and variables bound earlier), so it is one lookup by ``(type, id)``, not a scan.
    """

    type: str
    ids: tuple[Term, ...] | None  # None: the element has no ^id
    compound: bool  # the ^id is written as a list
    lookup: bool
    attrs: tuple[tuple[str, Term], ...]
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class Bind:
    slot: int
    expr: Expr
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class Test:
    expr: Expr  # of type BOOL
    span: Span | None = field(default=None, compare=False, repr=False)


Step = Bind | Test


@dataclass(frozen=True, slots=True)
class Join:
    """Elements in the written order; ``before`` runs first (on constants and prebound slots only),
    ``after[k]`` right after element ``k`` matched."""

    before: tuple[Step, ...]
    matches: tuple[Match, ...]
    after: tuple[tuple[Step, ...], ...]


# --------------------------------------------------------------------------- rules


@dataclass(frozen=True, slots=True)
class IdSpec:
    """The id a head or an output names: names and variables, one or a list."""

    terms: tuple[Var | Const, ...]
    compound: bool


@dataclass(frozen=True, slots=True)
class Output:
    """``(TYPE ^id ID ^ATTR EXPR ...)`` computed per match: a head, a control or a change."""

    type: str
    id: IdSpec
    attrs: tuple[tuple[str, Expr], ...]
    span: Span | None = field(default=None, compare=False, repr=False)


class Kind(enum.Enum):
    CONCEPT = "concept"
    MOTIVE = "motive"
    SKILL = "skill"
    PROCESS = "process"


@dataclass(frozen=True, slots=True)
class Rule:
    kind: Kind
    name: str  # a concept's or motive's predicate, a skill's or process's name
    index: int  # position among the rules of its kind (a motive's keys its payments)
    slots: tuple[str, ...]  # the variable of each slot
    types: tuple[Type, ...]  # the type of each slot
    join: Join
    head: Output | None = None  # concepts and motives: the instance
    value: Expr | None = None  # a concept's veracity, a motive's utility
    outputs: tuple[Output, ...] = ()  # a skill's controls, a process's changes
    target: Output | None = None  # a skill's target instance (no attributes)
    args: tuple[int, ...] = ()  # a skill's argument slots (bound first); a process's matched ones
    mismatch: int | None = None  # a skill's $mismatch slot
    integral: int | None = None  # a skill's $mismatch-integral slot, when its :control uses it
    rate: int | None = None  # a skill's $mismatch-rate slot, when its :control uses it
    integral_limit: float = math.inf  # the bound of the integral (:integral-limit)
    achievement: bool = False
    span: Span | None = field(default=None, compare=False, repr=False)
    source: object = field(default=None, compare=False, repr=False)  # the element it was lowered from

    @property
    def remembers(self) -> bool:
        """A skill whose intentions carry memory from cycle to cycle (its integral or rate)."""
        return self.integral is not None or self.rate is not None

    @property
    def draws(self) -> int:
        """Its random draws (``normal``, ``uniform``): a skill's in :control, a process's in :changes."""
        return sum(
            1
            for o in self.outputs
            for _, e in o.attrs
            for x in subexpressions(e)
            if isinstance(x, Call) and x.fn.draw
        )

    @property
    def reads(self) -> frozenset[str]:
        """The entity types its elements match."""
        return frozenset(m.type for m in self.join.matches)

    def where(self) -> str:
        return self.span.where() if self.span is not None else "<knowledge>"

    def title(self) -> str:
        return f"{self.kind.value} {self.name}"


@dataclass(frozen=True, slots=True)
class Aim:
    """A skill's target as its arguments name it: the instance an intention of it aims at."""

    pred: str
    terms: tuple[int | str, ...]  # the position of one of the skill's arguments, or a name
    compound: bool

    def key(self, args: tuple[str, ...]) -> tuple[str, str | tuple[str, ...]]:
        ids = tuple(args[t] if isinstance(t, int) else t for t in self.terms)
        return (self.pred, ids if self.compound else ids[0])


@dataclass(frozen=True, slots=True)
class PartCall:
    """One part of a composite skill: a skill and its arguments (the composite's, by position, or names)."""

    skill: str
    args: tuple[int | str, ...]
    span: Span | None = field(default=None, compare=False, repr=False)

    def bind(self, args: tuple[str, ...]) -> tuple[str, ...]:
        return tuple(args[t] if isinstance(t, int) else t for t in self.args)


@dataclass(frozen=True, slots=True)
class Composite:
    """A skill defined by parts, run one after another (``sequence``) or all at once (``parallel``)."""

    name: str
    index: int  # its position among the knowledge's skills
    args: tuple[str, ...]  # its variables
    order: str  # "sequence" or "parallel"
    parts: tuple[PartCall, ...]
    aim: Aim
    span: Span | None = field(default=None, compare=False, repr=False)

    def where(self) -> str:
        return self.span.where() if self.span is not None else "<knowledge>"


@dataclass(frozen=True, slots=True)
class Stratum:
    """Concepts run together: one predicate, or predicates that depend on one another (recursive)."""

    rules: tuple[Rule, ...]
    predicates: tuple[str, ...]
    recursive: bool


@dataclass(frozen=True)
class Program:
    strata: tuple[Stratum, ...]
    motives: tuple[Rule, ...]
    skills: Mapping[str, Rule]  # in knowledge-base order
    processes: tuple[Rule, ...]
    controls: Mapping[str, tuple[str, ...]]  # declared control attributes by entity type
    # declared limits (lo, hi) of the summed controls, by entity type and attribute
    limits: Mapping[str, Mapping[str, tuple[float, float]]] = field(default_factory=dict)
    # skills made of parts (pug_agent.hierarchy), and the aim of every skill whose target its
    # arguments name (what tells when a part is done)
    composites: Mapping[str, Composite] = field(default_factory=dict)
    aims: Mapping[str, Aim] = field(default_factory=dict)

    def arity(self, skill: str) -> int | None:
        """How many arguments the skill, primitive or composite, takes (None: no such skill)."""
        rule = self.skills.get(skill)
        if rule is not None:
            return len(rule.args)
        comp = self.composites.get(skill)
        return None if comp is None else len(comp.args)

    @functools.cached_property
    def stochastic(self) -> bool:
        """Some skill or process draws random numbers (pug_agent.draws)."""
        return any(r.draws for r in (*self.skills.values(), *self.processes))

    def rules(self) -> Iterator[Rule]:
        for s in self.strata:
            yield from s.rules
        yield from self.motives
        yield from self.skills.values()
        yield from self.processes
