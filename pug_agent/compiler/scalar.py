"""The scalar backend: Python source generated from the IR for every rule and for the cycle,
compiled once when the knowledge is loaded.

Each rule becomes nested loops over the entities its elements match (a lookup where the id is
known), with its tests, binds and values as straight Python (:mod:`~pug_agent.compiler.pycode`).
Rules of one phase whose elements have the same shape share one loop nest, each reading the
attributes it needs from values read once.  A match whose fast code raises goes to the slow
path, the reference semantics from that element on (:mod:`~pug_agent.compiler.reference`), so
the results and diagnostics are the reference's whatever the fast code does.

Working memory is a :class:`~pug_agent.memory.WorkingMemory` of :class:`~pug_agent.memory.Entity`
values (percepts, then held beliefs that later rules match); instances are kept per predicate as
``id -> (veracity, attributes)`` and turned into entities only when read.
"""

from __future__ import annotations

import collections
import functools
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from pug_agent.compiler import ir
from pug_agent.compiler import reference as ref
from pug_agent.compiler.builtins import BUILTINS, is_number
from pug_agent.compiler.codegen import Lines, Namespace, compile_source
from pug_agent.compiler.pycode import Block, ExprCode
from pug_agent.compiler.reference import MatchError, Store
from pug_agent.inference import BeliefState, Diagnostic, InstanceKey
from pug_agent.memory import Entity, PerceptList, WorkingMemory, check_percepts
from pug_agent.motives import Ledger, UtilityEntry
from pug_agent.pid import NONE, Memory, Track, advance
from pug_agent.processes import Changes, Prediction
from pug_agent.results import CycleResult
from pug_agent.skills import Controls, Intention, IntentionResult

# --------------------------------------------------------------------------- slow paths


def slow_concept(
    rule: ir.Rule, k: int, env: list[Any], w: WorkingMemory, d: list[Diagnostic], s: Store
) -> None:
    for e in ref.resume(rule, k, env, w, d):  # type: ignore[arg-type]  # WorkingMemory answers as Memory does
        try:
            ident, v, attrs = ref.concept_instance(rule, e)
        except MatchError as f:
            d.append(f.diagnostic(rule))
            continue
        ref.keep_best(s, ident, v, attrs)


def slow_motive(
    rule: ir.Rule, k: int, env: list[Any], w: WorkingMemory, d: list[Diagnostic], b: Store
) -> None:
    for e in ref.resume(rule, k, env, w, d):  # type: ignore[arg-type]  # the store is the memory protocol resume reads
        try:
            ident, u, attrs = ref.motive_instance(rule, e)
        except MatchError as f:
            d.append(f.diagnostic(rule))
            continue
        ref.keep_best(b, ident, u, attrs)


def slow_skill(
    rule: ir.Rule,
    k: int,
    env: list[Any],
    w: WorkingMemory,
    d: list[Diagnostic],
    target: Store,
    result: IntentionResult,
    totals: Controls,
) -> None:
    def veracity(key: InstanceKey) -> float:
        rec = target.get(key[1])
        return 0.0 if rec is None else rec[0]

    for e in ref.resume(rule, k, env, w, d):  # type: ignore[arg-type]  # the store is the memory protocol resume reads
        try:
            mismatch, produced = ref.skill_match(rule, e, veracity)
        except MatchError as f:
            d.append(f.diagnostic(rule))
            continue
        ref.add_controls(result, totals, mismatch, produced)


def slow_process(
    rule: ir.Rule,
    k: int,
    env: list[Any],
    w: WorkingMemory,
    d: list[Diagnostic],
    totals: Changes,
    predictions: list[Prediction] | None,
) -> None:
    for e in ref.resume(rule, k, env, w, d):  # type: ignore[arg-type]  # the store is the memory protocol resume reads
        try:
            produced = ref.outputs_of(rule, e, "change")
        except MatchError as f:
            d.append(f.diagnostic(rule))
            continue
        ref.add_changes(totals, predictions, rule, e, produced)


_SLOW: dict[ir.Kind, Callable[..., None]] = {
    ir.Kind.CONCEPT: slow_concept,
    ir.Kind.MOTIVE: slow_motive,
    ir.Kind.SKILL: slow_skill,
    ir.Kind.PROCESS: slow_process,
}

# --------------------------------------------------------------------------- support called by generated code


def advance_result(limit: float, result: IntentionResult) -> Track:
    """A PID skill's track this cycle, from the prior one ``result.memory`` holds, into it."""
    track = result.memory = advance(result.memory, result.activation, limit)
    return track


def add_held(w: WorkingMemory, pred: str, store: Store, threshold: float) -> None:
    """The held instances of ``pred`` become entities later rules match."""
    w.add_all(pred, [Entity(pred, i, a, v) for i, (v, a) in store.items() if v >= threshold])


def fixpoint(
    w: WorkingMemory,
    d: list[Diagnostic],
    threshold: float,
    preds: tuple[str, ...],
    stores: list[Store],
    run: Callable[..., None],
    where: str,
) -> list[Store]:
    """A recursive stratum: its rules again, on what they inferred, until nothing changes."""
    found: list[Store] = [{} for _ in preds]
    for _ in range(ref.MAX_RECURSIVE_PASSES):
        new = [dict(s) for s in found]
        run(w, d, *new)
        if new == found:
            break
        found = new
        for p, s in zip(preds, found, strict=True):
            w.remove_type(p)
            add_held(w, p, s, threshold)
    else:
        message = f"recursive concepts did not settle in {ref.MAX_RECURSIVE_PASSES} passes"
        d.append(Diagnostic(where, message))
    for mine, got in zip(stores, found, strict=True):
        mine.update(got)
    return found


def with_controls(
    percepts: Sequence[Entity], w: WorkingMemory, controls: Controls
) -> tuple[list[Entity], WorkingMemory]:
    """The percepts with this cycle's controls written on (:func:`reference.with_controls`), and
    the working memory with them."""
    out = list(percepts)
    ids = {i for _, i in controls}  # a percept whose id is not one of these has no control
    changed = []
    for n, p in enumerate(percepts):
        if p.id in ids:
            values = controls.get((p.type, p.id))
            if values:
                q = out[n] = Entity(p.type, p.id, {**p.attrs, **values}, p.veracity)
                changed.append(q)
    return out, (w.replaced(changed) if changed else w)


def controlled_memory(w: WorkingMemory, controls: Controls) -> WorkingMemory:
    """The working memory with this cycle's controls written onto its entities (as
    :func:`with_controls` makes it): what the processes match in a cycle that cannot read the
    controls from their totals, and a process's slow path in one that does."""
    changed = []
    for (kind, ident), values in controls.items():
        if values:
            e = w.index(kind).get(ident)
            if e is not None:
                changed.append(Entity(e.type, e.id, {**e.attrs, **values}, e.veracity))
    return w.replaced(changed) if changed else w


