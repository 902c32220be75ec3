"""Belief processing: conceptual inference to a fixpoint.

Concepts are grouped into strata by their dependencies (a concept that matches
beliefs of another concept comes after it); a stratum without recursion is one
pass, a recursive one repeats until its instances stop changing.  Every match
gives a graded *instance* of its head with a veracity; an instance is a held
*belief*, visible to later matching, when its veracity is at least the
threshold.  When several matches give the same instance, the one with the
highest veracity wins (see docs/semantics.md).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from pug_agent import expressions as ex
from pug_agent.language.elements import Concept, IdPattern, Pattern
from pug_agent.matching import MatchPlan
from pug_agent.memory import AttrValue, Entity, EntityId, Memory

InstanceKey = tuple[str, EntityId]
MAX_RECURSIVE_PASSES = 64


@dataclass(frozen=True)
class Diagnostic:
    """A problem found while running (not loading): an expression that failed on one match."""

    where: str
    message: str


def id_builder(pattern: IdPattern, plan: MatchPlan) -> Callable[[list[object]], EntityId]:
    """A function of the environment giving the id a pattern names."""
    terms = pattern.terms
    if all(isinstance(t, ex.Var) for t in terms):
        idx = [plan.slots[t.name] for t in terms]  # type: ignore[union-attr]  # every term is a Var (the all() above)
        if not pattern.compound:
            (i,) = idx
            return lambda e: e[i]  # type: ignore[return-value]  # the slot holds an id part (a str)
        if len(idx) == 2:
            i, j = idx
            return lambda e: (e[i], e[j])  # type: ignore[return-value]  # two id parts: a compound id
    getters = []
    for t in pattern.terms:
        if isinstance(t, ex.Const):
            v = t.value
            getters.append(lambda e, v=v: v)
        else:
            i = plan.slots[t.name]
            getters.append(lambda e, i=i: e[i])
    if not pattern.compound:
        return getters[0]
    if len(getters) == 2:
        g0, g1 = getters
        return lambda e: (g0(e), g1(e))
    return lambda e: tuple(g(e) for g in getters)


def attr_builder(pattern: Pattern, plan: MatchPlan) -> tuple[tuple[str, ex.Compiled], ...]:
    return tuple((name, plan.compile(expr)) for name, expr in pattern.attrs)


def attrs_maker(pattern: Pattern, plan: MatchPlan) -> Callable[[list[object]], dict[str, AttrValue]]:
    """A function of the environment giving a head's attribute values (specialised for 0 to 2)."""
    pairs = attr_builder(pattern, plan)
    if not pairs:
        return lambda e: {}
    if len(pairs) == 1:
        ((n0, f0),) = pairs
        return lambda e: {n0: f0(e)}
    if len(pairs) == 2:
        (n0, f0), (n1, f1) = pairs
        return lambda e: {n0: f0(e), n1: f1(e)}
    return lambda e: {name: fn(e) for name, fn in pairs}


def where(element: object) -> str:
    span = getattr(element, "span", None)
    return span.where() if span is not None else "<knowledge>"


def as_veracity(v: object) -> float:
    """Veracities are clamped to [0, 1]; a non-number is an evaluation error."""
    if isinstance(v, bool):
        return 1.0 if v else 0.0
    if not isinstance(v, (int, float)) or v != v:
        raise ex.EvaluationError(f"veracity is not a number: {v!r}")
    return 0.0 if v < 0.0 else (1.0 if v > 1.0 else float(v))


