"""Matching typed elements against memory, with shared variables.

A rule's elements, tests and binds are compiled once into a :class:`MatchPlan`:
variables get slots in an environment list, each element becomes a scan (or,
when its ``^id`` is already bound, a single index lookup), and each test or
bind runs right after the element that binds its last variable.  The matcher
is a nested-loop join in the written order of the elements; because bound ids
are looked up rather than scanned, a rule that pairs one entity with each of N
others costs O(N), not O(N^2).

The matcher knows nothing of any domain: types and attributes are just names.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from pug_agent import expressions as ex
from pug_agent.language.elements import Bind, IdPattern, Pattern
from pug_agent.memory import Entity, EntityId, Memory

_MISSING = object()

# attribute operations, run on each candidate entity
_CONST, _CHECK, _BIND = 0, 1, 2


@dataclass(frozen=True, slots=True)
class IdOp:
    """How to treat an element's ``^id``: a lookup when fully known, else per-term checks."""

    lookup: Callable[[list[Any]], EntityId] | None  # computes the id from the env
    terms: tuple[tuple[int, Any], ...]  # (op, slot-or-const) per id term, when scanning
    compound: bool


@dataclass(frozen=True, slots=True)
class Step:
    type: str
    id_op: IdOp | None
    attr_ops: tuple[tuple[str, int, Any], ...]
    after: tuple[tuple[int, Any], ...]  # ("bind", slot, fn) or ("test", fn) run after this step
    veracity_slot: int | None  # ^veracity ?v binds the entity's veracity


_AFTER_BIND, _AFTER_TEST = 0, 1


class MatchPlan:
    """A compiled conjunction of elements, tests and binds over a slot environment."""

    def __init__(
        self,
        elements: Sequence[Pattern],
        tests: Sequence[ex.Expr] = (),
        binds: Sequence[Bind] = (),
        prebound: Sequence[str] = (),
        extra: Sequence[str] = (),
    ) -> None:
        self.slots: dict[str, int] = {}
        for name in prebound:
            self._slot(name)
        bound: set[str] = set(prebound)
        pending_binds = list(binds)
        pending_tests = list(tests)
        steps: list[Step] = []
        pre_after = self._ready(bound, pending_binds, pending_tests)
        for element in elements:
            id_op = self._id_op(element.id, bound)
            attr_ops: list[tuple[str, int, Any]] = []
            bind_ops: list[tuple[str, int, Any]] = []
            veracity_slot = None
            for name, term in element.attrs:
                if isinstance(term, ex.Var):
                    if name == "veracity":
                        veracity_slot = self._slot(term.name)
                        bound.add(term.name)
                    elif term.name in bound:
                        attr_ops.append((name, _CHECK, self._slot(term.name)))
                    else:
                        bind_ops.append((name, _BIND, self._slot(term.name)))
                        bound.add(term.name)
                else:
                    assert isinstance(term, ex.Const)
                    attr_ops.append((name, _CONST, term.value))
            after = self._ready(bound, pending_binds, pending_tests)
            steps.append(Step(element.type, id_op, tuple(attr_ops + bind_ops), after, veracity_slot))
        if pending_binds or pending_tests:  # the form builder reports unbound variables first
            raise ValueError("unbound variables in a rule")
        for name in extra:
            self._slot(name)
        # the last slot holds the run's list of evaluation errors (a test or bind that failed)
        self.error_slot = self._slot("%errors")
        self.pre_after = pre_after
        self.steps = tuple(steps)
        self.size = len(self.slots)
        scan: Scan = _emit
        for step in reversed(self.steps):
            scan = _make_scan(step, scan, last=scan is _emit)
        self._entry = scan

    def _slot(self, name: str) -> int:
        if name not in self.slots:
            self.slots[name] = len(self.slots)
        return self.slots[name]

    def _id_op(self, pattern: IdPattern | None, bound: set[str]) -> IdOp | None:
        if pattern is None:
            return None
        terms = pattern.terms
        known = all(isinstance(t, ex.Const) or t.name in bound for t in terms)
        if known:
            getters = [self._term_getter(t) for t in terms]
            lookup: Callable[[list[Any]], EntityId]
            if not pattern.compound:
                g = getters[0]
                lookup = g  # type: ignore[assignment]  # one id part's getter gives the id itself
            elif len(getters) == 2:
                g0, g1 = getters
                lookup = lambda e: (g0(e), g1(e))  # type: ignore[assignment,return-value]  # two id parts: a compound id
            else:
                lookup = lambda e: tuple(g(e) for g in getters)  # type: ignore[misc]  # id parts are str; the getters are typed Any
            return IdOp(lookup, (), pattern.compound)
        ops = []
        for t in terms:
            if isinstance(t, ex.Const):
                ops.append((_CONST, t.value))
            elif t.name in bound:
                ops.append((_CHECK, self._slot(t.name)))
            else:
                ops.append((_BIND, self._slot(t.name)))
                bound.add(t.name)
        return IdOp(None, tuple(ops), pattern.compound)

    def _term_getter(self, t: ex.Var | ex.Const) -> Callable[[list[Any]], object]:
        if isinstance(t, ex.Const):
            v = t.value
            return lambda e: v
        i = self.slots[t.name]
        return lambda e: e[i]

    def _ready(
        self, bound: set[str], binds: list[Bind], tests: list[ex.Expr]
    ) -> tuple[tuple[int, Any], ...]:
        """Binds and tests whose variables are all bound now, removed from the pending lists."""
        out: list[tuple[int, Any]] = []
        progress = True
        while progress:
            progress = False
            for b in list(binds):
                if all(v.name in bound for v in ex.variables(b.expr)):
                    fn = ex.compile_expr(b.expr, self.slots)
                    out.append((_AFTER_BIND, (self._slot(b.var.name), fn)))
                    bound.add(b.var.name)
                    binds.remove(b)
                    progress = True
        for t in list(tests):
            if all(v.name in bound for v in ex.variables(t)):
                out.append((_AFTER_TEST, ex.compile_expr(t, self.slots)))
                tests.remove(t)
        return tuple(out)

    def compile(self, expr: ex.Expr) -> ex.Compiled:
        return ex.compile_expr(expr, self.slots)

    def new_env(self) -> list[Any]:
        env: list[Any] = [None] * self.size
        env[self.error_slot] = []
        return env

    def run(self, memory: Memory, env: list[Any], emit: Callable[[list[Any]], None]) -> list[str]:
        """Call ``emit(env)`` once per match; ``env`` is reused, so copy what must be kept.

        A test or bind that fails to evaluate (division by zero, a name compared with a
        number) rejects that match only; the messages are returned for the caller to report.
        """
        errors: list[str] = env[self.error_slot]
        if self.pre_after and not _after(self.pre_after, env):
            return errors
        self._entry(memory.by_type, memory.by_key, env, emit)
        return errors

    def matches(self, memory: Memory, env: list[Any] | None = None) -> list[list[Any]]:
        """Every match, as a copy of its environment (for tests and tools)."""
        out: list[list[Any]] = []
        self.run(memory, env if env is not None else self.new_env(), lambda e: out.append(list(e)))
        return out


