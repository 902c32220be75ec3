"""What a single columnar cycle reports: a :class:`CycleResult` made from a grounding and one
step (a batch of one), with the reference's diagnostics for exactly the matches that failed,
the intentions' results, the changes and predictions (made when read), and the next percepts."""

from __future__ import annotations

import functools
import math
from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np

from pug_agent.compiler import ir
from pug_agent.compiler import reference as ref
from pug_agent.compiler.colgrounding import Grounding
from pug_agent.compiler.colgroup import GroupRun
from pug_agent.compiler.colmemory import tracks
from pug_agent.compiler.colstep import Detail, Step
from pug_agent.compiler.colstores import InstanceStore, MotiveStore
from pug_agent.compiler.ground import STATIC, Member, Source, decode, id_keys
from pug_agent.frame import Arr, Frame
from pug_agent.inference import BeliefState, Diagnostic, InstanceKey
from pug_agent.memory import AttrValue, Entity, EntityId
from pug_agent.motives import Ledger
from pug_agent.processes import Changes, Prediction
from pug_agent.results import CycleResult
from pug_agent.skills import Controls, IntentionResult


class Report:
    """A single cycle's :class:`CycleResult`, from a grounding and one step (a batch of one)."""

    def __init__(
        self, g: Grounding, st: Step, detail: Detail, ledger: Ledger, threshold: float, record: bool
    ):
        self.g, self.st, self.detail = g, st, detail
        self.ledger, self.threshold, self.record = ledger, threshold, record
        self.diagnostics: list[Diagnostic] = []

    def result(self) -> CycleResult:
        g, st, detail = self.g, self.st, self.detail
        program = g.backend.program
        self._failures()
        stores = {p: InstanceStore(g, p, detail.instances[p]) for p in g.instances}
        state = BeliefState(
            g.frame,
            None,
            None,
            self.threshold,
            self.diagnostics,
            stores=stores,
            wm=None,
            origin=g.backend,
        )
        bests = [MotiveStore(g, r.index, st.motives.get(r.index)) for r in program.motives]
        motives = program.motives
        new_ledger = self._payments()

        def attrs_of(key: InstanceKey) -> dict[str, AttrValue] | None:
            store = stores.get(key[0])
            rec = store.get(key[1]) if store is not None else None
            return None if rec is None else rec[1]

        entries = lambda: ref.utility_entries(motives, bests, self.ledger, attrs_of)
        results, controls = self._intentions(stores)
        if self.record or g.lacking:
            predictions, changes = self._changes()
            changes_made: Any = changes
        else:  # made when read
            predictions, changes_made = [], Lazy(lambda: self._changes()[1])
        nxt = g.backend.percepts_at(g, st.next[0])
        if g.lacking:
            nxt = _changed(g, nxt, changes_made)
        totals = functools.partial(ref.utility_totals, motives, bests, self.ledger)
        return CycleResult(
            state,
            entries,
            None,
            results,
            controls,
            predictions,
            changes_made,
            nxt,
            new_ledger,
            self.diagnostics,
            totals,
        )

    def _payments(self) -> Ledger:
        """The ledger after this cycle, from the motives' arrays: :func:`reference.payments`."""
        g, ledger = self.g, self.ledger
        new = ledger.copy()
        for r in g.backend.program.motives:
            got = self.st.motives.get(r.index)
            if not r.achievement or got is None:
                continue
            u, exists = got[0][0], got[1][0]
            inst = g.motive_inst[r.index]
            for i in np.flatnonzero(exists & (u != 0.0)).tolist():
                key = (r.index, (inst.pred, inst.ids[i]))
                if key not in ledger.paid:
                    new.paid.add(key)
        return new

    def _entity(self, src: Source, row: int, w: Arr, controlled: bool) -> Entity:
        """The entity a source row is, with the numbers of ``w`` (and its controls, if ``controlled``)."""
        g = self.g
        attrs: dict[str, Any] = {}
        table = g.frame.tables.get(src.type)
        if table is not None:
            base = g.frame[self._position(src.type, row)]
            attrs.update(base.attrs)
        values = g.vocab.values
        written = {a for t, a, _ in g.control_cols if t == src.type} if controlled else set()
        for a, (start, present) in src.numbers.items():
            if present[row] or a in written:
                attrs[a] = float(w[start + row])
        for a, codes in src.names.items():
            if codes[row] >= 0:
                attrs[a] = values[codes[row]]
        return Entity(src.type, src.ids[row], attrs, float(w[src.veracity + row]))

    def _position(self, t: str, row: int) -> int:
        pos = getattr(self, "_pos", None)
        if pos is None:
            pos = self._pos = {key: i for i, key in enumerate(self.g.frame.order)}
        return pos[(t, row)]

    def _failures(self) -> None:
        """Diagnostics of the matches that failed, from the reference on those very entities."""
        g, st = self.g, self.st
        self.diagnostics.extend(g.diagnostics)
        seen: set[tuple[int, int, int, tuple[int, ...]]] = set()
        for run, mem, bad, orig, owner in self.detail.failed:
            rule = mem.rule
            w = st.wc[0] if rule.kind is ir.Kind.PROCESS else st.entities_before()
            for j in np.flatnonzero(bad[0]).tolist():
                controlled = rule.kind is ir.Kind.PROCESS
                ents = [
                    self._entity(src, int(rows[j]), w, controlled)  # type: ignore[arg-type]  # the working arrays are what _entity reads
                    for src, rows in zip(run.join.sources, run.join.rows, strict=True)
                ]
                env: list[Any] = [None] * len(rule.slots)
                which = -1
                if mem.prebound is not None:
                    which = int(self._which(owner, run, j))
                    for slot, v in zip(rule.args, g.intentions[which].args, strict=True):
                        env[slot] = v
                    if rule.remembers:  # a PID skill's integral and rate, as its kernel read them
                        track = tracks(g.memory, st.w[0])[which]
                        if rule.integral is not None:
                            env[rule.integral] = track.integral
                        if rule.rate is not None:
                            env[rule.rate] = track.rate
                done, level, failure = ref.pinned(rule, ents, env)
                if failure is not None:
                    rows_key = tuple(int(rows[j]) for rows in run.join.rows[: level + 1])
                    key = (id(orig), level, which, rows_key)
                    if key not in seen:
                        seen.add(key)
                        self.diagnostics.append(failure.diagnostic(orig))
                    continue
                if done is None or rule is not orig:  # a check has no values of its own
                    continue
                try:
                    if rule.kind is ir.Kind.CONCEPT:
                        ref.concept_instance(rule, done)
                    elif rule.kind is ir.Kind.MOTIVE:
                        ref.motive_instance(rule, done)
                    elif rule.kind is ir.Kind.SKILL:
                        ref.skill_match(rule, done, self._veracity)
                    else:
                        ref.outputs_of(rule, done, "change")
                except ref.MatchError as f:
                    self.diagnostics.append(f.diagnostic(rule))
        if self.detail.overflow:
            self.diagnostics.append(Diagnostic("<changes>", "the change of an attribute overflows"))

    def _which(self, owner: GroupRun, run: GroupRun, j: int) -> int:
        """The intention of match ``j`` of a skill's group (or of one of its checks)."""
        assert run.join.prebound is not None
        return self.g.kept[id(owner.rules[0])][int(run.join.prebound[j])]

    def _veracity(self, key: InstanceKey) -> float:
        pred, ident = key
        inst = self.g.instances.get(pred)
        if inst is None or inst.source is None:
            return 0.0
        find = self.g.vocab.find
        if isinstance(ident, tuple):
            k = id_keys([np.array([find(p)], dtype=np.int64) for p in ident])
            rows = inst.source.row_of(k, len(ident))
        else:
            rows = inst.source.row_of(np.array([find(ident)], dtype=np.int64), 0)
        if rows[0] < 0:
            return 0.0
        return float(self.detail.instances[pred][0][0, rows[0]])

    def _intentions(self, stores: Mapping[str, Any]) -> tuple[list[IntentionResult], Controls]:
        g, st = self.g, self.st
        program = g.backend.program
        results = [IntentionResult(it, False, 0.0) for it in g.intentions]
        controls: Controls = {}
        unapplied: Controls = {}
        assert st.controls is not None  # a single cycle's step (Grounding.step) sums them all
        for t, a, cols in g.control_cols:
            src = g.sources[t]
            values = st.controls[0, cols].tolist()
            for ident, v in zip(src.ids, values, strict=True):
                controls.setdefault((t, ident), {})[a] = v
        applied = set(controls)
        for r, it in zip(results, g.intentions, strict=True):
            rule = program.skills[it.skill]
            env: list[Any] = [None] * len(rule.slots)
            for slot, v in zip(rule.args, it.args, strict=True):
                env[slot] = v
            first = ref.target_activation(rule, env, self._veracity)
            if first is not None:
                r.activation = first
        for n, track in tracks(g.memory, st.w[0]).items():  # the PID skills' (colmemory)
            results[n].memory = track
        for run, which, values, ok, mismatch in self.detail.skills:
            (mem,) = run.members
            rule = mem.rule
            keys = []
            for o in rule.outputs:
                ids = decode(o.id, mem, g.vocab, np.arange(mem.n))
                keys.append([(o.type, i) for i in ids])
            for j in np.flatnonzero(ok[0]).tolist():
                r = results[int(which[j])]
                mm = float(mismatch[0, j])
                produced = []
                k = 0
                for o, ks in zip(rule.outputs, keys, strict=True):
                    for name, _ in o.attrs:
                        produced.append((ks[j], name, float(values[k][0, j])))
                        k += 1
                mine: Controls = {}
                ref.add_controls(r, mine, mm, produced)
                for ent, d in mine.items():
                    if ent in applied:
                        continue  # in the totals already
                    have = unapplied.setdefault(ent, {})
                    for name, v in d.items():
                        have[name] = have.get(name, 0.0) + v
        for ent, d in ref.limit_controls(program, unapplied).items():  # reported, not written on any entity
            controls.setdefault(ent, {}).update(d)
        return results, controls

    def _changes(self) -> tuple[list[Prediction], Changes]:
        g = self.g
        preds: list[Prediction] = []
        changes: Changes = {}
        for run, mem, values, ok in self.detail.processes:
            rule = mem.rule
            at = np.flatnonzero(ok[0])
            if not len(at):
                continue
            cols = []
            for o in rule.outputs:
                ids = decode(o.id, mem, g.vocab, at)
                for name, _ in o.attrs:
                    cols.append((o.type, ids, name))
            vals = [v[0, at].tolist() for v in values]
            args = [_slot_values(g, run, mem, s, at, self.st.wc[0]) for s in rule.args]
            for n in range(len(at)):
                produced = [(((t, ids[n])), name, vals[k][n]) for k, (t, ids, name) in enumerate(cols)]
                env_args = [a[n] for a in args]
                ref.add_changes(
                    changes, preds if self.record else None, rule, _ArgsEnv(rule, env_args), produced
                )
        return preds, changes


