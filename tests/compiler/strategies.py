"""Hypothesis strategies for random knowledge and random scenes, to test backends against the reference.

:func:`worlds` draws a knowledge base as text (so it goes through the reader, the form builder
and the lowering like any file), well typed by construction: expression trees over the builtin
table, joins with shared variables, constants and ``^id`` lists, concepts over concepts (with
``^veracity``), motives of both types, skills and processes; and scenes for it, with missing
attributes, names where numbers are expected now and then, and numbers large enough to
overflow or small enough to divide into infinity.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field

from hypothesis import strategies as st

from pug_agent.memory import Entity
from pug_agent.skills import Intention

PERCEPT_TYPES = {"a": ("x", "y", "k"), "b": ("x", "z", "k")}  # k holds names
NAME_ATTRS = {"k"}
NAMES = ("p", "q")
IDS = {"a": ("A1", "A2", "A3"), "b": ("B1", "B2")}
CONTROL = ("a", "u")  # (controls (a ^u)), or (controls (a ^u (LO HI))) with one of LIMITS
LIMITS = ((-1.0, 0.5), (0.0, 2.0), (-0.5, 0.5), (-3.0, 0.0), (0.0, 0.0), (-1e300, 1.0))
NUMBERS = (0.0, 1.0, -1.0, 0.5, 2.0, 3.0, -2.5, 7.0, 10.0)
SCENE_NUMBERS = (0.0, 1.0, -1.0, 0.5, 2.0, 3.0)  # few values, so that joins on equal values hold
RARE_NUMBERS = (1e200, -1e200, 1e-300)
INTEGRAL, RATE = "$mismatch-integral", "$mismatch-rate"
INTEGRAL_LIMITS = (0.5, 2.0, 50.0)


@dataclass
class Var:
    name: str
    kind: str  # "id" (a name), "num" (a numeric attribute), "name" (a name attribute), "bool", "value"


@dataclass
class _Scope:
    vars: list[Var] = field(default_factory=list)
    fresh: int = 0
    exact: bool = False  # only functions every backend computes to the last bit (no exp, log, *dd, *da)
    names: bool = True  # now and then a name where a number is needed

    def new(self, kind: str) -> Var:
        self.fresh += 1
        v = Var(f"?v{self.fresh}", kind)
        self.vars.append(v)
        return v

    def of(self, *kinds: str) -> list[Var]:
        return [v for v in self.vars if v.kind in kinds]


@dataclass
class Concept:
    pred: str
    compound: int  # parts of its id (1: a single name)
    attrs: tuple[str, ...]  # numeric head attributes


@dataclass
class World:
    text: str
    skills: list[tuple[str, int]]  # (name, number of arguments)
    limit: tuple[float, float] | None = None  # of the control's sum


# --------------------------------------------------------------------------- expressions


def _num(draw: st.DrawFn, scope: _Scope, depth: int, mismatch: bool = False) -> str:
    leaves = [v.name for v in scope.of("num")] + ["$mismatch"] * mismatch
    if depth <= 0 or draw(st.integers(0, 3)) == 0:
        choices = [v for v in leaves] + ["const"]
        pick = draw(st.sampled_from(choices))
        if pick == "const":
            return _number(draw(st.sampled_from(NUMBERS)))
        if (
            scope.names and draw(st.integers(0, 15)) == 0 and scope.of("name")
        ):  # a name where a number is needed
            return draw(st.sampled_from(scope.of("name"))).name
        return pick
    ops = ["+", "-", "*", "/", "abs", "min", "max", "sqrt", "sign", "cond"]
    if not scope.exact:
        ops += ["exp", "log", "*dd", "*da"]
    op = draw(st.sampled_from(ops))
    sub = lambda: _num(draw, scope, depth - 1, mismatch)
    if op in ("+", "*"):
        n = draw(st.integers(0, 3))
    elif op in ("-", "/", "min", "max"):
        n = draw(st.integers(1, 3))
    elif op in ("*dd", "*da"):
        n = 3
    elif op == "cond":
        clauses = [
            f"({_bool(draw, scope, depth - 1, mismatch)} {sub()})" for _ in range(draw(st.integers(1, 3)))
        ]
        if draw(st.booleans()):
            clauses.append(f"(t {sub()})")
        return "(cond " + " ".join(clauses) + ")"
    else:
        n = 1
    return "(" + " ".join([op, *(sub() for _ in range(n))]) + ")"


def _bool(draw: st.DrawFn, scope: _Scope, depth: int, mismatch: bool = False) -> str:
    kind = draw(st.integers(0, 9))
    if kind == 0 or depth <= 0:
        bools = scope.of("bool")
        if bools and draw(st.booleans()):
            return draw(st.sampled_from(bools)).name
        op = draw(st.sampled_from(["<", ">", "<=", ">="]))
        return f"({op} {_num(draw, scope, 0, mismatch)} {_num(draw, scope, 0, mismatch)})"
    if kind <= 5:
        op = draw(st.sampled_from(["<", ">", "<=", ">=", "=", "/="]))
        n = draw(st.integers(2, 3))
        return "(" + " ".join([op, *(_num(draw, scope, depth - 1, mismatch) for _ in range(n))]) + ")"
    if kind == 6:
        named = scope.of("name", "id")
        if named:
            a = draw(st.sampled_from(named)).name
            b = draw(st.sampled_from([*NAMES, *(v.name for v in named)]))
            return f"({draw(st.sampled_from(['=', '/=']))} {a} {b})"
        return "t"
    if kind == 7:
        return f"(not {_bool(draw, scope, depth - 1, mismatch)})"
    op = draw(st.sampled_from(["and", "or"]))
    n = draw(st.integers(0, 3))
    return "(" + " ".join([op, *(_bool(draw, scope, depth - 1, mismatch) for _ in range(n))]) + ")"


def _number(x: float) -> str:
    return repr(x)


# --------------------------------------------------------------------------- elements


def _element(draw: st.DrawFn, scope: _Scope, sources: list[tuple[str, object]]) -> str:
    """``(TYPE ^id ... ^ATTR ...)`` matching a percept type or a concept (``sources``)."""
    type_, what = draw(st.sampled_from(sources))
    parts = [type_]
    if isinstance(what, Concept):
        ids = scope.of("id")
        terms = []
        for _ in range(what.compound):
            if ids and draw(st.integers(0, 2)) == 0:
                terms.append(draw(st.sampled_from(ids)).name)
            else:
                terms.append(scope.new("id").name)
        parts += ["^id", "(" + " ".join(terms) + ")" if what.compound > 1 else terms[0]]
        for a in what.attrs:
            if draw(st.booleans()):
                parts += [f"^{a}", scope.new("num").name]
        if draw(st.booleans()):
            parts += ["^veracity", scope.new("num").name]
        return "(" + " ".join(parts) + ")"
    attrs: tuple[str, ...] = what  # type: ignore[assignment]
    ids = [v for v in scope.of("id")]
    pick = draw(st.integers(0, 9))
    if pick <= 1 and ids:
        parts += ["^id", draw(st.sampled_from(ids)).name]  # a lookup (or a check) by id
    elif pick == 2:
        parts += ["^id", draw(st.sampled_from(IDS[type_]))]
    elif pick != 3:
        parts += ["^id", scope.new("id").name]
    for a in attrs:
        choice = draw(st.integers(0, 9))
        if choice <= 2:
            continue
        kind = "name" if a in NAME_ATTRS else "num"
        same = scope.of(kind)
        if choice == 1 and same:
            parts += [f"^{a}", draw(st.sampled_from(same)).name]  # a join on equal values
        elif choice == 2:
            parts += [
                f"^{a}",
                draw(st.sampled_from(NAMES))
                if kind == "name"
                else _number(draw(st.sampled_from(NUMBERS[:4]))),
            ]
        else:
            parts += [f"^{a}", scope.new(kind).name]
    if type_ == CONTROL[0] and draw(st.booleans()):
        parts += [f"^{CONTROL[1]}", scope.new("num").name]
    return "(" + " ".join(parts) + ")"


def _conditions(
    draw: st.DrawFn, scope: _Scope, sources: list[tuple[str, object]], *, binds: bool, name: str = ":elements"
) -> list[str]:
    fields = []
    elements = [_element(draw, scope, sources) for _ in range(draw(st.sampled_from([1, 1, 1, 2, 2, 3])))]
    fields.append(f"{name} ({' '.join(elements)})")
    if binds and draw(st.booleans()):
        pairs = []
        for _ in range(draw(st.integers(1, 2))):
            if draw(st.integers(0, 3)) == 0:
                e = _bool(draw, scope, 2)
                pairs.append(f"({scope.new('bool').name} {e})")
            else:
                e = _num(draw, scope, 2)
                pairs.append(f"({scope.new('num').name} {e})")
        fields.append(f":binds ({' '.join(pairs)})")
    if draw(st.integers(0, 2)) == 0:
        tests = [_bool(draw, scope, 2) for _ in range(draw(st.integers(1, 2)))]
        fields.append(f":tests ({' '.join(tests)})")
    return fields


def _id_of(draw: st.DrawFn, scope: _Scope, parts: int) -> str | None:
    ids = scope.of("id")
    if not ids:
        return None
    terms = [draw(st.sampled_from(ids)).name for _ in range(parts)]
    if parts == 1 and scope.of("name") and draw(st.integers(0, 10)) == 0:
        terms = [draw(st.sampled_from(scope.of("name"))).name]  # a name attribute as an id
    return "(" + " ".join(terms) + ")" if parts > 1 else terms[0]


@st.composite
def worlds(draw: st.DrawFn, *, exact: bool = False, names: bool = True) -> World:
    """A random knowledge base; ``exact``: without the functions numpy computes differently in
    the last bit (exp, log, hypot and atan2 in *dd and *da); ``names``: with names where numbers
    are needed now and then."""

    def Scope() -> _Scope:  # noqa: N802  # every scope of this world with its style
        return _Scope(exact=exact, names=names)

    sources: list[tuple[str, object]] = list(PERCEPT_TYPES.items())
    concepts: list[Concept] = []
    sections: list[str] = [f"(controls ({CONTROL[0]} ^{CONTROL[1]}))"]
    # concepts, each over percepts and the concepts before it (sometimes itself: recursion)
    out = []
    for n in range(draw(st.integers(1, 4))):
        scope = Scope()
        pred = f"c{n}" if not concepts or draw(st.integers(0, 4)) else concepts[-1].pred
        compound = draw(st.integers(1, 2))
        attrs = tuple(a for a in ("n", "m") if draw(st.booleans()))
        me = Concept(pred, compound, attrs)
        known = next((c for c in concepts if c.pred == pred), None)
        if known is not None:
            me = known
        mine = sources + ([(pred, me)] if draw(st.integers(0, 6)) == 0 and known is not None else [])
        fields = _conditions(draw, scope, mine, binds=True)
        ident = _id_of(draw, scope, me.compound)
        if ident is None:
            continue
        head = [pred, "^id", ident] + [x for a in me.attrs for x in (f"^{a}", _num(draw, scope, 1))]
        veracity = _num(draw, scope, 3) if draw(st.integers(0, 4)) else _bool(draw, scope, 2)
        out.append(f"  (({' '.join(head)}) {' '.join(fields)} :veracity {veracity})")
        if known is None:
            concepts.append(me)
            sources.append((pred, me))
    if out:
        sections.append("(concepts\n" + "\n".join(out) + ")")
    # motives, about concepts or instances of their own
    out = []
    for _ in range(draw(st.integers(0, 3))):
        scope = Scope()
        fields = _conditions(draw, scope, sources, binds=False, name=":conditions")
        target = draw(st.sampled_from([*concepts, Concept("m", 1, ())]))
        ident = _id_of(draw, scope, target.compound)
        if ident is None:
            continue
        kind = draw(st.sampled_from(["achievement", "maintenance"]))
        utility = _num(draw, scope, 3)
        out.append(f"  (({target.pred} ^id {ident}) {' '.join(fields)} :utility {utility} :type {kind})")
    if out:
        sections.append("(motives\n" + "\n".join(out) + ")")
    # skills: arguments, a target among the concepts, a control on the declared attribute
    out = []
    skills: list[tuple[str, int]] = []
    drawn: list[tuple[_Scope, list[str], list[str], str, str]] = []  # to make PID skills of, below
    for n in range(draw(st.integers(0, 2))):
        scope = Scope()
        args = [scope.new("id") for _ in range(draw(st.integers(1, 2)))]
        fields = _conditions(draw, scope, sources, binds=False)
        target = draw(st.sampled_from([*concepts, Concept("never", 1, ())]))
        terms = [draw(st.sampled_from(scope.of("id"))).name for _ in range(target.compound)]
        aim = "(" + " ".join(terms) + ")" if target.compound > 1 else terms[0]
        actor = draw(st.sampled_from(scope.of("id"))).name
        scope.vars.append(Var("$mismatch", "num"))
        expr = _num(draw, scope, 2, mismatch=True)
        head = f"(s{n} {' '.join(a.name for a in args)})"
        out.append(f"  ({head} {' '.join(fields)} :control (({CONTROL[0]} ^id {actor} ^{CONTROL[1]} {{}}))"
                   f" :target (({target.pred} ^id {aim})){{}})")  # fmt: skip
        skills.append((f"s{n}", len(args)))
        drawn.append((scope, [a.name for a in args], terms, expr, ""))
    skills_at, skill_lines = len(sections), out
    if out:
        sections.append("")
    # processes: changes to percept attributes (present, missing, or of entities not perceived)
    out = []
    for n in range(draw(st.integers(0, 2))):
        scope = Scope()
        fields = _conditions(draw, scope, sources, binds=False)
        ids = scope.of("id")
        if not ids:
            continue
        args = " ".join(dict.fromkeys(v.name for v in ids[:2]))
        changes = []
        for _ in range(draw(st.integers(1, 2))):
            t = draw(st.sampled_from(sorted(PERCEPT_TYPES)))
            who = draw(st.sampled_from(ids)).name
            attr = draw(st.sampled_from(["x", "y", "z", "w", CONTROL[1]]))
            changes.append(f"({t} ^id {who} ^{attr} {_num(draw, scope, 2)})")
        out.append(f"  ((p{n} {args}) {' '.join(fields)} :changes ({' '.join(changes)}))")
    if out:
        sections.append("(processes\n" + "\n".join(out) + ")")
    # limits of the summed control, now and then (drawn last, so the rest of a world is drawn as
    # it was before limits existed)
    limit = draw(st.sampled_from([None, None, *LIMITS]))
    if limit is not None:
        sections[0] = f"(controls ({CONTROL[0]} ^{CONTROL[1]} ({_number(limit[0])} {_number(limit[1])})))"
    # PID skills, now and then (drawn after the rest too): a skill whose arguments name its target
    # adds to its control a term of its mismatch's integral or rate, with a bound on the integral
    for n, (scope, args, terms, expr, _) in enumerate(drawn):
        if any(t not in args for t in terms) or draw(st.integers(0, 2)) != 0:
            continue
        scope.vars += [Var(INTEGRAL, "num"), Var(RATE, "num")]
        first = draw(st.sampled_from([INTEGRAL, RATE]))
        expr = f"(+ {expr} (* {_number(draw(st.sampled_from(NUMBERS)))} {first}) {_num(draw, scope, 2)})"
        bound = ""
        if INTEGRAL in expr:
            bound = f" :integral-limit {_number(draw(st.sampled_from(INTEGRAL_LIMITS)))}"
        drawn[n] = (scope, args, terms, expr, bound)
    if skill_lines:
        sections[skills_at] = "(skills\n" + "\n".join(
            line.format(expr, bound) for line, (_, _, _, expr, bound) in zip(skill_lines, drawn, strict=True)
        ) + ")"
    return World("\n".join(sections), skills, limit)


def scene(rnd: random.Random, *, names: bool = True) -> list[Entity]:
    """A random scene (from a seeded generator: cheaper to draw than by Hypothesis, attribute by
    attribute, and as reproducible)."""
    out = []
    for type_, attrs in PERCEPT_TYPES.items():
        for ident in rnd.sample(IDS[type_], rnd.randint(1, min(3, len(IDS[type_])))):
            values: dict[str, float | str] = {}
            for a in (*attrs, *((CONTROL[1],) if type_ == CONTROL[0] else ())):
                if rnd.randrange(10) == 0:
                    continue  # missing
                if a in NAME_ATTRS:
                    values[a] = rnd.choice(NAMES)
                elif rnd.randrange(25) == 0:
                    values[a] = rnd.choice(RARE_NUMBERS)
                elif names and rnd.randrange(20) == 0:
                    values[a] = rnd.choice(NAMES)  # a name where knowledge expects a number
                else:
                    values[a] = rnd.choice(SCENE_NUMBERS)
            out.append(Entity(type_, ident, values))
    return out


def intentions(rnd: random.Random, world: World) -> list[Intention]:
    out = []
    pool = [i for ids in IDS.values() for i in ids]
    for name, n in world.skills:
        for _ in range(rnd.randint(0, 2)):
            out.append(Intention(name, tuple(rnd.choice(pool) for _ in range(n))))
    return out
