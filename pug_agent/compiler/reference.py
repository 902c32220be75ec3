"""The reference semantics: what a program means, written as plainly as possible.

This is the definition the backends are tested against (tests/compiler/test_differential.py),
and the slow path they fall back on for a match whose fast evaluation failed, so that every
diagnostic comes from here.  It walks the IR directly: nested-loop joins over a
:class:`~pug_agent.memory.Memory`, expressions evaluated node by node with every check.

Rules of evaluation (docs/semantics.md):

- every argument of a function is evaluated, left to right, before the function applies; only
  ``and``, ``or`` and ``cond`` leave some unevaluated;
- a function fails on an argument of the wrong type (a name where a number is needed), where it
  is not defined (division by zero, log of a non-positive number, square root of a negative),
  and when its result is not a finite number (overflow): a number that is not finite is never a
  value.  A failure rejects that one match and is reported as a :class:`Diagnostic` at the
  location of the failing expression;
- a veracity is clamped to [0, 1]; of several matches giving one instance the highest veracity
  wins, ties going to the smaller head attributes (:func:`attrs_rank`), so that nothing depends
  on the order of the percepts.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any

from pug_agent.compiler import ir
from pug_agent.compiler.builtins import EvaluationError, Type, is_number
from pug_agent.errors import InternalError, PugError, Span
from pug_agent.inference import BeliefState, Diagnostic, InstanceKey
from pug_agent.memory import AttrValue, Entity, EntityId, Memory, PerceptList, check_percepts, format_id
from pug_agent.motives import Contribution, Ledger, UtilityEntry, goals
from pug_agent.pid import NONE, Track, advance
from pug_agent.pid import Memory as Remembered
from pug_agent.processes import Changes, Prediction
from pug_agent.results import CycleResult
from pug_agent.skills import Controls, Intention, IntentionResult

MAX_RECURSIVE_PASSES = 64
_MISSING = object()
Env = list[Any]


class MatchError(InternalError):
    """One expression failed on one match: where, and why (caught and made a diagnostic; one that
    escaped would be a bug of pug)."""

    def __init__(self, span: Span | None, message: str) -> None:
        super().__init__(message)
        self.span = span
        self.message = message

    def diagnostic(self, rule: ir.Rule) -> Diagnostic:
        where = self.span.where() if self.span is not None else rule.where()
        return Diagnostic(where, f"{rule.title()}: {self.message}")


def _show(v: object) -> str:
    if isinstance(v, str):
        return f"the name {v}"
    return repr(v)


# --------------------------------------------------------------------------- expressions


def evaluate(e: ir.Expr, env: Env) -> Any:
    """The value of ``e`` on one match, or :class:`MatchError`."""
    if isinstance(e, ir.Const):
        return e.value
    if isinstance(e, ir.Var):
        return env[e.slot]
    if isinstance(e, ir.Cond):
        for test, value in e.clauses:
            if evaluate(test, env):
                return evaluate(value, env)
        return evaluate(e.default, env)
    fn = e.fn
    if fn.lazy:  # and, or
        stop = fn.name == "or"  # the value that decides
        for a in e.args:
            if evaluate(a, env) is stop:
                return stop
        return not stop
    values = [evaluate(a, env) for a in e.args]
    if fn.arg is Type.NUM:
        for i, v in enumerate(values):
            if fn.written(i) and not is_number(v):
                raise MatchError(e.span, f"'{fn.name}' expects a number, found {_show(v)}")
    try:
        out = fn.scalar(*values)
    except EvaluationError as f:
        raise MatchError(e.span, f.message) from None
    if out.__class__ is float and not math.isfinite(out):
        raise MatchError(e.span, f"the result of '{fn.name}' is not a finite number (overflow)")
    return out


def number(e: ir.Expr, env: Env, what: str) -> float:
    """A value that must be a number (a veracity, utility, control or change)."""
    v = evaluate(e, env)
    if not is_number(v):
        raise MatchError(e.span, f"{what} is not a number: {v!r}")
    return float(v)


def make_id(spec: ir.IdSpec, env: Env, span: Span | None) -> EntityId:
    parts = []
    for t in spec.terms:
        v = t.value if isinstance(t, ir.Const) else env[t.slot]
        if not isinstance(v, str):
            raise MatchError(span, f"an id is made of names, found {_show(v)}")
        parts.append(v)
    return tuple(parts) if spec.compound else parts[0]


def attrs_rank(attrs: Mapping[str, AttrValue]) -> tuple[tuple[str, tuple[int, Any]], ...]:
    """The order that breaks ties between equally good matches: attribute by attribute (by name),
    numbers before names, smaller first."""
    return tuple(sorted((k, _rank(v)) for k, v in attrs.items()))


def _rank(v: object) -> tuple[int, Any]:
    if is_number(v):
        return (0, v)
    return (1, v) if isinstance(v, str) else (2, repr(v))


# --------------------------------------------------------------------------- joins


def run_steps(steps: Sequence[ir.Step], env: Env) -> bool:
    """Run binds and tests in order; False when a test does not hold.  Failures raise :class:`MatchError`."""
    for s in steps:
        if isinstance(s, ir.Bind):
            env[s.slot] = evaluate(s.expr, env)
        elif not evaluate(s.expr, env):
            return False
    return True


def lookup_id(m: ir.Match, env: Env) -> EntityId:
    assert m.ids is not None
    parts = [t.value if t.op is ir.Op.CONST else env[t.slot] for t in m.ids]
    return tuple(parts) if m.compound else parts[0]  # type: ignore[arg-type,return-value]  # names, or never found


def match_entity(m: ir.Match, ent: Entity, env: Env) -> bool:
    """Whether ``ent`` matches element ``m`` given ``env``, binding its new variables into ``env``."""
    if m.ids is not None and not m.lookup:
        ident = ent.id
        if m.compound:
            if not isinstance(ident, tuple) or len(ident) != len(m.ids):
                return False
            parts: Sequence[object] = ident
        else:
            if isinstance(ident, tuple):
                return False
            parts = (ident,)
        for t, part in zip(m.ids, parts, strict=True):
            if not _term(t, part, env):
                return False
    for name, t in m.attrs:
        v = ent.veracity if name == "veracity" else ent.attrs.get(name, _MISSING)
        if v is _MISSING or not _term(t, v, env):
            return False
    return True


def _term(t: ir.Term, v: object, env: Env) -> bool:
    if t.op is ir.Op.BIND:
        env[t.slot] = v
        return True
    want = t.value if t.op is ir.Op.CONST else env[t.slot]
    return bool(v == want)


def resume(rule: ir.Rule, k: int, env: Env, memory: Memory, diagnostics: list[Diagnostic]) -> Iterator[Env]:
    """Every match of ``rule`` extending ``env``, in which element ``k`` has just matched (-1:
    none yet): the steps after element ``k``, then the elements after it.  A step that fails
    rejects that partial match with a diagnostic.  Each match is yielded as a fresh list."""
    join = rule.join
    steps = join.before if k < 0 else join.after[k]
    try:
        if not run_steps(steps, env):
            return
    except MatchError as f:
        diagnostics.append(f.diagnostic(rule))
        return
    if k + 1 == len(join.matches):
        yield env
        return
    m = join.matches[k + 1]
    if m.lookup:
        ent = memory.get(m.type, lookup_id(m, env))
        candidates: Sequence[Entity] = () if ent is None else (ent,)
    else:
        candidates = memory.of_type(m.type)
    for ent in candidates:
        nxt = list(env)
        if match_entity(m, ent, nxt):
            yield from resume(rule, k + 1, nxt, memory, diagnostics)


def pinned(rule: ir.Rule, entities: Sequence[Entity], env: Env) -> tuple[Env | None, int, MatchError | None]:
    """The reference on one tuple of entities, one per element, as :func:`matches` would meet
    it: the completed environment (None if a test does not hold or a step fails), the element
    after which it stopped (-1: before the first) and the failure, if one."""
    join = rule.join
    try:
        if not run_steps(join.before, env):
            return None, -1, None
    except MatchError as f:
        return None, -1, f
    for k, (m, ent) in enumerate(zip(join.matches, entities, strict=True)):
        if not match_entity(m, ent, env):
            return None, k, None
        try:
            if not run_steps(join.after[k], env):
                return None, k, None
        except MatchError as f:
            return None, k, f
    return env, len(join.matches) - 1, None


def matches(
    rule: ir.Rule, memory: Memory, diagnostics: list[Diagnostic], env: Env | None = None
) -> Iterator[Env]:
    return resume(rule, -1, env if env is not None else [None] * len(rule.slots), memory, diagnostics)


# --------------------------------------------------------------------------- the emitters, one per kind


def better(
    v: float, attrs: Mapping[str, AttrValue], old: tuple[float, Mapping[str, AttrValue]] | None
) -> bool:
    """Does a match with value ``v`` and head ``attrs`` beat the best so far (``old``: value, attrs)?"""
    return old is None or v > old[0] or (v == old[0] and attrs_rank(attrs) < attrs_rank(old[1]))


def concept_instance(rule: ir.Rule, env: Env) -> tuple[EntityId, float, dict[str, AttrValue]]:
    """One match's instance: its id, clamped veracity and head attributes, or :class:`MatchError`."""
    assert rule.head is not None and rule.value is not None
    v = number(rule.value, env, "veracity")
    v = 0.0 if v < 0.0 else (1.0 if v > 1.0 else v)
    attrs = {name: evaluate(e, env) for name, e in rule.head.attrs}
    return make_id(rule.head.id, env, rule.head.span), v, attrs