def _slot_values(g: Grounding, run: GroupRun, mem: Member, slot: int, at: Arr, w: Arr) -> list[Any]:
    """The values of a slot bound by an element, for the matches ``at``."""
    if mem.kinds.get(slot) == STATIC:
        values = g.vocab.values
        return [values[c] for c in mem.codes[slot][at].tolist()]
    return [float(x) for x in w[mem.cols[slot][at]].tolist()]


class Lazy(Mapping[Any, Any]):
    """A mapping made the first time it is read."""

    def __init__(self, make: Any) -> None:
        self._make = make
        self._got: dict[Any, Any] | None = None

    def _all(self) -> dict[Any, Any]:
        if self._got is None:
            self._got = self._make()
        return self._got

    def __getitem__(self, key: Any) -> Any:
        return self._all()[key]

    def __iter__(self) -> Iterator[Any]:
        return iter(self._all())

    def __len__(self) -> int:
        return len(self._all())

    def __repr__(self) -> str:
        return repr(self._all())


class _ArgsEnv(list):
    """An environment in which only a rule's arguments are known (what a prediction records)."""

    def __init__(self, rule: ir.Rule, values: list[Any]) -> None:
        super().__init__([None] * len(rule.slots))
        for slot, v in zip(rule.args, values, strict=True):
            self[slot] = v