def next_percepts(
    percepts: Sequence[Entity], controls: Controls, changes: Changes, d: list[Diagnostic]
) -> PerceptList:
    """The next percepts: the controls written on, then the changes added (as
    :func:`reference.with_controls` and :func:`reference.apply_changes` make them), in one pass that
    makes one entity per percept that either touches."""
    out: list[Entity] = []
    add = out.append
    cget = controls.get
    tget = changes.get
    make = Entity
    for p in percepts:
        key = (p.type, p.id)
        values = cget(key)
        delta = tget(key)
        if not delta:
            add(make(p.type, p.id, {**p.attrs, **values}, p.veracity) if values else p)
            continue
        attrs: dict[str, Any] = {**p.attrs, **values} if values else p.attrs.copy()
        try:  # the common case: every changed attribute there, a number, and its sum finite
            for attr, change in delta.items():
                new = attrs[attr] + change  # KeyError: not there; TypeError: a name
                if new - new:
                    raise OverflowError
                attrs[attr] = new
        except (KeyError, TypeError, OverflowError):
            attrs = {**p.attrs, **values} if values else p.attrs.copy()
            for attr, change in delta.items():
                old: Any = attrs.get(attr, 0.0)
                new = (old if is_number(old) else 0.0) + change  # one not a number yet starts at 0
                if new - new == 0.0:
                    attrs[attr] = new
                else:  # an overflow: as the reference says, with its diagnostic
                    return ref.apply_changes(ref.with_controls(percepts, controls), changes, d)
        add(make(p.type, p.id, attrs, p.veracity))
    return PerceptList(out)


# --------------------------------------------------------------------------- loop nests


def signature(rule: ir.Rule) -> tuple[object, ...] | None:
    """The shape of a rule's elements: rules of one shape share a loop nest.  A variable is named
    by where it was bound (an id term, or an attribute, of an element), so two rules of one shape
    look up the same entities.  None: the rule runs alone (it has steps before its first element)."""
    if rule.join.before:
        return None
    place: dict[int, tuple[object, ...]] = {}
    parts: list[object] = []
    for k, m in enumerate(rule.join.matches):
        ids = None
        if m.ids is not None:
            terms: list[object] = []
            for j, t in enumerate(m.ids):
                if t.op is ir.Op.CONST:
                    terms.append(("const", t.value))
                elif t.op is ir.Op.CHECK:
                    terms.append(("check", place[t.slot]))
                else:
                    place[t.slot] = ("id", k, j)
                    terms.append(("bind",))
            ids = tuple(terms)
        for name, t in m.attrs:
            if t.op is ir.Op.BIND:
                place[t.slot] = ("attr", k, name)
        parts.append((m.type, m.compound, m.lookup, ids))
    return tuple(parts)


ControlReads = dict[str, frozenset[str]]  # entity type -> its declared control attributes


_STORED = (ir.Kind.CONCEPT, ir.Kind.MOTIVE)  # kinds whose matches go to stores, not sums


@dataclass
class Member:
    """One rule in a loop nest."""

    rule: ir.Rule
    out: str  # the parameter its results go to
    slow: str  # its slow path in the namespace
    names: dict[int, str] = field(default_factory=dict)  # slot -> local
    unique: bool = False  # one match per instance and the only writer: no comparison on store
    extra: tuple[str, ...] = ()  # more parameters (skills: result and totals)


def unique_key(rule: ir.Rule) -> bool:
    """Does each instance come from one match at most?  (Every element's entity is fixed by the
    head's id, so two matches of one instance would be the same entities.)"""
    if rule.head is None:
        return False
    known = {t.slot for t in rule.head.id.terms if isinstance(t, ir.Var)}
    for m in rule.join.matches:
        if m.ids is None or not all(t.op is ir.Op.CONST or t.slot in known for t in m.ids):
            return False
        known.update(t.slot for _, t in m.attrs if t.op is ir.Op.BIND)
    return True