def motive_instance(rule: ir.Rule, env: Env) -> tuple[EntityId, float, dict[str, AttrValue]]:
    """One match of a motive: the instance's id, the utility and the head attributes."""
    assert rule.head is not None and rule.value is not None
    u = number(rule.value, env, "utility")
    attrs = {name: evaluate(e, env) for name, e in rule.head.attrs}
    return make_id(rule.head.id, env, rule.head.span), u, attrs


Store = dict[EntityId, tuple[float, dict[str, AttrValue]]]  # one predicate's (or motive's) best per id
Bests = Mapping[EntityId, tuple[float, dict[str, AttrValue]]]  # a Store, or a view that reads like one


def keep_best(store: Store, ident: EntityId, v: float, attrs: dict[str, AttrValue]) -> None:
    if better(v, attrs, store.get(ident)):
        store[ident] = (v, attrs)


def outputs_of(rule: ir.Rule, env: Env, what: str) -> list[tuple[tuple[str, EntityId], str, float]]:
    """Every (entity, attribute, value) of a skill's controls or a process's changes on one match."""
    out = []
    for o in rule.outputs:
        key = (o.type, make_id(o.id, env, o.span))
        for name, e in o.attrs:
            out.append((key, name, number(e, env, f"{what} ^{name}")))
    return out