class CompiledConcept:
    def __init__(self, concept: Concept) -> None:
        self.concept = concept
        self.predicate = concept.head.type
        self.plan = MatchPlan(concept.elements, concept.tests, concept.binds)
        assert concept.head.id is not None
        self.make_id = id_builder(concept.head.id, self.plan)
        self.head_attrs = attrs_maker(concept.head, self.plan)
        self.veracity = self.plan.compile(concept.veracity)
        self.depends = {p.type for p in concept.elements}
        self.where = where(concept)

    def instances(
        self, memory: Memory, out: dict[InstanceKey, Entity], diagnostics: list[Diagnostic]
    ) -> None:
        predicate = self.predicate
        make_id, head_attrs, veracity = self.make_id, self.head_attrs, self.veracity
        value_where = where(self.concept.veracity)

        def emit(env: list[object]) -> None:
            try:
                v = veracity(env)
                if v.__class__ is not float or not 0.0 <= v <= 1.0:
                    v = as_veracity(v)
                attrs = head_attrs(env)
            except (ArithmeticError, ValueError, TypeError) as exc:
                diagnostics.append(Diagnostic(value_where, f"concept {predicate}: {exc}"))
                return
            ident = make_id(env)
            key = (predicate, ident)
            old = out.get(key)
            if old is None or v > old.veracity or (v == old.veracity and _later(attrs, old.attrs)):
                out[key] = Entity(predicate, ident, attrs, v)

        for message in self.plan.run(memory, self.plan.new_env(), emit):
            diagnostics.append(Diagnostic(self.where, f"concept {predicate}: {message}"))


def _later(a: dict[str, AttrValue], b: dict[str, AttrValue]) -> bool:
    """Order-independent tie-break between two equally veracious matches of one instance."""
    return sorted((k, repr(v)) for k, v in a.items()) < sorted((k, repr(v)) for k, v in b.items())


@dataclass
class BeliefState:
    """Percepts and inferred instances; ``memory`` holds percepts and held beliefs."""

    percepts: list[Entity]
    memory: Memory
    instances: dict[InstanceKey, Entity]
    threshold: float
    diagnostics: list[Diagnostic] = field(default_factory=list)

    def veracity(self, key: InstanceKey) -> float:
        inst = self.instances.get(key)
        return 0.0 if inst is None else inst.veracity

    def held(self, key: InstanceKey) -> bool:
        return self.veracity(key) >= self.threshold

    def beliefs(self) -> list[Entity]:
        t = self.threshold
        return [b for b in self.instances.values() if b.veracity >= t]


class Inference:
    """All concepts of a knowledge base, compiled and stratified."""

    def __init__(self, concepts: Sequence[Concept]) -> None:
        compiled = [CompiledConcept(c) for c in concepts]
        self.strata = _stratify(compiled)

    def run(self, percepts: Sequence[Entity], threshold: float = 0.5) -> BeliefState:
        memory = Memory(percepts)
        instances: dict[InstanceKey, Entity] = {}
        diagnostics: list[Diagnostic] = []
        for stratum, recursive in self.strata:
            if not recursive:
                found: dict[InstanceKey, Entity] = {}
                for c in stratum:
                    c.instances(memory, found, diagnostics)
            else:
                found = self._fixpoint(stratum, memory, threshold, diagnostics)
            instances.update(found)
            for inst in found.values():
                if inst.veracity >= threshold:
                    memory.add(inst)
        return BeliefState(list(percepts), memory, instances, threshold, diagnostics)

    def _fixpoint(
        self,
        stratum: Sequence[CompiledConcept],
        memory: Memory,
        threshold: float,
        diagnostics: list[Diagnostic],
    ) -> dict[InstanceKey, Entity]:
        found: dict[InstanceKey, Entity] = {}
        types = {c.predicate for c in stratum}
        for _ in range(MAX_RECURSIVE_PASSES):
            new = dict(found)
            for c in stratum:
                c.instances(memory, new, diagnostics)
            if new == found:
                return found
            found = new
            for t in types:
                memory.remove_type(t)
            for inst in found.values():
                if inst.veracity >= threshold:
                    memory.add(inst)
        message = f"recursive concepts did not settle in {MAX_RECURSIVE_PASSES} passes"
        diagnostics.append(Diagnostic(stratum[0].where, message))
        return found


def _stratify(concepts: list[CompiledConcept]) -> list[tuple[list[CompiledConcept], bool]]:
    """Strongly connected components of the predicate graph, dependencies first (Tarjan)."""
    by_pred: dict[str, list[CompiledConcept]] = {}
    for c in concepts:
        by_pred.setdefault(c.predicate, []).append(c)
    graph = {p: sorted({d for c in cs for d in c.depends if d in by_pred}) for p, cs in by_pred.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[tuple[list[CompiledConcept], bool]] = []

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
            members = [c for q in sorted(group) for c in by_pred[q]]
            out.append((members, recursive))

    for p in by_pred:
        if p not in index:
            visit(p)
    return out