class NestCode:
    """The source of one function running a loop nest for its members."""

    def __init__(
        self,
        ns: Namespace,
        name: str,
        params: Sequence[str],
        members: Sequence[Member],
        controls: ControlReads | None = None,
    ) -> None:
        self.ns = ns
        # the types whose entities' control attributes this nest reads from the control totals
        # ``C``, not from their percepts
        self.controls = controls
        self.name = name
        self.params = list(params)
        self.members = list(members)
        self._count = 0
        self.locals: list[str] = []
        self.code = ExprCode(ns, self._slot_of_current, self.fresh)
        self._current: Member | None = None
        self._pending: dict[int, list[str]] = {}  # a member's conditions not yet tested
        self._id_locals: set[str] = set()  # locals holding a name from an entity's id, bound in the loops
        self._keys: dict[str, str] = {}  # a key's code -> the local computed once per match of the nest
        self._slot_locals: set[str] = set()  # the locals made for slots
        self._target_mismatch: str | None = None  # a skill's, when its arguments name its target

    def fresh(self, prefix: str) -> str:
        self._count += 1
        name = f"{prefix}{self._count}"
        self.locals.append(name)
        return name

    def _slot_of_current(self, slot: int) -> str:
        assert self._current is not None
        return self.name_of(self._current, slot)

    def name_of(self, m: Member, slot: int) -> str:
        name = m.names.get(slot)
        if name is None:
            name = m.names[slot] = self.fresh("s")
            self._slot_locals.add(name)  # a slow path's env may read it before it is bound
        return name

    # ------------------------------------------------------------------ the function

    def source(self, prebound: str | None = None) -> str:
        body = Lines()
        first = self.members[0]
        if prebound is not None:  # a skill: its arguments, and its activation if they name its target
            args = [self.name_of(first, s) for s in first.rule.args]
            if args:
                body.add(f"{', '.join(args)}, = {prebound}")
            target = first.rule.target
            assert target is not None
            known = set(first.rule.args)
            if all(isinstance(t, ir.Const) or t.slot in known for t in target.id.terms):
                self._current = first
                blk = Block()
                tid = self.code.ident(target.id, blk)
                rec = self.fresh("o")
                body.extend(blk.lines)
                body.add(f"{rec} = {first.out}.get({tid})")
                mm0 = self._target_mismatch = self.fresh("m")
                body.add(f"{mm0} = 1.0 - {rec}[0] if {rec} is not None else 1.0")
                body.add(f"{first.extra[0]}.activation = {mm0}")
                if first.rule.remembers:
                    self._remember(first, body)
        matches = first.rule.join.matches
        fetch = Lines()
        for k, m in enumerate(matches):
            kind = "index" if m.lookup else "of_type"
            fetch.add(f"L{k} = W.{kind}({self.ns.const(m.type)})")
        blk = Block()
        self._before(first, blk)
        body.extend(blk.lines)
        # every slot bound, for the slow path's env (the other locals are set before they are read)
        slots = sorted({n for m in self.members for n in m.names.values()} | self._slot_locals)
        head = Lines()
        head.add(f"def {self.name}(W, D, {', '.join(self.params)}):")
        if slots:
            head.add(" = ".join(slots) + " = None", 1)
        head.extend(fetch, 1)
        head.extend(body, 1)
        if not body:
            head.add("pass", 1)
        return head.text()

    def _remember(self, m: Member, body: Lines) -> None:
        """A PID skill's integral and rate, from the prior track its result holds (the caller put
        it there) and its activation: the result then holds this cycle's (ref.remember)."""
        rule, res = m.rule, m.extra[0]
        tr = self.fresh("r")
        body.add(f"{tr} = {self.ns.bind('F', functools.partial(advance_result, rule.integral_limit))}({res})")
        for slot, attr in ((rule.integral, "integral"), (rule.rate, "rate")):
            if slot is not None:
                body.add(f"{self.name_of(m, slot)} = {tr}.{attr}")

    def _before(self, m: Member, blk: Block) -> None:
        """A skill's steps on its arguments, before its first element."""
        steps = m.rule.join.before
        if not steps:
            self._level(0, blk)
            return
        go = self.fresh("g")
        blk.add(f"{go} = False")
        inner = Block()
        self._current = m
        deepest = self._steps(steps, inner)
        deepest.add(f"{go} = True")
        self._try(blk, inner, m, -1)
        after = Block()
        self._level(0, after)
        blk.nest(f"if {go}:", after)

    def _env(self, m: Member) -> str:
        return "[" + ", ".join(self.name_of(m, s) for s in range(len(m.rule.slots))) + "]"

    def _try(self, blk: Block, inner: Block, m: Member, k: int) -> None:
        blk.nest("try:", inner)
        handler = Block()
        outs = ", ".join([m.out, *m.extra])
        memory = "_CW(W, C)" if self.controls else "W"
        handler.add(f"{m.slow}({k}, {self._env(m)}, {memory}, D, {outs})")
        blk.nest("except Exception:", handler)

    def _steps(self, steps: Sequence[ir.Step], blk: Block) -> Block:
        """Binds and tests in order; returns the block where all the tests hold."""
        for s in steps:
            if isinstance(s, ir.Bind):
                x = self.code.value(s.expr, blk)
                name = self._slot_of_current(s.slot)
                blk.add(f"{name} = {x}")
                if s.expr.type is ir.Type.NUM:
                    blk.floats.add(name)
            else:
                x = self.code.gen(s.expr, blk)
                inner = blk.child()
                blk.nest(f"if {x}:", inner)
                blk = inner
        return blk

    # ------------------------------------------------------------------ one element

    def _level(self, k: int, blk: Block) -> None:
        members = self.members
        matches = members[0].rule.join.matches
        if k == len(matches):
            for m in members:
                for code in self._key_codes(m):
                    if code not in self._keys:
                        local = self._keys[code] = self.fresh("h")
                        blk.add(f"{local} = {code}")
            if len(members) > 1 and all(m.rule.kind in _STORED for m in members):
                self._shared_tests([(m, self._pending.pop(id(m), [])) for m in members], blk)
                return
            for m in members:
                self._emit(m, blk)
            return
        el = matches[k]
        e = f"e{k}"
        body = Block(blk.floats)
        if el.lookup:
            ident = self._lookup_id(el)
            blk.add(f"{e} = L{k}.get({ident})")
            blk.nest(f"if {e} is not None:", body)
        else:
            blk.nest(f"for {e} in L{k}:", body)
        inner = self._ids(k, el, e, body) if not el.lookup else body
        # attributes: each read once for every member that needs it
        reads: dict[str, str] = {}
        need_attrs = any(name != "veracity" for m in members for name, _ in m.rule.join.matches[k].attrs)
        if need_attrs:
            inner.add(f"a{k} = {e}.attrs")
        declared = self.controls.get(el.type, frozenset()) if self.controls else frozenset()
        if any(name in declared for m in members for name, _ in m.rule.join.matches[k].attrs):
            inner.add(f"c{k} = C.get(({self.ns.const(el.type)}, {e}.id))")
        # the common case, every attribute there, read by subscript; a missing one reads all of
        # them again with the mark of a missing value
        fast, slow = Block(), Block()
        for m in members:
            for name, _ in m.rule.join.matches[k].attrs:
                if name in reads:
                    continue
                r = reads[name] = self.fresh("r")
                attr = self.ns.const(name)
                if name == "veracity":
                    inner.add(f"{r} = {e}.veracity")
                elif name in declared:  # every perceived entity of its type has its totals
                    fast.add(f"{r} = c{k}[{attr}] if c{k} is not None else a{k}[{attr}]")
                    slow.add(f"{r} = c{k}[{attr}] if c{k} is not None else a{k}.get({attr}, _M)")
                else:
                    fast.add(f"{r} = a{k}[{attr}]")
                    slow.add(f"{r} = a{k}.get({attr}, _M)")
        if fast.lines:
            inner.nest("try:", fast)
            inner.nest("except KeyError:", slow)
        # each member's conditions on this element
        for m in members:
            conds = []
            for name, t in m.rule.join.matches[k].attrs:
                r = reads[name]
                if t.op is ir.Op.BIND:
                    m.names[t.slot] = r
                    conds.append(f"{r} is not _M")
                elif t.op is ir.Op.CHECK:
                    conds.append(f"{r} == {m.names[t.slot]}")
                else:
                    conds.append(f"{r} == {self._const(t.value)}")
            self._pending.setdefault(id(m), []).extend(conds)
        if len(members) == 1:  # alone: filter here, before any inner loop
            (m,) = members
            conds = self._pending.pop(id(m), [])
            if conds:
                deeper = inner.child()
                inner.nest(f"if {' and '.join(conds)}:", deeper)
                inner = deeper
            steps = m.rule.join.after[k]
            if steps and k + 1 < len(matches):
                go = self.fresh("g")
                inner.add(f"{go} = False")
                tb = inner.child()
                self._current = m
                self._steps(steps, tb).add(f"{go} = True")
                self._try(inner, tb, m, k)
                deeper = inner.child()
                inner.nest(f"if {go}:", deeper)
                inner = deeper
            self._level(k + 1, inner)
            return
        for m in members:
            if m.rule.join.after[k] and k + 1 < len(matches):
                raise AssertionError("a shared nest holds a rule with steps before its last element")
        self._level(k + 1, inner)

    def _pure_ident(self, m: Member, spec: ir.IdSpec) -> str | None:
        """The code of an id made only of constants and names the loops bound from ids (it can
        neither fail nor change within a match), else None."""
        parts = []
        for t in spec.terms:
            if isinstance(t, ir.Const):
                if not isinstance(t.value, str):
                    return None
                parts.append(self._const(t.value))
                continue
            name = m.names.get(t.slot)
            if name is None or name not in self._id_locals:
                return None
            parts.append(name)
        if spec.compound:
            return "(" + ", ".join(parts) + ("," if len(parts) == 1 else "") + ")"
        return parts[0]

    def _output_key(self, m: Member, o: ir.Output) -> str | None:
        ident = self._pure_ident(m, o.id)
        return None if ident is None else f"({self.ns.const(o.type)}, {ident})"

    def _key_codes(self, m: Member) -> list[str]:
        """The keys a member's match makes that every member of the nest can share: its head's id
        (the key of its store) or its outputs' (type, id) (the keys of the sums)."""
        rule = m.rule
        if rule.kind in (ir.Kind.CONCEPT, ir.Kind.MOTIVE):
            assert rule.head is not None
            got = self._pure_ident(m, rule.head.id)
            return [got] if got is not None and rule.head.id.compound else []
        return [c for c in (self._output_key(m, o) for o in rule.outputs) if c is not None]

    def _const(self, value: float | str | None) -> str:
        assert value is not None
        return self.code.const(value)

    def _lookup_id(self, el: ir.Match) -> str:
        assert el.ids is not None
        m0 = self.members[0]
        parts = [self._const(t.value) if t.op is ir.Op.CONST else self.name_of(m0, t.slot) for t in el.ids]
        if el.compound:
            return "(" + ", ".join(parts) + ("," if len(parts) == 1 else "") + ")"
        return parts[0]

    def _ids(self, k: int, el: ir.Match, e: str, body: Block) -> Block:
        """Match a scanned entity's id; the block where it matched.  An id term that binds gives
        every member's variable one shared local."""
        if el.ids is None:
            return body
        if el.compound:
            i = f"i{k}"
            body.add(f"{i} = {e}.id")
            inner = body.child()
            body.nest(f"if {i}.__class__ is tuple and len({i}) == {len(el.ids)}:", inner)
            body = inner
            parts = [f"{i}[{j}]" for j in range(len(el.ids))]
        else:
            parts = [f"{e}.id"]
        conds: list[str] = []
        m0 = self.members[0]
        for j, (t, part) in enumerate(zip(el.ids, parts, strict=True)):
            if t.op is ir.Op.BIND:
                shared = self.fresh("s")
                self._slot_locals.add(shared)
                for m in self.members:
                    ids = m.rule.join.matches[k].ids
                    assert ids is not None
                    m.names[ids[j].slot] = shared
                body.add(f"{shared} = {part}")
                if not el.compound:
                    conds.append(f"{shared}.__class__ is not tuple")
                self._id_locals.add(shared)  # a name: a part of a compound id, or checked not a tuple
            elif t.op is ir.Op.CHECK:
                conds.append(f"{part} == {self.name_of(m0, t.slot)}")
            else:
                conds.append(f"{part} == {self._const(t.value)}")
        if not conds:
            return body
        inner = body.child()
        body.nest(f"if {' and '.join(conds)}:", inner)
        return inner

    # ------------------------------------------------------------------ what a match produces

    def _shared_tests(self, todo: list[tuple[Member, list[str]]], blk: Block) -> None:
        """Concepts' and motives' matches under their conditions, each condition that several share
        tested once: the one most of them have first, then the rest within.  (A condition reads
        locals and compares, so it neither fails nor depends on the order it is tested in; each
        member stores into its own store, or keeps the best match of its instance, which no order
        changes.)"""
        while todo:
            for m, conds in todo:
                if not conds:
                    self._emit(m, blk, [])
            todo = [(m, conds) for m, conds in todo if conds]
            if not todo:
                return
            counts = collections.Counter(c for _, conds in todo for c in conds)
            first = max(counts, key=counts.__getitem__)  # the first of the most shared
            group = [(m, conds) for m, conds in todo if first in conds]
            common = [c for c in group[0][1] if all(c in conds for _, conds in group)]
            inner = blk.child()
            self._shared_tests([(m, [c for c in conds if c not in common]) for m, conds in group], inner)
            blk.nest(f"if {' and '.join(common)}:", inner)
            todo = [(m, conds) for m, conds in todo if first not in conds]

    def _emit(self, m: Member, blk: Block, conds: list[str] | None = None) -> None:
        rule = m.rule
        self._current = m
        if conds is None:
            conds = self._pending.pop(id(m), [])
        blk2 = blk
        if conds and len(self.members) > 1:
            blk2 = blk.child()
            blk.nest(f"if {' and '.join(conds)}:", blk2)
        inner = blk2.child()
        deepest = self._steps(rule.join.after[-1] if rule.join.matches else (), inner)
        store = getattr(self, f"_emit_{rule.kind.value}")(m, deepest)
        done = blk2.child()
        store(done)
        if deepest is inner:  # no test nests: the steps all ran when nothing was raised
            self._try(blk2, inner, m, len(rule.join.matches) - 1)
            blk2.nest("else:", done)
            return
        go = self.fresh("g")
        blk2.add(f"{go} = False")
        deepest.add(f"{go} = True")
        self._try(blk2, inner, m, len(rule.join.matches) - 1)
        blk2.nest(f"if {go}:", done)

    def _emit_concept(self, m: Member, blk: Block) -> Callable[[Block], None]:
        rule = m.rule
        assert rule.head is not None and rule.value is not None
        v = self.code.number(rule.value, blk)
        vv = self.fresh("v")
        blk.add(f"{vv} = 0.0 if {v} < 0.0 else (1.0 if {v} > 1.0 else {v})")
        return self._keep(m, vv, blk)

    def _emit_motive(self, m: Member, blk: Block) -> Callable[[Block], None]:
        rule = m.rule
        assert rule.head is not None and rule.value is not None
        u = self.code.number(rule.value, blk)
        uu = self.fresh("v")
        blk.add(f"{uu} = {u}")
        return self._keep(m, uu, blk)

    def _keep(self, m: Member, v: str, blk: Block) -> Callable[[Block], None]:
        rule = m.rule
        assert rule.head is not None
        items = []
        for name, e in rule.head.attrs:
            x = self.code.value(e, blk)
            xx = self.fresh("x")
            blk.add(f"{xx} = {x}")
            items.append(f"{self.ns.const(name)}: {xx}")
        pure = self._pure_ident(m, rule.head.id)
        ident = self._keys.get(pure) if pure is not None else None
        if ident is None:
            ident = self.fresh("q")
            blk.add(f"{ident} = {self.code.ident(rule.head.id, blk)}")
        # a motive's best match with no head attributes: one shared empty dict, read only
        # (utility_entries copies what it keeps)
        attrs = "_NA" if not items and rule.kind is ir.Kind.MOTIVE else "{" + ", ".join(items) + "}"
        out = m.out

        def store(done: Block) -> None:
            if m.unique:
                done.add(f"{out}[{ident}] = ({v}, {attrs})")
                return
            a, o = self.fresh("x"), self.fresh("o")
            done.add(f"{a} = {attrs}")
            done.add(f"{o} = {out}.get({ident})")
            keep = Block()
            keep.add(f"{out}[{ident}] = ({v}, {a})")
            done.nest(
                f"if {o} is None or {v} > {o}[0] or ({v} == {o}[0] and _rank({a}) < _rank({o}[1])):", keep
            )

        return store

    def _outputs(self, m: Member, blk: Block) -> list[tuple[str, list[tuple[str, str]]]]:
        """Each output's key, (type, id), and its values."""
        out = []
        for o in m.rule.outputs:
            code = self._output_key(m, o)
            key = self._keys.get(code) if code is not None else None
            if key is None:
                ident = self.code.ident(o.id, blk)
                key = self.fresh("k")
                blk.add(f"{key} = ({self.ns.const(o.type)}, {ident})")
            values = []
            for name, e in o.attrs:
                x = self.code.number(e, blk)
                xx = self.fresh("x")
                blk.add(f"{xx} = {x}")
                values.append((self.ns.const(name), xx))
            out.append((key, values))
        return out

    def _adds(self, done: Block, into: str, outs: list[tuple[str, list[tuple[str, str]]]]) -> None:
        """Add every output's values into ``into`` (entity key -> attribute -> sum)."""
        for key, values in outs:
            d = self.fresh("d")
            done.add(f"{d} = {into}.get({key})")
            make = Block()
            names = [name for name, _ in values]
            if len(set(names)) < len(names):  # the form builder refuses an attribute given twice
                make.add(f"{d} = {into}[{key}] = {{}}")
                done.nest(f"if {d} is None:", make)
                for name, x in values:
                    done.add(f"{d}[{name}] = {d}.get({name}, 0.0) + {x}")
                continue
            # the first values for the key: a new dict of them (each added to 0.0, as a sum is)
            make.add(f"{into}[{key}] = {{" + ", ".join(f"{name}: 0.0 + {x}" for name, x in values) + "}")
            done.nest(f"if {d} is None:", make)
            more = Block()
            for name, x in values:
                more.add(f"{d}[{name}] = {d}.get({name}, 0.0) + {x}")
            done.nest("else:", more)

    def _emit_skill(self, m: Member, blk: Block) -> Callable[[Block], None]:
        rule = m.rule
        assert rule.target is not None and rule.mismatch is not None
        mm = self._slot_of_current(rule.mismatch)
        if self._target_mismatch is not None:  # the target named by the arguments alone: read once
            blk.add(f"{mm} = {self._target_mismatch}")
        else:
            tid = self.code.ident(rule.target.id, blk)
            rec = self.fresh("o")
            blk.add(f"{rec} = {m.out}.get({tid})")
            blk.add(f"{mm} = 1.0 - {rec}[0] if {rec} is not None else 1.0")
        blk.floats.add(mm)
        outs = self._outputs(m, blk)
        res, totals = m.extra

        def store(done: Block) -> None:
            first = Block()
            first.add(f"{res}.activation = {mm}")
            done.nest(f"if not {res}.applicable or {mm} > {res}.activation:", first)
            done.add(f"{res}.applicable = True")
            self._adds(done, f"{res}.controls", outs)
            self._adds(done, totals, outs)

        return store

    def _emit_process(self, m: Member, blk: Block) -> Callable[[Block], None]:
        rule = m.rule
        outs = self._outputs(m, blk)
        (record,) = m.extra
        args = "(" + "".join(f"{self.name_of(m, a)}, " for a in rule.args) + ")"

        def store(done: Block) -> None:
            self._adds(done, m.out, outs)
            rec = Block()
            mine = self.fresh("c")
            rec.add(f"{mine} = {{}}")
            self._adds(rec, mine, outs)
            rec.add(f"{record}.append(_Pred({self.ns.const(rule.name)}, {args}, {mine}))")
            done.nest(f"if {record} is not None:", rec)

        return store