# --------------------------------------------------------------------------- what matches add up to


def utility_entries(
    motives: Sequence[ir.Rule],
    bests: Sequence[Bests],
    ledger: Ledger,
    attrs_of: Callable[[InstanceKey], dict[str, AttrValue] | None],
) -> dict[InstanceKey, UtilityEntry]:
    """Each rated instance's utility this cycle, from each motive's best match per instance.

    Motives with one head add up; an achievement pays an instance once (not when the ledger says
    it has paid, nor while its utility is 0: then it is still pending).  An entry's attributes are
    the inferred instance's (``attrs_of``), else those of the first motive's best match.
    """
    entries: dict[InstanceKey, UtilityEntry] = {}
    paid = ledger.paid
    for rule, best in zip(motives, bests, strict=True):
        motive = rule.source
        for ident, (u, attrs) in best.items():
            key = (rule.name, ident)
            entry = entries.get(key)
            if entry is None:
                have = attrs_of(key)
                entry = entries[key] = UtilityEntry(key, dict(have if have is not None else attrs))
            if not rule.achievement:
                entry.contributions.append(Contribution(motive, u))  # type: ignore[arg-type]  # the IR rule stands for the motive in its contributions
                entry.utility += u
            elif (rule.index, key) in paid:
                entry.contributions.append(Contribution(motive, 0.0))  # type: ignore[arg-type]  # the IR rule stands for the motive in its contributions
            elif u != 0.0:
                entry.contributions.append(Contribution(motive, u, paid_now=True))  # type: ignore[arg-type]  # the IR rule stands for the motive in its contributions
                entry.utility += u
            else:
                entry.pending_achievement = True
                entry.contributions.append(Contribution(motive, 0.0))  # type: ignore[arg-type]  # the IR rule stands for the motive in its contributions
    return entries