# A scan runs one element over its candidates and calls the next scan per match;
# the last one calls the sink.  Built once per plan from closures (no code generation).
Sink = Callable[[list[Any]], None]
Scan = Callable[[dict[str, list[Entity]], dict[Any, Entity], list[Any], Sink], None]


def _emit(by_type: Any, by_key: Any, env: list[Any], sink: Sink) -> None:
    sink(env)


def _make_scan(step: Step, nxt: Scan, last: bool = False) -> Scan:
    t = step.type
    consts = tuple((n, x) for n, op, x in step.attr_ops if op == _CONST)
    checks = tuple((n, x) for n, op, x in step.attr_ops if op == _CHECK)
    binds = tuple((n, x) for n, op, x in step.attr_ops if op == _BIND)
    after = step.after
    vslot = step.veracity_slot
    missing = _MISSING

    def accept(ent: Entity, env: list[Any]) -> bool:
        attrs = ent.attrs
        for name, value in consts:
            if attrs.get(name, missing) != value:
                return False
        for name, slot in checks:
            if attrs.get(name, missing) != env[slot]:
                return False
        for name, slot in binds:
            v = attrs.get(name, missing)
            if v is missing:
                return False
            env[slot] = v
        if vslot is not None:
            env[vslot] = ent.veracity
        return not after or _after(after, env)

    id_op = step.id_op
    if id_op is not None and id_op.lookup is not None:
        lookup = id_op.lookup

        def scan_lookup(by_type: Any, by_key: Any, env: list[Any], sink: Sink) -> None:
            ent = by_key.get((t, lookup(env)))
            if ent is not None and accept(ent, env):
                nxt(by_type, by_key, env, sink)

        return scan_lookup
    if id_op is not None and not id_op.compound:
        (_, id_slot), = id_op.terms  # an unknown single id: always a new variable

        def scan_bind_id(by_type: Any, by_key: Any, env: list[Any], sink: Sink) -> None:
            # accept() inlined: this is the innermost loop of most rules
            for ent in by_type.get(t, ()):
                ident = ent.id
                if ident.__class__ is tuple:
                    continue
                attrs = ent.attrs
                for name, value in consts:
                    if attrs.get(name, missing) != value:
                        break
                else:
                    for name, slot in checks:
                        if attrs.get(name, missing) != env[slot]:
                            break
                    else:
                        for name, slot in binds:
                            v = attrs.get(name, missing)
                            if v is missing:
                                break
                            env[slot] = v
                        else:
                            env[id_slot] = ident
                            if vslot is not None:
                                env[vslot] = ent.veracity
                            if not after or _after(after, env):
                                if last:
                                    sink(env)
                                else:
                                    nxt(by_type, by_key, env, sink)

        return scan_bind_id
    if id_op is not None:
        op = id_op

        def scan_compound(by_type: Any, by_key: Any, env: list[Any], sink: Sink) -> None:
            for ent in by_type.get(t, ()):
                if _match_id(op, ent.id, env) and accept(ent, env):
                    nxt(by_type, by_key, env, sink)

        return scan_compound

    def scan_all(by_type: Any, by_key: Any, env: list[Any], sink: Sink) -> None:
        for ent in by_type.get(t, ()):
            if accept(ent, env):
                nxt(by_type, by_key, env, sink)

    return scan_all


def _after(ops: tuple[tuple[int, Any], ...], env: list[Any]) -> bool:
    try:
        for kind, payload in ops:
            if kind == _AFTER_BIND:
                slot, fn = payload
                env[slot] = fn(env)
            elif not payload(env):
                return False
    except (ArithmeticError, ValueError, TypeError) as exc:
        env[-1].append(str(exc))  # the error slot is always the last
        return False
    return True


def _match_id(op: IdOp, ident: EntityId, env: list[Any]) -> bool:
    terms = op.terms
    if op.compound:
        if not isinstance(ident, tuple) or len(ident) != len(terms):
            return False
        parts: Sequence[object] = ident
    else:
        if isinstance(ident, tuple):
            return False
        parts = (ident,)
    for (kind, x), part in zip(terms, parts, strict=True):
        if kind == _BIND:
            env[x] = part
        elif kind == _CHECK:
            if env[x] != part:
                return False
        elif part != x:
            return False
    return True