# --------------------------------------------------------------------------- the program


@dataclass
class Compiled:
    """The generated source and the functions it defines."""

    source: str
    functions: dict[str, Any]
    rule_functions: list[tuple[ir.Rule, str]]  # each rule and the function that runs it


def _levels(program: ir.Program) -> list[list[ir.Stratum]]:
    """Strata in levels: a level reads only predicates of earlier levels (and percepts)."""
    level_of: dict[str, int] = {}
    out: list[list[ir.Stratum]] = []
    for s in program.strata:
        deps = {d for r in s.rules for d in r.reads if d in level_of}
        lv = 1 + max((level_of[d] for d in deps), default=-1)
        if s.recursive:  # alone in its level: it repeats
            lv = len(out)
        for p in s.predicates:
            level_of[p] = lv
        while len(out) <= lv:
            out.append([])
        out[lv].append(s)
    return out


def _groups(rules: Sequence[ir.Rule]) -> list[list[ir.Rule]]:
    """Rules in shared loop nests (same signature), in order of first appearance."""
    groups: dict[object, list[ir.Rule]] = {}
    alone: list[list[ir.Rule]] = []
    order: list[list[ir.Rule]] = []
    for r in rules:
        sig = signature(r)
        if sig is None or any(r.join.after[k] for k in range(len(r.join.matches) - 1)):
            alone.append([r])
            order.append(alone[-1])
            continue
        g = groups.get(sig)
        if g is None:
            g = groups[sig] = []
            order.append(g)
        g.append(r)
    return order