def utility_totals(
    motives: Sequence[ir.Rule], bests: Sequence[Bests], ledger: Ledger, dt: float = 1.0
) -> tuple[dict[InstanceKey, float], set[InstanceKey]]:
    """What :func:`utility_entries` says in short: each instance's utility this cycle when it is not
    0 (maintenance scaled by ``dt``, the step in cycles), and the instances an achievement motive
    has still to pay.  The same sums, in the same order."""
    util: dict[InstanceKey, float] = {}
    scaled: dict[InstanceKey, float] = {}
    pending: set[InstanceKey] = set()
    paid = ledger.paid
    get = util.get
    if dt == 1.0:  # the scaled sums are the sums (the common case, made fast)
        # A 0 adds nothing to a sum (x + 0.0 is x, and a sum of -0.0 is dropped as 0 either way), so
        # only the utilities that are not 0 are summed: the same sums, in the same order.
        for rule, best in zip(motives, bests, strict=True):
            name = rule.name
            if not rule.achievement:
                for ident, rec in best.items():
                    u = rec[0]
                    if u != 0.0:
                        key = (name, ident)
                        util[key] = get(key, 0.0) + u
                continue
            index = rule.index
            for ident, rec in best.items():
                key = (name, ident)
                if paid and (index, key) in paid:
                    continue
                u = rec[0]
                if u == 0.0:
                    pending.add(key)
                else:
                    util[key] = get(key, 0.0) + u
        return {k: v for k, v in util.items() if v != 0.0}, pending
    for rule, best in zip(motives, bests, strict=True):
        name = rule.name
        for ident, (u, _) in best.items():
            key = (name, ident)
            if not rule.achievement:
                util[key] = util.get(key, 0.0) + u
                scaled[key] = scaled.get(key, 0.0) + u * dt
            elif (rule.index, key) in paid:
                util.setdefault(key, 0.0)
                scaled.setdefault(key, 0.0)
            elif u != 0.0:
                util[key] = util.get(key, 0.0) + u
                scaled[key] = scaled.get(key, 0.0) + u
            else:
                pending.add(key)
                util.setdefault(key, 0.0)
                scaled.setdefault(key, 0.0)
    return {k: v for k, v in scaled.items() if v != 0.0}, pending  # not 0 once scaled


def payments(motives: Sequence[ir.Rule], bests: Sequence[Bests], ledger: Ledger) -> Ledger:
    """The ledger after this cycle: every achievement whose utility is not 0 and had not paid."""
    new = ledger.copy()
    paid = ledger.paid
    for rule, best in zip(motives, bests, strict=True):
        if rule.achievement:
            for ident, (u, _) in best.items():
                key = (rule.index, (rule.name, ident))
                if u != 0.0 and key not in paid:
                    new.paid.add(key)
    return new


def target_activation(rule: ir.Rule, env: Env, veracity: Callable[[InstanceKey], float]) -> float | None:
    """A skill's activation from its arguments alone, when they name its target (else None)."""
    target = rule.target
    assert target is not None
    known = set(rule.args)
    if not all(isinstance(t, ir.Const) or t.slot in known for t in target.id.terms):
        return None
    try:
        return 1.0 - veracity((target.type, make_id(target.id, env, target.span)))
    except MatchError:  # an argument that is not a name: no instance has that id
        return 1.0


