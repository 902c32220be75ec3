"""Lowering: checked knowledge elements to the IR, with every check of meaning made here.

:func:`lower` turns a knowledge base's elements into a :class:`~pug_agent.compiler.ir.Program`
and reports, each with its ``FILE:LINE:COL``: unknown functions, wrong arity, and type errors
(a name where a number is needed, a number where a truth value is needed, a truth value as an
attribute).  The form builder has already checked the shapes and that every variable is bound;
this module plans each rule's join (which element is a scan, which a lookup, where each test
and bind runs), gives every variable a slot and a type, folds constants, and stratifies the
concepts.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

from pug_agent.compiler import ir
from pug_agent.compiler.builtins import BUILTINS, Builtin, EvaluationError, Type, is_number
from pug_agent.compiler.composites import lower_composites
from pug_agent.errors import LanguageError, PugError, Span
from pug_agent.language import expressions as syn
from pug_agent.language.elements import Bind, Concept, IdPattern, Motive, Pattern, Process, Skill

NUM, BOOL, NAME, ANY = Type.NUM, Type.BOOL, Type.NAME, Type.ANY
UNKNOWN_NAME = "unknown name '{}' in an expression (variables start with '?')"


@dataclass
class _Scope:
    """The slots of one rule while it is lowered."""

    names: list[str] = field(default_factory=list)
    types: list[Type] = field(default_factory=list)
    index: dict[str, int] = field(default_factory=dict)

    def add(self, name: str, type: Type) -> int:
        if name in self.index:
            return self.index[name]
        self.index[name] = len(self.names)
        self.names.append(name)
        self.types.append(type)
        return self.index[name]

    def var(self, name: str, span: Span | None) -> ir.Var:
        slot = self.index[name]
        return ir.Var(slot, name, self.types[slot], span)


class Lowering:
    def __init__(self) -> None:
        self.errors: list[PugError] = []
        self.sites = 0  # random draws numbered in the program (pug_agent.draws)
        self._keys: tuple[ir.Var, ...] | None = None  # the instance a draw here is made for; None: none here

    def error(self, message: str, span: Span | None) -> None:
        self.errors.append(LanguageError(message, span))

    # ------------------------------------------------------------------ expressions

    def expr(self, e: syn.Expr, scope: _Scope, *, names_ok: bool = False) -> ir.Expr:
        """Lower one expression; ``names_ok``: a bare name is a constant here (an argument of ``=``)."""
        if isinstance(e, syn.Const):
            if isinstance(e.value, str):
                if not names_ok:
                    self.error(UNKNOWN_NAME.format(e.value), e.span)
                return ir.Const(e.value, NAME, e.span)
            return ir.Const(float(e.value), NUM, e.span)
        if isinstance(e, syn.TrueLit):
            return ir.Const(True, BOOL, e.span)
        if isinstance(e, syn.Var):
            if e.name not in scope.index:  # reported by the form builder
                return ir.Const(0.0, NUM, e.span)
            return scope.var(e.name, e.span)
        if isinstance(e, syn.Mismatch):
            if e.name not in scope.index:  # reported by the form builder
                return ir.Const(0.0, NUM, e.span)
            return scope.var(e.name, e.span)
        if isinstance(e, syn.Cond):
            return self.cond(e, scope)
        return self.call(e, scope)

    def call(self, e: syn.Call, scope: _Scope) -> ir.Expr:
        fn = BUILTINS[e.op]  # the form builder reports unknown names
        n = len(e.args)
        if n < fn.min_args or (fn.max_args is not None and n > fn.max_args):
            self.error(f"'{e.op}' takes {fn.arity_text()}, got {n}", e.span)
        args = tuple(self.expr(a, scope, names_ok=fn.arg is ANY) for a in e.args)
        for a in args:
            self.expect(a, fn.arg, f"'{fn.name}'")
        if fn.arg is ANY:
            kinds = {a.type is BOOL for a in args}
            if len(kinds) > 1:
                self.error(f"'{fn.name}' compares truth values with other values", e.span)
        if fn.draw:
            return self.draw(fn, args, e.span)
        return fold(ir.Call(fn, args, e.span))

    def draw(self, fn: Builtin, args: tuple[ir.Expr, ...], span: Span | None) -> ir.Expr:
        """A random draw: its written arguments, then its site and the instance it is drawn for
        (the rule's arguments); never folded, as it is not a function of its arguments alone."""
        if self._keys is None:
            self.error(
                f"'{fn.name}' draws a random number: it may stand in a skill's :control and a process's "
                ":changes only",
                span,
            )
            return ir.Const(0.0, NUM, span)
        site = ir.Const(float(self.sites), NUM, span)
        self.sites += 1
        return ir.Call(fn, (*args, site, *self._keys), span)

    def cond(self, e: syn.Cond, scope: _Scope) -> ir.Expr:
        clauses: list[tuple[ir.Expr, ir.Expr]] = []
        default: ir.Expr | None = None
        for t, v in e.clauses:
            test = self.expr(t, scope)
            self.expect(test, BOOL, "a cond test")
            value = self.expr(v, scope)
            if default is not None:
                continue  # after an always-true test: never reached (still checked)
            if isinstance(test, ir.Const):
                if test.value is True:
                    default = value
                continue  # a test that never holds
            clauses.append((test, value))
        if default is None:
            default = ir.Const(0.0, NUM, e.span)  # no clause holds: 0 (docs/semantics.md)
        values = [v for _, v in clauses] + [default]
        kinds = {v.type for v in values}
        if BOOL in kinds and len(kinds) > 1:
            self.error(
                "the values of a cond are all truth values or none are"
                + (" (with no t clause, the value is 0 when no test holds)" if len(kinds) == 2 else ""),
                e.span,
            )
        type = kinds.pop() if len(kinds) == 1 else ANY
        if not clauses:
            return default
        return ir.Cond(tuple(clauses), default, type, e.span)

    def expect(self, e: ir.Expr, want: Type, where: str) -> None:
        """Report ``e`` unless its type fits a position wanting ``want``."""
        got = e.type
        if want is ANY or got is want or (want is NUM and got is ANY):
            return
        if isinstance(e, ir.Const) and got is NAME:
            return  # already reported as an unknown name, or a name where names may stand
        if isinstance(e, ir.Var) and got is NAME:
            found = f"{e.name}, which is bound to an entity id (a name)"
        elif isinstance(e, ir.Var) and got is ANY:
            found = f"{e.name}, an attribute value (a number or a name, never a truth value)"
        else:
            found = got.value
        self.error(f"{where} expects {want.value}, found {found}", e.span)

    def root(self, e: syn.Expr, scope: _Scope, want: Type, where: str) -> ir.Expr:
        """A value a rule produces: a veracity (a truth value counts as 1 or 0), a utility, an attribute."""
        out = self.expr(e, scope)
        if want is NUM and out.type is BOOL and where == "a veracity":
            return ir.Cond(
                ((out, ir.Const(1.0, NUM, out.span)),), ir.Const(0.0, NUM, out.span), NUM, out.span
            )
        if want is ANY and out.type is BOOL:
            self.error(f"{where} is a number or a name, found a truth value", out.span)
            return out
        self.expect(out, want, where)
        return out

    # ------------------------------------------------------------------ joins

    def join(
        self,
        scope: _Scope,
        elements: Sequence[Pattern],
        tests: Sequence[syn.Expr],
        binds: Sequence[Bind],
    ) -> ir.Join:
        bound = set(scope.index)
        pending_binds = list(binds)
        pending_tests = list(tests)
        before = self._ready(scope, bound, pending_binds, pending_tests)
        matches: list[ir.Match] = []
        after: list[tuple[ir.Step, ...]] = []
        for el in elements:
            ids: tuple[ir.Term, ...] | None = None
            lookup = False
            if el.id is not None:
                lookup = all(isinstance(t, syn.Const) or t.name in bound for t in el.id.terms)
                ids = tuple(self._term(t, scope, bound, NAME) for t in el.id.terms)
            attrs = []
            for name, t in el.attrs:
                if not isinstance(t, (syn.Var, syn.Const)):  # the form builder only makes terms here
                    continue
                attrs.append((name, self._term(t, scope, bound, NUM if name == "veracity" else ANY)))
            matches.append(
                ir.Match(el.type, ids, el.id.compound if el.id else False, lookup, tuple(attrs), el.span)
            )
            after.append(self._ready(scope, bound, pending_binds, pending_tests))
        # a test or bind never ready uses an unbound variable: reported by the form builder
        return ir.Join(before, tuple(matches), tuple(after))

    def _term(self, t: syn.Var | syn.Const, scope: _Scope, bound: set[str], type: Type) -> ir.Term:
        if isinstance(t, syn.Const):
            return ir.Term(ir.Op.CONST, value=t.value)
        if t.name in bound:
            return ir.Term(ir.Op.CHECK, scope.index[t.name])
        bound.add(t.name)
        return ir.Term(ir.Op.BIND, scope.add(t.name, type))

    def _ready(
        self, scope: _Scope, bound: set[str], binds: list[Bind], tests: list[syn.Expr]
    ) -> tuple[ir.Step, ...]:
        """Binds (in order, each possibly using those before) then tests whose variables are all bound."""
        out: list[ir.Step] = []
        progress = True
        while progress:
            progress = False
            for b in list(binds):
                if all(v.name in bound for v in syn.variables(b.expr)):
                    value = self.expr(b.expr, scope)
                    slot = scope.add(b.var.name, value.type)
                    out.append(ir.Bind(slot, value, b.span))
                    bound.add(b.var.name)
                    binds.remove(b)
                    progress = True
        for t in list(tests):
            if all(v.name in bound for v in syn.variables(t)):
                test = self.expr(t, scope)
                self.expect(test, BOOL, "a test")
                if not (isinstance(test, ir.Const) and test.value is True):  # one that always holds goes
                    out.append(ir.Test(test, t.span))
                tests.remove(t)
        return tuple(out)

    # ------------------------------------------------------------------ outputs

    def id_spec(self, p: IdPattern, scope: _Scope) -> ir.IdSpec:
        terms: list[ir.Var | ir.Const] = []
        for t in p.terms:
            if isinstance(t, syn.Const):
                terms.append(ir.Const(t.value, NAME if isinstance(t.value, str) else NUM, t.span))
            elif t.name in scope.index:
                v = scope.var(t.name, t.span)
                if v.type not in (NAME, ANY):
                    self.error(f"an ^id is made of names, found {v.name}, {v.type.value}", t.span)
                terms.append(v)
            else:  # unbound: reported by the form builder
                terms.append(ir.Const(t.name, NAME, t.span))
        return ir.IdSpec(tuple(terms), p.compound)

    def output(
        self, p: Pattern, scope: _Scope, want: Type, what: str, keys: tuple[ir.Var, ...] | None = None
    ) -> ir.Output:
        """``keys``: where draws may stand, the instance they are made for (the rule's arguments)."""
        # the form builder requires an id and has reported its absence; lowering goes on to find more
        ident = ir.IdSpec((), False) if p.id is None else self.id_spec(p.id, scope)
        self._keys = keys
        try:
            attrs = tuple((name, self.root(e, scope, want, f"{what} ^{name}")) for name, e in p.attrs)
        finally:
            self._keys = None
        return ir.Output(p.type, ident, attrs, p.span)

    # ------------------------------------------------------------------ rules

    def concept(self, c: Concept, index: int) -> ir.Rule:
        scope = _Scope()
        join = self.join(scope, c.elements, c.tests, c.binds)
        value = self.root(c.veracity, scope, NUM, "a veracity")
        head = self.output(c.head, scope, ANY, "the attribute")
        return ir.Rule(
            ir.Kind.CONCEPT, c.name, index, tuple(scope.names), tuple(scope.types), join,
            head=head, value=value, span=c.span, source=c,
        )  # fmt: skip

    def motive(self, m: Motive, index: int) -> ir.Rule:
        scope = _Scope()
        join = self.join(scope, m.conditions, m.tests, ())
        value = self.root(m.utility, scope, NUM, "a utility")
        head = self.output(m.head, scope, ANY, "the attribute")
        return ir.Rule(
            ir.Kind.MOTIVE, m.name, index, tuple(scope.names), tuple(scope.types), join,
            head=head, value=value, achievement=m.type == "achievement", span=m.span, source=m,
        )  # fmt: skip

    def skill(self, s: Skill, index: int) -> ir.Rule:
        scope = _Scope()
        args = tuple(scope.add(a.name, NAME) for a in s.args)
        join = self.join(scope, s.elements, s.tests, ())
        mismatch = scope.add(syn.MISMATCH, NUM)
        integral = scope.add(syn.INTEGRAL, NUM) if s.uses(syn.INTEGRAL) else None
        rate = scope.add(syn.RATE, NUM) if s.uses(syn.RATE) else None
        keys = tuple(ir.Var(slot, scope.names[slot], NAME) for slot in args)
        outputs = tuple(self.output(p, scope, NUM, "the control", keys) for p in s.control)
        # the form builder requires the target's id and has reported its absence
        ident = ir.IdSpec((), False) if s.target.id is None else self.id_spec(s.target.id, scope)
        target = ir.Output(s.target.type, ident, (), s.target.span)
        return ir.Rule(
            ir.Kind.SKILL, s.name, index, tuple(scope.names), tuple(scope.types), join,
            outputs=outputs, target=target, args=args, mismatch=mismatch, integral=integral, rate=rate,
            integral_limit=s.integral_limit if s.integral_limit is not None else math.inf,
            span=s.span, source=s,
        )  # fmt: skip

    def process(self, p: Process, index: int) -> ir.Rule:
        scope = _Scope()
        join = self.join(scope, p.elements, p.tests, ())
        for a in p.args:
            if a.name not in scope.index:
                self.error(f"process argument {a.name} is not matched by any element", a.span)
        args = tuple(scope.index[a.name] for a in p.args if a.name in scope.index)
        keys = tuple(scope.var(scope.names[slot], None) for slot in args)
        outputs = tuple(self.output(c, scope, NUM, "the change", keys) for c in p.changes)
        return ir.Rule(
            ir.Kind.PROCESS, p.name, index, tuple(scope.names), tuple(scope.types), join,
            outputs=outputs, args=args, span=p.span, source=p,
        )  # fmt: skip


def fold(call: ir.Call) -> ir.Expr:
    """A call of constants is its value, computed at load time (unless it fails: that is for run time)."""
    if not all(isinstance(a, ir.Const) for a in call.args):
        return call
    values = [a.value for a in call.args]  # type: ignore[union-attr]  # every argument was just checked to be a constant
    fn = call.fn
    if fn.arg is NUM and not all(is_number(v) for v in values):
        return call
    try:
        v = fn.scalar(*values)
    except (EvaluationError, ArithmeticError, ValueError, TypeError):
        return call
    if isinstance(v, float) and not math.isfinite(v):
        return call
    return ir.Const(v, fn.result, call.span)


def stratify(concepts: Sequence[ir.Rule]) -> tuple[ir.Stratum, ...]:
    """Strongly connected components of the predicate graph, dependencies first (Tarjan)."""
    by_pred: dict[str, list[ir.Rule]] = {}
    for c in concepts:
        by_pred.setdefault(c.name, []).append(c)
    graph = {p: sorted({d for c in cs for d in c.reads if d in by_pred}) for p, cs in by_pred.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[ir.Stratum] = []

    def visit(p: str) -> None:
        index[p] = low[p] = len(index)
        stack.append(p)
        on_stack.add(p)
        for d in graph[p]:
            if d not in index:
                visit(d)
                low[p] = min(low[p], low[d])
            elif d in on_stack:
                low[p] = min(low[p], index[d])
        if low[p] == index[p]:
            group = []
            while True:
                q = stack.pop()
                on_stack.discard(q)
                group.append(q)
                if q == p:
                    break
            recursive = len(group) > 1 or p in graph[p]
            preds = tuple(sorted(group))
            out.append(ir.Stratum(tuple(c for q in preds for c in by_pred[q]), preds, recursive))

    for p in by_pred:
        if p not in index:
            visit(p)
    return tuple(out)


def lower_elements(
    concepts: Iterable[Concept],
    motives: Iterable[Motive],
    skills: Iterable[Skill],
    processes: Iterable[Process],
    controls: Mapping[str, tuple[str, ...]],
    limits: Mapping[str, Mapping[str, tuple[float, float]]] | None = None,
) -> tuple[ir.Program, list[PugError]]:
    """The program of these elements and every problem found (the program is only usable without)."""
    lw = Lowering()
    rules = [lw.concept(c, i) for i, c in enumerate(concepts)]
    skills = tuple(skills)
    composites, aims, problems = lower_composites(skills)
    program = ir.Program(
        stratify(rules),
        tuple(lw.motive(m, i) for i, m in enumerate(motives)),
        {s.name: lw.skill(s, i) for i, s in enumerate(skills) if s.order is None},
        tuple(lw.process(p, i) for i, p in enumerate(processes)),
        dict(controls),
        {t: dict(by_attr) for t, by_attr in (limits or {}).items()},
        composites,
        aims,
    )
    return program, lw.errors + problems


def lower_expr(e: syn.Expr, variables: Mapping[str, Type] | None = None) -> tuple[ir.Expr, list[PugError]]:
    """One expression over the given variables (slots in the order given): for tests and tools."""
    lw = Lowering()
    scope = _Scope()
    for name, t in (variables or {}).items():
        scope.add(name, t)
    return lw.expr(e, scope), lw.errors