class ScalarBackend:
    """A program compiled into Python functions, run one cycle at a time."""

    def __init__(self, program: ir.Program) -> None:
        self.program = program
        self.ns = ns = Namespace()
        for b in BUILTINS.values():
            for hname, fn in b.helpers.items():
                ns.helper(hname, fn)
        ns.helper("_rank", ref.attrs_rank)
        ns.helper("_Pred", Prediction)
        self.preds = [p for s in program.strata for p in s.predicates]
        self.store_index = {p: i for i, p in enumerate(self.preds)}
        read = {t for r in program.rules() for t in r.reads}
        self.read_preds = [p for p in self.preds if p in read]
        self.compiled = self._compile()
        f = self.compiled.functions
        self._infer: Callable[..., Any] = f["inf"]
        self._motives: Callable[..., Any] = f["mot"]
        self._skills: dict[str, Callable[..., None]] = f["SK"]
        self._cycle: Callable[..., Any] = f["cyc"]
        # each skill's number of arguments: an intention that names a skill and gives as many is
        # well formed without asking check_intentions (which says what is wrong with any other)
        self._arity = {
            name: len(rule.args) for name, rule in program.skills.items() if name not in program.composites
        }

    # ------------------------------------------------------------------ generation

    def _member(
        self, rule: ir.Rule, out: str, extra: tuple[str, ...] = (), *, unique: bool = False
    ) -> Member:
        slow = self.ns.bind("F", functools.partial(_SLOW[rule.kind], rule))
        return Member(rule, out, slow, unique=unique, extra=extra)

    def _compile(self) -> Compiled:
        program, ns = self.program, self.ns
        src = Lines()
        rule_fn: list[tuple[ir.Rule, str]] = []
        writers: dict[str, int] = {}
        for r in (r for s in program.strata for r in s.rules):
            writers[r.name] = writers.get(r.name, 0) + 1
        count = [0]

        def nest(
            params: list[str],
            members: list[Member],
            prebound: str | None = None,
            controls: ControlReads | None = None,
        ) -> str:
            name = f"nst{count[0]}"
            count[0] += 1
            src.extend(_as_lines(NestCode(ns, name, params, members, controls).source(prebound)))
            rule_fn.extend((m.rule, name) for m in members)
            return name

        def store(pred: str) -> str:
            return f"S{self.store_index[pred]}"

        # inference, level by level; rules of one shape in one nest
        infer = Lines()
        infer.add("def inf(P, thr):")
        infer.add("D = []", 1)
        infer.add("W = _WM(P)", 1)
        for p in self.preds:
            infer.add(f"{store(p)} = {{}}", 1)
        for level in _levels(program):
            for stratum in level:
                if not stratum.recursive:
                    continue
                params = [store(p) for p in stratum.predicates]
                runner = Lines()
                runner.add(f"def rec{count[0]}(W, D, {', '.join(params)}):")
                name = f"rec{count[0]}"
                for g in _groups(list(stratum.rules)):
                    fn = nest(params, [self._member(r, store(r.name)) for r in g])
                    runner.add(f"{fn}(W, D, {', '.join(params)})", 1)
                src.extend(runner)
                preds, where = ns.const(tuple(stratum.predicates)), ns.const(stratum.rules[0].where())
                infer.add(f"_FIX(W, D, thr, {preds}, [{', '.join(params)}], {name}, {where})", 1)
            rules = [r for s in level if not s.recursive for r in s.rules]
            for g in _groups(rules):
                outs = sorted({store(r.name) for r in g})
                members = [
                    self._member(r, store(r.name), unique=writers[r.name] == 1 and unique_key(r)) for r in g
                ]
                infer.add(f"{nest(outs, members)}(W, D, {', '.join(outs)})", 1)
            for s in level:
                for p in s.predicates:
                    if p in self.read_preds:
                        infer.add(f"_HELD(W, {ns.const(p)}, {store(p)}, thr)", 1)
        stores = "".join(f"{store(p)}, " for p in self.preds)
        infer.add(f"return W, ({stores}), D", 1)
        # motives
        mot = Lines()
        mot.add("def mot(W, D):")
        for i in range(len(program.motives)):
            mot.add(f"B{i} = {{}}", 1)
        for g in _groups(list(program.motives)):
            outs = [f"B{r.index}" for r in g]
            members = [self._member(r, f"B{r.index}", unique=unique_key(r)) for r in g]
            mot.add(f"{nest(outs, members)}(W, D, {', '.join(outs)})", 1)
        mot.add("return [" + "".join(f"B{i}, " for i in range(len(program.motives))) + "]", 1)
        # skills: one function each, its arguments bound first
        skills = {
            rule.name: nest(["S", "R", "C", "A"], [self._member(rule, "S", ("R", "C"))], prebound="A")
            for rule in program.skills.values()
        }
        # processes
        prj = Lines()
        prj.add("def prj(W, D, T, PR):")
        for g in _groups(list(program.processes)):
            prj.add(f"{nest(['T', 'PR'], [self._member(r, 'T', ('PR',)) for r in g])}(W, D, T, PR)", 1)
        prj.add("return T", 1)
        for part in (infer, mot, prj):
            src.extend(part)
        src.extend(self._cycle_source(nest, store, writers, skills))
        ns.helper("_WM", WorkingMemory)
        ns.helper("_HELD", add_held)
        ns.helper("_FIX", fixpoint)
        ns.helper("_IR", IntentionResult)
        ns.helper("_CW", controlled_memory)
        ns.helper("_NX", next_percepts)
        ns.helper("_EMPTY", {})
        ns.helper("_NA", {})
        dispatch = ns.helper("_SKD", {})
        text = src.text()
        scope = compile_source(text, ns.values, "<pug generated>")
        scope["SK"] = {name: scope[fn] for name, fn in skills.items()}
        scope[dispatch].update(
            {
                name: (scope[fn], self.store_index.get(program.skills[name].target.type, -1),  # type: ignore[union-attr]  # a skill's target is always set once lowered
                       program.skills[name].remembers)
                for name, fn in skills.items()
            }
        )
        return Compiled(text, scope, rule_fn)

    def _cycle_source(
        self,
        nest: Callable[..., str],
        store: Callable[[str], str],
        writers: dict[str, int],
        skills: dict[str, str],
    ) -> Lines:
        """One function for a whole cycle: inference level by level with the motives that can run
        at each level in the same loop nests, the intentions, the processes, the next percepts."""
        program, ns = self.program, self.ns
        levels = _levels(program)
        level_of = {p: n for n, level in enumerate(levels) for st in level for p in st.predicates}
        placed: dict[int, list[ir.Rule]] = {}
        later: list[ir.Rule] = []
        for m in program.motives:
            deps = [level_of[t] for t in m.reads if t in level_of]
            at = 1 + max(deps, default=-1)
            if at < len(levels) and not any(st.recursive for st in levels[at]):
                placed.setdefault(at, []).append(m)
            else:
                later.append(m)
        runners = Lines()  # the fixpoints' functions, defined before the cycle's
        out = Lines()
        out.add("def cyc(P, I, thr, rec, M):")
        body = Lines()
        body.add("D = []")
        body.add("W = _WM(P)")
        body.extend(self._control_totals_source())
        for p in self.preds:
            body.add(f"{store(p)} = {{}}")
        for i in range(len(program.motives)):
            body.add(f"B{i} = {{}}")
        for n, level in enumerate(levels):
            for stratum in level:
                if stratum.recursive:
                    params = [store(p) for p in stratum.predicates]
                    runner = f"rx{n}"
                    fns = [
                        nest(params, [self._member(r, store(r.name)) for r in g])
                        for g in _groups(list(stratum.rules))
                    ]
                    rec = Lines()
                    rec.add(f"def {runner}(W, D, {', '.join(params)}):")
                    for fn in fns:
                        rec.add(f"{fn}(W, D, {', '.join(params)})", 1)
                    runners.extend(rec)
                    preds, where = ns.const(tuple(stratum.predicates)), ns.const(stratum.rules[0].where())
                    body.add(f"_FIX(W, D, thr, {preds}, [{', '.join(params)}], {runner}, {where})")
            rules = [r for st in level if not st.recursive for r in st.rules] + placed.get(n, [])
            for g in _groups(rules):
                members = []
                for r in g:
                    if r.kind is ir.Kind.CONCEPT:
                        unique = writers[r.name] == 1 and unique_key(r)
                        members.append(self._member(r, store(r.name), unique=unique))
                    else:
                        members.append(self._member(r, f"B{r.index}", unique=unique_key(r)))
                outs = list(dict.fromkeys(m.out for m in members))
                body.add(f"{nest(outs, members)}(W, D, {', '.join(outs)})")
            for st in level:
                for p in st.predicates:
                    if p in self.read_preds:
                        body.add(f"_HELD(W, {ns.const(p)}, {store(p)}, thr)")
        for g in _groups(later):
            outs = [f"B{r.index}" for r in g]
            members = [self._member(r, f"B{r.index}", unique=unique_key(r)) for r in g]
            body.add(f"{nest(outs, members)}(W, D, {', '.join(outs)})")
        stores = "".join(f"{store(p)}, " for p in self.preds)
        body.add(f"ST = ({stores})")
        body.add("RS = []")
        loop = Lines()
        loop.add("f, k, rm = _SKD[it.skill]")
        loop.add("r = _IR(it, False, 0.0)")
        loop.add("if rm: r.memory = M.get(it)")  # a PID skill's prior track
        loop.add("f(W, D, ST[k] if k >= 0 else _EMPTY, r, C, it.args)")
        loop.add("RS.append(r)")
        body.add("for it in I:")
        body.extend(loop, 1)
        body.extend(self._limits_source())
        body.add("T = {}")
        body.add("PR = [] if rec else None")
        reads = self._control_reads()
        if reads is None:  # the processes match the percepts with the controls written on
            body.add("WW = _CW(W, C)")
            for g in _groups(list(program.processes)):
                body.add(f"{nest(['T', 'PR'], [self._member(r, 'T', ('PR',)) for r in g])}(WW, D, T, PR)")
        else:  # the processes read the controls from C
            for g in _groups(list(program.processes)):
                members = [self._member(r, "T", ("PR",)) for r in g]
                body.add(f"{nest(['T', 'PR', 'C'], members, None, reads)}(W, D, T, PR, C)")
        body.add("N = _NX(P, C, T, D)")  # the next percepts, in one pass
        by_pred = ", ".join(f"{ns.const(p)}: {store(p)}" for p in self.preds)
        body.add(
            f"return W, {{{by_pred}}}, D, ["
            + "".join(f"B{i}, " for i in range(len(program.motives)))
            + "], RS, C, PR, T, N"
        )
        out.extend(body, 1)
        runners.extend(out)
        return runners

    def _control_reads(self) -> ControlReads | None:
        """What the cycle's processes read from the control totals rather than from percepts with
        the controls written on: each declared control type's control attributes (a skill writes
        only declared ones: the loader refuses others).  None when that would not be the same: a
        concept shares its name with a control type, so that its held beliefs are entities of that
        type which the controls do not touch."""
        program = self.program
        if set(program.controls) & set(self.preds):
            return None
        return {t: frozenset(attrs) for t, attrs in program.controls.items()}

    def _control_totals_source(self) -> Lines:
        """``C``, :func:`reference.control_totals` of the percepts: every declared control
        attribute of every perceived entity of its type at 0.  Run first, when the working memory
        holds the percepts alone."""
        ns, out = self.ns, Lines()
        out.add("C = {}")
        for decl_type, attrs in self.program.controls.items():
            zeros = "{" + ", ".join(f"{ns.const(a)}: 0.0" for a in attrs) + "}"
            t = ns.const(decl_type)
            out.add(f"for e in W.of_type({t}):")
            out.add(f"C[({t}, e.id)] = {zeros}", 1)
        return out

    def _limits_source(self) -> Lines:
        """:func:`reference.limit_controls` on ``C``: each summed control within its limits."""
        ns, out = self.ns, Lines()
        if not self.program.limits:
            return out
        out.add("for k in C:")
        first = True
        for decl_type, limits in self.program.limits.items():
            if not limits:
                continue
            out.add(f"{'if' if first else 'elif'} k[0] == {ns.const(decl_type)}:", 1)
            first = False
            out.add("d = C[k]", 2)
            for name, (lo, hi) in limits.items():
                a, low, high = ns.const(name), ns.const(float(lo)), ns.const(float(hi))
                out.add(f"v = d.get({a})", 2)
                out.add("if v is not None:", 2)
                out.add(f"d[{a}] = {high} if v > {high} else ({low} if v < {low} else v)", 3)
        if first:
            out.add("pass", 1)
        return out

    # ------------------------------------------------------------------ phases

    def infer(self, percepts: Sequence[Entity], threshold: float) -> BeliefState:
        p = check_percepts(percepts)
        w, stores, d = self._infer(p, threshold)
        return BeliefState(
            list(p),
            None,
            None,
            threshold,
            d,
            stores=dict(zip(self.preds, stores, strict=True)),
            wm=w,
            origin=self,
        )

    def _view(self, state: BeliefState) -> tuple[WorkingMemory, dict[str, Store]]:
        """This backend's working memory and stores for ``state``, made from its entities if
        another backend inferred it."""
        if state.origin is self and state.wm is not None and state.stores is not None:
            return state.wm, state.stores  # type: ignore[return-value]  # states this backend made hold its own memory
        w = WorkingMemory(state.memory)
        stores: dict[str, Store] = {p: {} for p in self.preds}
        for (pred, ident), inst in state.instances.items():
            stores.setdefault(pred, {})[ident] = (inst.veracity, inst.attrs)
        return w, stores

    def bests(self, state: BeliefState) -> list[Store]:
        w, _ = self._view(state)
        bests: list[Store] = self._motives(w, state.diagnostics)
        return bests

    def utilities(self, state: BeliefState, ledger: Ledger) -> tuple[dict[InstanceKey, UtilityEntry], Ledger]:
        bests = self.bests(state)
        motives = self.program.motives
        return _entries(motives, bests, ledger, state)(), ref.payments(motives, bests, ledger)

    def execute(
        self, state: BeliefState, intentions: Sequence[Intention], memory: Memory = NONE
    ) -> tuple[list[IntentionResult], Controls]:
        ref.check_intentions(self.program, intentions)
        w, stores = self._view(state)
        totals = ref.control_totals(self.program, state.percepts)
        results = []
        empty: Store = {}
        for it in intentions:
            rule = self.program.skills[it.skill]
            assert rule.target is not None
            target = stores.get(rule.target.type, empty)
            r = IntentionResult(it, False, 0.0, memory=memory.get(it) if rule.remembers else None)
            self._skills[it.skill](w, state.diagnostics, target, r, totals, it.args)
            results.append(r)
        return results, ref.limit_controls(self.program, totals)

    def project(
        self, state: BeliefState, controls: Controls, *, record: bool = True
    ) -> tuple[list[Prediction], Changes, PerceptList]:
        w, _ = self._view(state)
        percepts, w2 = with_controls(state.percepts, w, controls)
        totals: Changes = {}
        predictions: list[Prediction] | None = [] if record else None
        self.compiled.functions["prj"](w2, state.diagnostics, totals, predictions)
        return predictions or [], totals, ref.apply_changes(percepts, totals, state.diagnostics)

    def cycle(
        self,
        percepts: Sequence[Entity],
        intentions: Sequence[Intention] = (),
        ledger: Ledger | None = None,
        threshold: float = 0.5,
        *,
        record: bool = True,
        memory: Memory | None = None,
    ) -> CycleResult:
        arity = self._arity
        for it in intentions:
            if arity.get(it.skill) != len(it.args):
                ref.check_intentions(self.program, intentions)
                break
        p = check_percepts(percepts)
        out = self._cycle(p, intentions, threshold, record, memory or NONE)
        return self.result(p, threshold, ledger, out)

    def result(self, p: list[Entity], threshold: float, ledger: Ledger | None, out: Any) -> CycleResult:
        """The result of a cycle on percepts ``p`` from what a generated cycle returned (this
        backend's, or a scene's: :mod:`pug_agent.compiler.pyscene`)."""
        made = _Made(self, p, threshold, ledger, out)
        return CycleResult(
            made.state,
            made.utilities,
            None,
            out[4],
            out[5],
            out[6] or [],
            out[7],
            out[8],
            made.ledger,
            out[2],
            made.totals,
        )

    # ------------------------------------------------------------------ for people

    def rule_code(self, name: str | None = None) -> list[tuple[ir.Rule, str]]:
        """Each rule named ``name`` (every rule when None) and the generated function that runs it
        (with the rules it shares its loops with)."""
        return [
            (rule, _function_text(self.compiled.source, fn))
            for rule, fn in self.compiled.rule_functions
            if name is None or rule.name == name
        ]

    def constants_in(self, code: str) -> list[tuple[str, object]]:
        """The names and symbols a piece of generated code refers to (``K4``: ``"distance"``)."""
        seen = dict.fromkeys(re.findall(r"\bK[0-9]+\b", code))
        return [(k, self.ns.values[k]) for k in seen if k in self.ns.values]