def skill_match(
    rule: ir.Rule, env: Env, veracity: Callable[[InstanceKey], float]
) -> tuple[float, list[tuple[tuple[str, EntityId], str, float]]]:
    """One match of a skill: its mismatch (one minus its target's veracity) and its controls."""
    target = rule.target
    assert target is not None and rule.mismatch is not None
    mismatch = 1.0 - veracity((target.type, make_id(target.id, env, target.span)))
    env[rule.mismatch] = mismatch
    return mismatch, outputs_of(rule, env, "control")


def remember(rule: ir.Rule, env: Env, result: IntentionResult, memory: Remembered) -> Track:
    """A PID skill's intention this cycle: its track from its memory and its activation (the
    mismatch of the target its arguments name), into its result and its slots of ``env``."""
    track = result.memory = advance(memory.get(result.intention), result.activation, rule.integral_limit)
    if rule.integral is not None:
        env[rule.integral] = track.integral
    if rule.rate is not None:
        env[rule.rate] = track.rate
    return track


def add_controls(
    result: IntentionResult,
    totals: Controls,
    mismatch: float,
    produced: Sequence[tuple[tuple[str, EntityId], str, float]],
) -> None:
    """An applicable match: the activation is the largest mismatch; controls add up."""
    if not result.applicable or mismatch > result.activation:
        result.activation = mismatch
    result.applicable = True
    for ent, name, v in produced:
        mine = result.controls.setdefault(ent, {})
        mine[name] = mine.get(name, 0.0) + v
        total = totals.setdefault(ent, {})
        total[name] = total.get(name, 0.0) + v


def add_changes(
    totals: Changes,
    predictions: list[Prediction] | None,
    rule: ir.Rule,
    env: Env,
    produced: Sequence[tuple[tuple[str, EntityId], str, float]],
) -> None:
    """A process's match: its changes add up per entity and attribute, and may be recorded."""
    for ent, name, v in produced:
        total = totals.setdefault(ent, {})
        total[name] = total.get(name, 0.0) + v
    if predictions is not None:
        mine: Changes = {}
        for ent, name, v in produced:
            d = mine.setdefault(ent, {})
            d[name] = d.get(name, 0.0) + v
        predictions.append(Prediction(rule.name, tuple(env[i] for i in rule.args), mine))


def control_totals(program: ir.Program, percepts: Sequence[Entity]) -> Controls:
    """Every declared control attribute of every perceived entity of its type, at 0."""
    totals: Controls = {}
    for decl_type, attrs in program.controls.items():
        for p in percepts:
            if p.type == decl_type:
                totals[(p.type, p.id)] = dict.fromkeys(attrs, 0.0)
    return totals


def limited(v: float, lo: float, hi: float) -> float:
    """A summed control within its limits: ``hi`` above them, ``lo`` below (NaN stays NaN, as
    numpy's ``minimum`` and ``maximum`` keep it)."""
    return hi if v > hi else lo if v < lo else v


def limit_controls(program: ir.Program, totals: Controls) -> Controls:
    """The cycle's summed controls, each kept within its declared limits (in place): what is
    written onto the entities, predicted from and acted on.  An intention's own controls are
    its contribution to the sums and are not limited."""
    if program.limits:
        for (t, _), values in totals.items():
            for name, (lo, hi) in program.limits.get(t, {}).items():
                v = values.get(name)
                if v is not None:
                    values[name] = limited(v, lo, hi)
    return totals


# --------------------------------------------------------------------------- the cycle