def _changed(g: Grounding, nxt: Frame, changes: Changes) -> Frame:
    """Attributes a change gave to entities that lacked them, or that held a name there."""
    extra: dict[tuple[str, str], Arr] = {}
    controlled = {(t, a) for t, a, _ in g.control_cols}
    for (t, ident), d in changes.items():
        table = nxt.tables.get(t)
        if table is None:
            continue
        src = g.sources[t]
        rows = _row_index(table).get(ident)
        if rows is None:
            continue
        for a in d:
            if (t, a) in controlled or (a in src.numbers and src.numbers[a][1][rows]):
                continue  # applied in the working array
            col = extra.get((t, a))
            if col is None:
                base = table.numbers.get(a)
                col = extra[(t, a)] = base.copy() if base is not None else np.full(table.n, np.nan)
            old = col[rows]
            if old != old:
                old = 0.0
            new = old + d[a]
            if math.isfinite(new):
                col[rows] = new
    if not extra:
        return nxt
    out = nxt.with_numbers(extra)
    for (t, a), _ in extra.items():  # a name the change replaced by a number
        table = out.tables[t]
        if a in table.names:
            codes = table.names[a].copy()
            codes[extra[(t, a)] == extra[(t, a)]] = -1
            table.names = {**table.names, a: codes}
    return out


def _row_index(table: Any) -> dict[EntityId, int]:
    got = getattr(table, "_rows", None)
    if got is None:
        got = {ident: i for i, ident in enumerate(table.ids)}
        table._rows = got
    return got