_NO_PAYMENTS = Ledger()  # the ledger of a cycle given none: only read (payments makes a new one)


class _Made:
    """What one cycle's generated code returned, and the public values made from it when read."""

    __slots__ = ("_state", "backend", "ledger_in", "out", "percepts", "threshold")

    def __init__(
        self,
        backend: ScalarBackend,
        percepts: list[Entity],
        threshold: float,
        ledger: Ledger | None,
        out: Any,  # what the generated cycle returns
    ) -> None:
        self.backend = backend
        self.percepts = percepts
        self.threshold = threshold
        self.ledger_in = ledger
        self.out = out
        self._state: BeliefState | None = None

    def _ledger_in(self) -> Ledger:
        return _NO_PAYMENTS if self.ledger_in is None else self.ledger_in

    def state(self) -> BeliefState:
        got = self._state
        if got is None:
            w, stores, d = self.out[0], self.out[1], self.out[2]
            b = self.backend
            got = self._state = BeliefState.stored(list(self.percepts), self.threshold, d, stores, w, b)
        return got

    def ledger(self) -> Ledger:
        return ref.payments(self.backend.program.motives, self.out[3], self._ledger_in())

    def utilities(self) -> dict[InstanceKey, UtilityEntry]:
        return _entries(self.backend.program.motives, self.out[3], self._ledger_in(), self.state())()

    def totals(self, dt: float = 1.0) -> tuple[dict[InstanceKey, float], set[InstanceKey]]:
        out = self.out
        if dt == 1.0 and len(out) > 9:  # a scene's function summed them (pyscene); read only
            return out[9][0], set(out[9][1])
        return ref.utility_totals(self.backend.program.motives, self.out[3], self._ledger_in(), dt)