class Reference:
    """A program run by the reference semantics."""

    def __init__(self, program: ir.Program, threshold: float = 0.5) -> None:
        self.program = program
        self.threshold = threshold

    # ------------------------------------------------------------------ beliefs

    def infer(self, percepts: Sequence[Entity]) -> BeliefState:
        percepts = check_percepts(percepts)
        memory = Memory(percepts)
        instances: dict[InstanceKey, Entity] = {}
        diagnostics: list[Diagnostic] = []
        threshold = self.threshold
        for stratum in self.program.strata:
            if stratum.recursive:
                found = self._fixpoint(stratum, memory, diagnostics)
            else:
                found = {}
                for rule in stratum.rules:
                    self._instances(rule, memory, found, diagnostics)
            instances.update(found)
            for inst in found.values():
                if inst.veracity >= threshold:
                    memory.add(inst)
        return BeliefState(list(percepts), memory, instances, threshold, diagnostics)

    def _instances(
        self, rule: ir.Rule, memory: Memory, out: dict[InstanceKey, Entity], diagnostics: list[Diagnostic]
    ) -> None:
        for env in matches(rule, memory, diagnostics):
            try:
                ident, v, attrs = concept_instance(rule, env)
            except MatchError as f:
                diagnostics.append(f.diagnostic(rule))
                continue
            key = (rule.name, ident)
            old = out.get(key)
            if better(v, attrs, (old.veracity, old.attrs) if old is not None else None):
                out[key] = Entity(rule.name, ident, attrs, v)

    def _fixpoint(
        self, stratum: ir.Stratum, memory: Memory, diagnostics: list[Diagnostic]
    ) -> dict[InstanceKey, Entity]:
        found: dict[InstanceKey, Entity] = {}
        for _ in range(MAX_RECURSIVE_PASSES):
            new = dict(found)
            for rule in stratum.rules:
                self._instances(rule, memory, new, diagnostics)
            if new == found:
                return found
            found = new
            for t in stratum.predicates:
                memory.remove_type(t)
            for inst in found.values():
                if inst.veracity >= self.threshold:
                    memory.add(inst)
        message = f"recursive concepts did not settle in {MAX_RECURSIVE_PASSES} passes"
        diagnostics.append(Diagnostic(stratum.rules[0].where(), message))
        return found

    # ------------------------------------------------------------------ utilities

    def bests(self, state: BeliefState) -> list[Store]:
        out = []
        for rule in self.program.motives:
            best: Store = {}
            for env in matches(rule, state.memory, state.diagnostics):
                try:
                    ident, u, attrs = motive_instance(rule, env)
                except MatchError as f:
                    state.diagnostics.append(f.diagnostic(rule))
                    continue
                keep_best(best, ident, u, attrs)
            out.append(best)
        return out

    def utilities(self, state: BeliefState, ledger: Ledger) -> tuple[dict[InstanceKey, UtilityEntry], Ledger]:
        bests = self.bests(state)
        motives = self.program.motives

        def attrs_of(key: InstanceKey) -> dict[str, AttrValue] | None:
            inst = state.instances.get(key)
            return None if inst is None else inst.attrs

        return utility_entries(motives, bests, ledger, attrs_of), payments(motives, bests, ledger)

    # ------------------------------------------------------------------ controls

    def check(self, intentions: Sequence[Intention]) -> None:
        check_intentions(self.program, intentions)

    def execute(
        self, state: BeliefState, intentions: Sequence[Intention], memory: Remembered = NONE
    ) -> tuple[list[IntentionResult], Controls]:
        self.check(intentions)
        totals = control_totals(self.program, state.percepts)
        results = []
        for intention in intentions:
            rule = self.program.skills[intention.skill]
            env: Env = [None] * len(rule.slots)
            for slot, value in zip(rule.args, intention.args, strict=True):
                env[slot] = value
            result = IntentionResult(intention, False, 0.0)
            first = target_activation(rule, env, state.veracity)
            if first is not None:
                result.activation = first
            if rule.remembers:
                remember(rule, env, result, memory)
            for e in matches(rule, state.memory, state.diagnostics, env):
                try:
                    mismatch, produced = skill_match(rule, e, state.veracity)
                except MatchError as f:
                    state.diagnostics.append(f.diagnostic(rule))
                    continue
                add_controls(result, totals, mismatch, produced)
            results.append(result)
        return results, limit_controls(self.program, totals)

    # ------------------------------------------------------------------ predictions

    def project(
        self, state: BeliefState, controls: Controls, *, record: bool = True
    ) -> tuple[list[Prediction], Changes, list[Entity]]:
        percepts = with_controls(state.percepts, controls)
        memory = Memory(percepts)
        for b in state.beliefs():
            memory.add(b)
        totals: Changes = {}
        predictions: list[Prediction] | None = [] if record else None
        for rule in self.program.processes:
            for env in matches(rule, memory, state.diagnostics):
                try:
                    produced = outputs_of(rule, env, "change")
                except MatchError as f:
                    state.diagnostics.append(f.diagnostic(rule))
                    continue
                add_changes(totals, predictions, rule, env, produced)
        return predictions or [], totals, apply_changes(percepts, totals, state.diagnostics)

    # ------------------------------------------------------------------ one cycle

    def cycle(
        self,
        percepts: Sequence[Entity],
        intentions: Sequence[Intention] = (),
        ledger: Ledger | None = None,
        *,
        record: bool = True,
        memory: Remembered | None = None,
    ) -> CycleResult:
        self.check(intentions)
        state = self.infer(percepts)
        entries, new_ledger = self.utilities(state, ledger or Ledger())
        results, controls = self.execute(state, intentions, memory or NONE)
        predictions, changes, next_percepts = self.project(state, controls, record=record)
        return CycleResult(
            state,
            entries,
            goals(state, entries),
            results,
            controls,
            predictions,
            changes,
            next_percepts,
            new_ledger,
            state.diagnostics,
        )


def check_intentions(program: ir.Program, intentions: Sequence[Intention]) -> None:
    """Raise :class:`PugError` for an intention naming no skill or with the wrong number of arguments."""
    for i in intentions:
        rule = program.skills.get(i.skill)
        comp = program.composites.get(i.skill)
        if rule is None and comp is None:
            known = ", ".join(sorted([*program.skills, *program.composites])) or "none"
            raise PugError(f"intention {i}: no skill named '{i.skill}' (skills: {known})")
        names = comp.args if comp is not None else tuple(rule.slots[s] for s in rule.args)  # type: ignore[union-attr]  # one of the two is there
        if len(i.args) != len(names):
            raise PugError(
                f"intention {i}: skill {i.skill} takes {len(names)} argument(s) ({' '.join(names)}), "
                f"got {len(i.args)}",
                comp.span if comp is not None else rule.span,  # type: ignore[union-attr]  # one of the two is there
            )


def with_controls(percepts: Sequence[Entity], controls: Controls) -> list[Entity]:
    """The percepts with this cycle's control values written onto their entities."""
    out = []
    for p in percepts:
        values = controls.get((p.type, p.id))
        out.append(Entity(p.type, p.id, {**p.attrs, **values}, p.veracity) if values else p)
    return out


def apply_changes(
    percepts: Sequence[Entity], changes: Changes, diagnostics: list[Diagnostic] | None = None
) -> PerceptList:
    """New percepts with each summed change added (an attribute not yet a number starts at 0).

    A sum that is not a finite number leaves the attribute as it was, with a diagnostic.
    """
    out = []
    for p in percepts:
        delta = changes.get((p.type, p.id))
        if delta:
            attrs = dict(p.attrs)
            for attr, d in delta.items():
                old = attrs.get(attr, 0.0)
                new = (old if is_number(old) else 0.0) + d  # type: ignore[operator]  # is_number narrows old to a float
                if math.isfinite(new):
                    attrs[attr] = new
                elif diagnostics is not None:
                    message = f"the change of ^{attr} of ({p.type} ^id {format_id(p.id)}) overflows"
                    diagnostics.append(Diagnostic("<changes>", message))
            p = Entity(p.type, p.id, attrs, p.veracity)
        out.append(p)
    return PerceptList(out)