def _entries(
    motives: Sequence[ir.Rule], bests: list[Store], ledger: Ledger, state: BeliefState
) -> Callable[[], dict[InstanceKey, UtilityEntry]]:
    def attrs_of(key: InstanceKey) -> dict[str, Any] | None:
        stores = state.stores
        if stores is None:
            inst = state.instances.get(key)
            return None if inst is None else inst.attrs
        store = stores.get(key[0])
        rec = store.get(key[1]) if store is not None else None
        return None if rec is None else rec[1]

    return lambda: ref.utility_entries(motives, bests, ledger, attrs_of)


def _args_env(rule: ir.Rule, it: Intention) -> list[Any]:
    env: list[Any] = [None] * len(rule.slots)
    for slot, value in zip(rule.args, it.args, strict=True):
        env[slot] = value
    return env


def _veracity_in(store: Store, key: InstanceKey) -> float:
    rec = store.get(key[1])
    return 0.0 if rec is None else rec[0]


def _as_lines(text: str) -> Lines:
    out = Lines()
    for line in text.splitlines():
        stripped = line.lstrip(" ")
        out.add(stripped, (len(line) - len(stripped)) // 4)
    return out


def _function_text(source: str, name: str) -> str:
    lines = source.splitlines()
    out: list[str] = []
    inside = False
    for line in lines:
        if line.startswith(f"def {name}("):
            inside = True
        elif inside and line.startswith("def "):
            break
        if inside:
            out.append(line)
    return "\n".join(out)
