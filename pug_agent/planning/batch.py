"""Batch mental simulation: many candidate plans from one start, stepped together in numpy.

During a simulation the entities never change, only their numbers do.  So the
knowledge base is *grounded* once per call against the starting percepts: every
rule's possible matches are enumerated from types, ids and string attributes,
and what depends on numbers (tests, numeric equalities, whether a belief is
held) becomes a mask computed each step.  Each step then evaluates every rule
once, over an array of shape (candidates, matches), with the expressions
compiled into numpy functions.  Candidate plans differ only in which
intentions they include, a (candidates, intentions) mask.

The result agrees with the generic interpreter (tests/planning/test_batch.py),
with two documented departures (docs/semantics.md): a match whose expression
fails (division by zero, log of a negative) is dropped when its result is not
finite, rather than by catching the exception; and when two matches give one
instance the same veracity, the first in grounding order wins.  Knowledge it
cannot ground (recursive concepts, an attribute that is read or changed but
missing from the percepts, a variable that is a number in one match and a
string in another) raises :class:`GroundingError`, and :class:`BatchEvaluator`
then uses the generic interpreter.
"""

from __future__ import annotations

from collections.abc import Collection, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from pug_agent import expressions as ex
from pug_agent.cycle import Interpreter
from pug_agent.inference import InstanceKey
from pug_agent.memory import Entity, EntityId
from pug_agent.motives import Ledger
from pug_agent.planning.grounding import (
    Columns,
    Gather,
    Grounded,
    GroundingError,
    Source,
    full_shape,
    ground,
    make_id,
    scatter_matrix,
)
from pug_agent.planning.rollout import Budget, InterpreterEvaluator, Plan, Rollout
from pug_agent.planning.vecexpr import Arr, VecFn, checked, compile_vec, may_fail
from pug_agent.skills import Intention

__all__ = ["BatchEvaluator", "BatchSimulator", "GroundingError"]


# --------------------------------------------------------------------------- the compiled simulator


@dataclass
class _Concept:
    predicate: str
    g: Grounded
    veracity: VecFn
    attrs: list[tuple[str, VecFn]]  # numeric head attributes
    static: list[tuple[str, ex.Expr]]  # head attributes fixed by the grounding
    ids: list[EntityId]  # instance id per match
    risky: bool = True  # an expression may give a non-finite value


def _rule_values(r: _Concept, nums: list[Arr], w: Arr, b_n: int) -> tuple[Arr, Any, list[Arr]]:
    """One concept's veracities, match mask and head attributes over a batch, each (B, matches)."""
    vals, mask = r.g.values_from(nums, w)
    v = full_shape(r.veracity(vals), b_n, r.g.n)
    ok = checked(mask, v, r.risky)
    hv = []
    for _, fn in r.attrs:
        x = full_shape(fn(vals), b_n, r.g.n)
        ok = checked(ok, x, r.risky)
        hv.append(x)
    return v, ok, hv


@dataclass
class _InstanceGroup:
    """The instances of one predicate and the matches (over all its rules) that give them."""

    predicate: str
    rules: list[_Concept]
    keys: list[InstanceKey]
    pad: Arr  # (n_inst, k) match index into the concatenation, -1 padded
    ver_cols: Arr
    held_cols: Arr
    num_attrs: list[tuple[str, Arr]]  # attr -> (n_inst,) columns
    # what later rules read (filled in once everything is grounded)
    needed: bool = True
    need_ver: bool = True
    need_held: bool = True
    single: bool = False
    identity: bool = False


@dataclass
class _Level:
    """Concept groups evaluated together from one gather; those with one match per instance
    (``fused``) have their veracities clipped, picked and written together."""

    fused: list[_InstanceGroup]
    others: list[_InstanceGroup]
    gather: Gather
    pick: Arr | None  # column of each fused instance in the concatenated scores; None: in order
    ver_cols: Arr  # of the fused instances
    held_cols: Arr | None  # of the fused instances, when some are read


@dataclass
class _Motive:
    index: int
    achievement: bool
    g: Grounded
    utility: VecFn
    inst: Arr  # (n,) utility-instance index per match
    risky: bool = True


class BatchSimulator:
    """The knowledge of an interpreter grounded against one set of starting percepts."""

    def __init__(
        self, interpreter: Interpreter, percepts: Sequence[Entity], intentions: Sequence[Intention]
    ) -> None:
        self.interpreter = interpreter
        self.threshold = interpreter.threshold
        cols = self.cols = Columns()
        self.percepts = list(percepts)
        sources: dict[str, list[Source]] = {}
        self.pcols: dict[tuple[str, EntityId, str], int] = {}
        for e in self.percepts:
            attrs: dict[str, tuple[str, object]] = {}
            for k, v in e.attrs.items():
                if isinstance(v, (int, float)) and not isinstance(v, bool):
                    c = cols.col(("p", e.type, e.id, k), float(v))
                    self.pcols[(e.type, e.id, k)] = c
                    attrs[k] = ("col", c)
                else:
                    attrs[k] = ("static", v)
            sources.setdefault(e.type, []).append(Source(e.type, e.id, attrs, ("static", e.veracity), None))
        for _, recursive in interpreter.inference.strata:
            if recursive:
                raise GroundingError("recursive concepts")
        self._concepts(interpreter, sources, cols)
        self._motives(interpreter, sources, cols)
        self._skills(interpreter, sources, cols, intentions)
        self._processes(interpreter, sources, cols)
        self.percept_cols = np.array(sorted(self.pcols.values()), dtype=np.intp)
        self.ctrl_idx = np.array(self.ctrl_cols, dtype=np.intp)
        self.init = np.array(cols.init, dtype=float)
        width = len(self.init)
        # instance columns nobody reads are not computed
        needed: set[int] = set()
        for g in self._all_grounded():
            if g.num_idx is not None:
                needed.update(int(c) for c in g.num_idx.ravel())
            needed.update(int(c) for c in np.ravel(g.checks_a))
            needed.update(int(c) for c in np.ravel(g.checks_b))
            needed.update(int(c) for c in np.ravel(g.held))
        for _, _, tcols, _, _ in self.skills:
            needed.update(int(c) for c in tcols)
        self.needed = needed
        for grp in self.groups:
            grp.need_ver = any(int(c) in needed for c in grp.ver_cols)
            grp.need_held = any(int(c) in needed for c in grp.held_cols)
            need_attr = any(int(c) in needed for _, acols in grp.num_attrs for c in acols)
            grp.needed = grp.need_ver or grp.need_held or need_attr
            grp.single = grp.pad.shape[1] == 1 and bool((grp.pad >= 0).all())
            grp.identity = grp.single and np.array_equal(grp.pad[:, 0], np.arange(len(grp.keys)))
        # every skill's control terms, side by side, scatter into control columns in one product
        blocks = [scatter_matrix([tc for tc, _ in ctl], width) for _, _, _, ctl, _ in self.skills]
        self.skill_scatter = np.concatenate(blocks) if blocks else np.zeros((0, width))
        self.all_owners = (
            np.concatenate([owners for _, owners, _, _, _ in self.skills])
            if self.skills
            else np.zeros(0, dtype=np.intp)
        )
        # one gather per phase of a step: each level of concepts, motives and skills, processes
        self.levels = self._levels(interpreter)
        self.choice_gather = Gather([m.g for m in self.motives] + [g for g, *_ in self.skills])
        self.process_gather = Gather([g for g, *_ in self.processes])
        self.aim_cols = (
            np.concatenate([tcols for _, _, tcols, _, _ in self.skills])
            if self.skills
            else np.zeros(0, dtype=np.intp)
        )
        self.aim_slices = []
        offset = 0
        for g, *_ in self.skills:
            self.aim_slices.append(slice(offset, offset + g.n))
            offset += g.n
        self.one_term_per_skill = all(len(controls) == 1 for _, _, _, controls, _ in self.skills)
        self.owner_scatter = np.zeros((len(self.all_owners), len(self.intentions)))
        self.owner_scatter[np.arange(len(self.all_owners)), self.all_owners] = 1.0
        self.process_scatter = [scatter_matrix([tc for tc, _ in ch], width) for _, ch, _ in self.processes]
        # every process's changes in one product, when that adds the same numbers: at most two terms per
        # column, whose sum does not depend on the order
        self.process_stack = (
            np.concatenate(self.process_scatter) if self.process_scatter else np.zeros((0, width))
        )
        self.fused_processes = bool(self.process_scatter) and self.process_stack.sum(axis=0).max() <= 2.0
        self._true_masks: dict[tuple[int, ...], Arr] = {}
        self.motive_unique = [len(set(m.inst.tolist())) == len(m.inst) for m in self.motives]
        self.motive_cols = []  # the instances each motive has a match for
        for m in self.motives:
            has = np.zeros(len(self.ukeys), dtype=bool)
            has[m.inst] = True
            self.motive_cols.append(has)

    def _concepts(self, interpreter: Interpreter, sources: dict[str, list[Source]], cols: Columns) -> None:
        # concepts, stratum by stratum
        self.groups: list[_InstanceGroup] = []
        self.inst_cols: dict[InstanceKey, int] = {}
        self.concept_strata: list[list[_InstanceGroup]] = []
        for stratum, _ in interpreter.inference.strata:
            self.concept_strata.append([])
            by_pred: dict[str, list[_Concept]] = {}
            for cc in stratum:
                c = cc.concept
                g = ground(c.elements, c.tests, c.binds, sources, cols)
                assert c.head.id is not None
                ids = [make_id(c.head.id, st) for st in g.statics]
                numeric = [
                    (a, compile_vec(e, g.var_slots, checked=True))
                    for a, e in c.head.attrs
                    if not _is_static(e, g)
                ]
                static = [(a, e) for a, e in c.head.attrs if _is_static(e, g)]
                by_pred.setdefault(c.head.type, []).append(
                    _Concept(
                        c.head.type,
                        g,
                        compile_vec(c.veracity, g.var_slots, checked=True),
                        numeric,
                        static,
                        ids,
                        may_fail(c.veracity) or any(may_fail(e) for _, e in c.head.attrs),
                    )
                )
            new_sources: dict[str, list[Source]] = {}
            for pred, rules in by_pred.items():
                keys: list[InstanceKey] = []
                members: dict[InstanceKey, list[int]] = {}
                offset = 0
                for r in rules:
                    for j, ident in enumerate(r.ids):
                        key = (pred, ident)
                        if key not in members:
                            members[key] = []
                            keys.append(key)
                        members[key].append(offset + j)
                    offset += r.g.n
                kmax = max((len(v) for v in members.values()), default=1)
                pad = np.full((len(keys), kmax), -1, dtype=np.intp)
                for i, key in enumerate(keys):
                    pad[i, : len(members[key])] = members[key]
                num_names = [a for a, _ in rules[0].attrs]
                if any([a for a, _ in r.attrs] != num_names for r in rules):
                    raise GroundingError(f"rules for {pred} compute different attributes")
                static_attrs: dict[InstanceKey, dict[str, object]] = {k: {} for k in keys}
                for r in rules:
                    for a, e in r.static:
                        for j, ident in enumerate(r.ids):
                            static_attrs[(pred, ident)][a] = _static_value(e, r.g, j)
                ver = np.array([cols.col(("v", k)) for k in keys], dtype=np.intp)
                held = np.array([cols.col(("h", k)) for k in keys], dtype=np.intp)
                num_attrs = [
                    (a, np.array([cols.col(("a", k, a)) for k in keys], dtype=np.intp)) for a in num_names
                ]
                for i, k in enumerate(keys):
                    self.inst_cols[k] = int(ver[i])
                    src_attrs: dict[str, tuple[str, object]] = {
                        a: ("static", v) for a, v in static_attrs[k].items()
                    }
                    for a, arr in num_attrs:
                        src_attrs[a] = ("col", int(arr[i]))
                    new_sources.setdefault(pred, []).append(
                        Source(pred, k[1], src_attrs, ("col", int(ver[i])), int(held[i]))
                    )
                self.groups.append(_InstanceGroup(pred, rules, keys, pad, ver, held, num_attrs))
                self.concept_strata[-1].append(self.groups[-1])
            for pred, srcs in new_sources.items():
                sources.setdefault(pred, []).extend(srcs)

    def _levels(self, interpreter: Interpreter) -> list[_Level]:
        """Strata that do not depend on one another, evaluated together: a level of concepts reads
        only concepts of earlier levels."""
        level_of: dict[str, int] = {}
        by_level: list[list[_InstanceGroup]] = []
        for (stratum, _), groups in zip(interpreter.inference.strata, self.concept_strata, strict=True):
            deps = {d for cc in stratum for d in cc.depends if d in level_of}
            level = 1 + max((level_of[d] for d in deps), default=-1)
            for cc in stratum:
                level_of[cc.predicate] = level
            while len(by_level) <= level:
                by_level.append([])
            by_level[level].extend(grp for grp in groups if grp.needed)
        levels = []
        for groups in by_level:
            fused = [grp for grp in groups if grp.single]
            others = [grp for grp in groups if not grp.single]
            pick, offset = [], 0
            for grp in fused:
                pick.append(grp.pad[:, 0] + offset)
                offset += sum(r.g.n for r in grp.rules)
            flat = np.concatenate(pick) if pick else np.zeros(0, dtype=np.intp)
            levels.append(
                _Level(
                    fused,
                    others,
                    Gather([r.g for grp in fused + others for r in grp.rules]),
                    None if np.array_equal(flat, np.arange(offset)) else flat,
                    np.concatenate([grp.ver_cols for grp in fused]) if fused else flat,
                    np.concatenate([grp.held_cols for grp in fused])
                    if any(grp.need_held for grp in fused)
                    else None,
                )
            )
        return levels

    def _motives(self, interpreter: Interpreter, sources: dict[str, list[Source]], cols: Columns) -> None:
        # motives
        self.motives: list[_Motive] = []
        self.ukeys: list[InstanceKey] = []
        uindex: dict[InstanceKey, int] = {}
        for cm in interpreter.utilities.motives:
            m = cm.motive
            g = ground(m.conditions, m.tests, (), sources, cols)
            assert m.head.id is not None
            inst = []
            for s in g.statics:
                key = (m.head.type, make_id(m.head.id, s))
                if key not in uindex:
                    uindex[key] = len(self.ukeys)
                    self.ukeys.append(key)
                inst.append(uindex[key])
            self.motives.append(
                _Motive(
                    cm.index,
                    cm.achievement,
                    g,
                    compile_vec(m.utility, g.var_slots, checked=True),
                    np.array(inst, dtype=np.intp),
                    may_fail(m.utility),
                )
            )
        self.uindex = uindex

    def _skills(
        self,
        interpreter: Interpreter,
        sources: dict[str, list[Source]],
        cols: Columns,
        intentions: Sequence[Intention],
    ) -> None:
        # skills: one grounding per skill over all its intentions
        self.intentions = list(dict.fromkeys(intentions))
        interpreter.execution.check(self.intentions)
        control_attrs = interpreter.kb.control_attrs()
        self.ctrl_cols: list[int] = []
        for e in self.percepts:
            for a in control_attrs.get(e.type, ()):
                c = self.pcols.get((e.type, e.id, a))
                if c is None:
                    raise GroundingError(f"percept {e.type} {e.id} has no control attribute ^{a}")
                self.ctrl_cols.append(c)
        self.skills: list[tuple[Grounded, Arr, Arr, list[tuple[Arr, VecFn]], bool]] = []
        for name, cs in interpreter.execution.skills.items():
            mine = [(n, i) for n, i in enumerate(self.intentions) if i.skill == name]
            if not mine:
                continue
            skill = cs.skill
            pre = [dict(zip(cs.arg_names, i.args, strict=True)) for _, i in mine]
            g = ground(skill.elements, skill.tests, (), sources, cols, pre, extra=[ex.MISMATCH])
            owners = [mine[int(o)][0] for o in g.origin]
            aim = skill.target
            assert aim.id is not None
            tcols = []
            for s in g.statics:
                key = (aim.type, make_id(aim.id, s))
                tcols.append(self.inst_cols.get(key, cols.const(0.0)))
            controls: list[tuple[Arr, VecFn]] = []
            risky = any(may_fail(e) for p in skill.control for _, e in p.attrs)
            for p in skill.control:
                assert p.id is not None
                for a, expr in p.attrs:
                    dests = []
                    for s in g.statics:
                        c = self.pcols.get((p.type, make_id(p.id, s), a))
                        dests.append(-1 if c is None or c not in self.ctrl_cols else c)
                    controls.append(
                        (np.array(dests, dtype=np.intp), compile_vec(expr, g.var_slots, checked=True))
                    )
            self.skills.append(
                (g, np.array(owners, dtype=np.intp), np.array(tcols, dtype=np.intp), controls, risky)
            )

    def _processes(self, interpreter: Interpreter, sources: dict[str, list[Source]], cols: Columns) -> None:
        # processes
        self.processes: list[tuple[Grounded, list[tuple[Arr, VecFn]], bool]] = []
        for cp in interpreter.projection.processes:
            pr = cp.process
            g = ground(pr.elements, pr.tests, (), sources, cols)
            changes = []
            shared: dict[object, object] = {}  # one displacement for a *dd and a *da of the same match
            for p in pr.changes:
                assert p.id is not None
                for a, expr in p.attrs:
                    dests = []
                    for s in g.statics:
                        ident = make_id(p.id, s)
                        c = self.pcols.get((p.type, ident, a))
                        if c is None and any(x.type == p.type and x.id == ident for x in self.percepts):
                            raise GroundingError(
                                f"process {pr.name} changes ^{a}, missing from {p.type} {ident}"
                            )
                        dests.append(-1 if c is None else c)
                    changes.append(
                        (np.array(dests, dtype=np.intp), compile_vec(expr, g.var_slots, shared, checked=True))
                    )
            self.processes.append((g, changes, any(may_fail(e) for p in pr.changes for _, e in p.attrs)))

    # ------------------------------------------------------------------ running

    def run(
        self,
        include: Arr,
        horizon: int,
        ledger: Ledger,
        until: Collection[InstanceKey] | None,
        dt: float = 1.0,
        *,
        stop_on_goals: bool = True,
        give_up: Sequence[tuple[InstanceKey, float] | None] | None = None,
    ) -> dict[str, Arr]:
        """Simulate ``include.shape[0]`` candidates; ``include[b, i]``: how many times plan b has
        intention i (a boolean mask for once; the interpreter sums a repeated intention's controls).

        Each candidate stops as :func:`pug_agent.simulation.simulate` would, or
        runs the whole horizon without ``stop_on_goals``; ``give_up`` as in
        :func:`pug_agent.simulation.simulate`, per candidate.
        """
        b_n = include.shape[0]
        cut_k = np.full(b_n, -1, dtype=np.intp)
        cut_floor = np.zeros(b_n)
        for b, cut in enumerate(give_up or ()):
            if cut is not None and cut[0] in self.uindex:
                cut_k[b], cut_floor[b] = self.uindex[cut[0]], cut[1]
        cutting = bool((cut_k >= 0).any())
        gave_up = np.zeros(b_n, dtype=bool)
        counts = include.astype(float)
        repeated = bool(counts.max(initial=0.0) > 1.0)
        skill_cnt = [counts[:, owners] for _, owners, _, _, _ in self.skills]  # fixed for the run
        skill_inc = [c > 0.0 for c in skill_cnt]
        w = np.tile(self.init, (b_n, 1))
        n_u = len(self.ukeys)
        paid = np.zeros((len(self.motives), b_n, n_u), dtype=bool)
        for mi, m in enumerate(self.motives):
            for pk in ledger.paid:
                if pk[0] == m.index and pk[1] in self.uindex:
                    paid[mi, :, self.uindex[pk[1]]] = True
        focus = (
            None
            if until is None
            else np.array([i for i, k in enumerate(self.ukeys) if k in set(until)], dtype=np.intp)
        )
        alive = np.ones(b_n, dtype=bool)
        all_alive, any_alive = True, b_n > 0
        total = np.zeros(b_n)
        steps = np.zeros(b_n, dtype=np.intp)
        neg_first = np.full((b_n, n_u), -1, dtype=np.intp)
        neg_total = np.zeros((b_n, n_u))
        applicable = np.zeros((b_n, len(self.intentions)), dtype=bool)
        pending_end = np.zeros((b_n, n_u), dtype=bool)
        final_w = w.copy()
        final_paid = paid.copy()
        ctrl_mask = np.zeros(w.shape[1], dtype=bool)
        ctrl_mask[self.ctrl_idx] = True
        width = w.shape[1]
        strata = [lv.gather.bind(b_n, width) for lv in self.levels]
        choice_bound = self.choice_gather.bind(b_n, width)
        process_bound = self.process_gather.bind(b_n, width)
        with np.errstate(all="ignore"):
            for t in range(horizon):
                self._infer(w, strata)
                choice_nums = self.choice_gather.read(w, choice_bound)
                motive_nums, skill_nums = choice_nums[: len(self.motives)], choice_nums[len(self.motives) :]
                util = np.zeros((b_n, n_u))
                pending = np.zeros((b_n, n_u), dtype=bool)
                new_paid = paid.copy()
                for mi, m in enumerate(self.motives):
                    vals, mask = m.g.values_from(motive_nums[mi], w)
                    u = full_shape(m.utility(vals), b_n, m.g.n)
                    ok = checked(mask, u, m.risky)
                    if ok is True and self.motive_unique[mi]:  # every match holds, one per instance
                        best = np.zeros((b_n, n_u))
                        best[:, m.inst] = u
                        matched = self.motive_cols[mi]
                    else:
                        scored = u if ok is True else np.where(ok, u, -np.inf)
                        best = np.full((b_n, n_u), -np.inf)
                        if self.motive_unique[mi]:
                            best[:, m.inst] = scored
                        else:
                            np.maximum.at(best, (slice(None), m.inst), scored)  # type: ignore[arg-type]  # numpy's stubs take no tuple with a slice as ufunc.at's index
                        matched = best > -np.inf
                        best = np.where(matched, best, 0.0)
                    if m.achievement:
                        fresh = np.logical_and(matched, ~paid[mi])
                        pays = np.logical_and(fresh, best != 0.0)
                        util += np.where(pays, best, 0.0)
                        pending |= np.logical_and(fresh, best == 0.0)
                        new_paid[mi] |= pays
                    else:
                        util += best if dt == 1.0 else best * dt
                # controls
                terms: list[Arr] = []
                term_oks: list[Arr] = []  # per term, whether its match applies
                oks: list[Arr] = []
                mismatch = 1.0 - w[:, self.aim_cols]  # every skill's $mismatch, one slice each
                for (g, _, _, controls, risky), inc, cnt, part, nums in zip(
                    self.skills, skill_inc, skill_cnt, self.aim_slices, skill_nums, strict=True
                ):
                    vals, mask = g.values_from(nums, w)
                    vals[g.var_slots[ex.MISMATCH]] = mismatch[:, part]
                    ok = inc if mask is True else np.logical_and(mask, inc)
                    outs = [full_shape(fn(vals), b_n, g.n) for _, fn in controls]
                    if repeated:
                        outs = [v * cnt for v in outs]
                    if risky:
                        for v in outs:
                            ok = np.logical_and(ok, np.isfinite(v))
                    terms.extend(outs)
                    term_oks.extend(ok for _ in outs)
                    oks.append(ok)
                if terms:
                    every_ok = np.concatenate(oks, axis=1)
                    ok_terms = every_ok if self.one_term_per_skill else np.concatenate(term_oks, axis=1)
                    ctrl = np.where(ok_terms, np.concatenate(terms, axis=1), 0.0) @ self.skill_scatter
                else:
                    ctrl = np.zeros_like(w)
                if oks:
                    every_ok = every_ok if terms else np.concatenate(oks, axis=1)
                    app = (every_ok @ self.owner_scatter) > 0.0
                    applicable |= app if all_alive else np.logical_and(app, alive[:, None])
                wc = np.where(ctrl_mask, ctrl, w)
                delta = None if self.fused_processes else np.zeros_like(w)
                changed: list[Arr] = []
                process_nums = self.process_gather.read(wc, process_bound)
                for (g, changes, risky), sc, nums in zip(
                    self.processes, self.process_scatter, process_nums, strict=True
                ):
                    vals, mask = g.values_from(nums, wc)
                    ok = mask
                    outs = [full_shape(fn(vals), b_n, g.n) for _, fn in changes]
                    if risky:
                        for v in outs:
                            ok = np.logical_and(ok, np.isfinite(v))
                    if outs:
                        kept = outs if ok is True else [np.where(ok, v, 0.0) for v in outs]
                        if delta is None:
                            changed.extend(kept)
                        else:
                            delta += np.concatenate(kept, axis=1) @ sc
                if delta is None:
                    delta = (
                        np.concatenate(changed, axis=1) @ self.process_stack if changed else np.zeros_like(w)
                    )
                w_next = wc + (delta if dt == 1.0 else delta * dt)
                # bookkeeping for the live candidates
                a = alive
                every = all_alive
                if every:
                    total = total + util.sum(axis=1)
                    neg = util < 0.0
                    steps.fill(t + 1)
                    pending_end = pending
                else:
                    total = np.where(a, total + util.sum(axis=1), total)
                    neg = np.logical_and(util < 0.0, a[:, None])
                    steps = np.where(a, t + 1, steps)
                    pending_end = np.where(a[:, None], pending, pending_end)
                if neg.any():
                    neg_total += np.where(neg, util, 0.0)
                    neg_first = np.where(np.logical_and(neg, neg_first < 0), t, neg_first)
                paid = new_paid
                stop = None  # None: no candidate stops
                if stop_on_goals:
                    done = ~(pending if focus is None else pending[:, focus]).any(axis=1)
                    stop = np.logical_and(a, done)
                if cutting:
                    floor = neg_total[np.arange(b_n), np.maximum(cut_k, 0)]
                    quit_ = np.logical_and.reduce([a, cut_k >= 0, floor <= cut_floor])
                    gave_up |= quit_
                    stop = quit_ if stop is None else np.logical_or(stop, quit_)
                if every:
                    final_w, final_paid = w_next, paid
                else:
                    final_w = final_w.copy()
                    final_w[a] = w_next[a]
                    final_paid = final_paid.copy()
                    final_paid[:, a] = paid[:, a]
                if stop is not None:
                    alive = np.logical_and(alive, ~stop)
                    all_alive = bool(alive.all())
                    any_alive = bool(alive.any())
                w = w_next
                if not any_alive:
                    break
        return {
            "total": total,
            "steps": steps,
            "neg_first": neg_first,
            "neg_total": neg_total,
            "applicable": applicable,
            "pending": pending_end,
            "final_w": final_w,
            "paid": final_paid,
            "alive": alive,
            "gave_up": gave_up,
        }

    def _all_grounded(self) -> list[Grounded]:
        out = [r.g for grp in self.groups for r in grp.rules]
        out += [m.g for m in self.motives]
        out += [g for g, *_ in self.skills]
        out += [g for g, *_ in self.processes]
        return out

    def _infer(self, w: Arr, strata: list[tuple[Arr, Arr, list[list[Arr]]]]) -> None:
        b_n = w.shape[0]
        thr = self.threshold
        for lv, bound in zip(self.levels, strata, strict=True):
            nums = iter(lv.gather.read(w, bound))
            if lv.fused:
                self._infer_fused(w, lv, nums, b_n, thr)
            for grp in lv.others:
                self._infer_group(w, grp, nums, b_n, thr)

    def _infer_fused(self, w: Arr, lv: _Level, nums: Iterator[list[Arr]], b_n: int, thr: float) -> None:
        vs: list[Arr] = []
        oks: list[Any] = []
        attr_sets: list[list[list[Arr]]] = []
        all_hold = True
        for grp in lv.fused:
            attr_vals = []
            for r in grp.rules:
                v, ok, hv = _rule_values(r, next(nums), w, b_n)
                vs.append(v)
                oks.append(ok)
                all_hold = all_hold and ok is True
                attr_vals.append(hv)
            attr_sets.append(attr_vals)
        top = np.maximum(np.concatenate(vs, axis=1) if len(vs) > 1 else vs[0], 0.0)
        np.minimum(top, 1.0, out=top)
        if not all_hold:  # -1: the match does not hold
            held = [self._full_mask(ok, v.shape) for ok, v in zip(oks, vs, strict=True)]
            top = np.where(np.concatenate(held, axis=1) if len(held) > 1 else held[0], top, -1.0)
        if lv.pick is not None:
            top = top[:, lv.pick]
        # an instance no match gives has veracity 0
        w[:, lv.ver_cols] = top if all_hold else np.maximum(top, 0.0)
        if lv.held_cols is not None:
            w[:, lv.held_cols] = top >= thr
        for grp, attr_vals in zip(lv.fused, attr_sets, strict=True):
            for k, (_, acols) in enumerate(grp.num_attrs):
                if acols[0] not in self.needed:
                    continue
                allv = (
                    np.concatenate([hv[k] for hv in attr_vals], axis=1)
                    if len(attr_vals) > 1
                    else attr_vals[0][k]
                )
                w[:, acols] = allv if grp.identity else allv[:, grp.pad[:, 0]]

    def _full_mask(self, ok: Any, shape: tuple[int, ...]) -> Arr:
        """A match mask as an array of ``shape``; all-true masks made once (read only)."""
        if isinstance(ok, np.ndarray) and ok.shape == shape:
            return ok
        if ok is not True:
            return np.broadcast_to(ok, shape)
        got = self._true_masks.get(shape)
        if got is None:
            got = self._true_masks[shape] = np.ones(shape, dtype=bool)
            got.flags.writeable = False
        return got

    def _infer_group(
        self, w: Arr, grp: _InstanceGroup, nums: Iterator[list[Arr]], b_n: int, thr: float
    ) -> None:
        vs, attr_vals = [], []
        all_hold = True
        for r in grp.rules:
            v, ok, hv = _rule_values(r, next(nums), w, b_n)
            v = np.minimum(np.maximum(v, 0.0), 1.0)
            # -1: the match does not hold (True: every match holds)
            if ok is True:
                vs.append(v)
            else:
                all_hold = False
                vs.append(np.where(full_shape(ok, b_n, r.g.n), v, -1.0))
            attr_vals.append(dict(zip([a for a, _ in r.attrs], hv, strict=True)))
        scored = np.concatenate(vs, axis=1) if len(vs) > 1 else vs[0]
        if grp.single:  # one match per instance
            top = scored if grp.identity else scored[:, grp.pad[:, 0]]
            which = None
        else:
            scored = np.concatenate([scored, np.full((b_n, 1), -1.0)], axis=1)
            cand = scored[:, grp.pad]  # (B, n_inst, k); pad -1 picks the sentinel column
            best = cand.argmax(axis=2)
            top = np.take_along_axis(cand, best[:, :, None], axis=2)[:, :, 0]
            which = np.take_along_axis(np.broadcast_to(grp.pad, cand.shape), best[:, :, None], axis=2)[
                :, :, 0
            ]
        if grp.need_ver:  # an instance no match gives has veracity 0
            w[:, grp.ver_cols] = top if all_hold and grp.single else np.maximum(top, 0.0)
        if grp.need_held:
            w[:, grp.held_cols] = top >= thr
        for a, acols in grp.num_attrs:
            if acols[0] not in self.needed:
                continue
            allv = (
                np.concatenate([d[a] for d in attr_vals], axis=1) if len(attr_vals) > 1 else attr_vals[0][a]
            )
            if which is None:
                w[:, acols] = allv if grp.identity else allv[:, grp.pad[:, 0]]
            else:
                allv = np.concatenate([allv, np.zeros((b_n, 1))], axis=1)
                w[:, acols] = np.take_along_axis(allv, np.maximum(which, 0), axis=1)

    def percepts_at(self, row: Arr) -> list[Entity]:
        """The percepts with the numbers of one row of the working array."""
        out = []
        for e in self.percepts:
            attrs = dict(e.attrs)
            for k in attrs:
                c = self.pcols.get((e.type, e.id, k))
                if c is not None:
                    attrs[k] = float(row[c])
            out.append(Entity(e.type, e.id, attrs, e.veracity))
        return out


def _is_static(expr: ex.Expr, g: Grounded) -> bool:
    """A head attribute fixed by the grounding: a string constant or a variable bound to a string."""
    if isinstance(expr, ex.Const):
        return isinstance(expr.value, str)
    if isinstance(expr, ex.Var):
        slot = g.var_slots[expr.name]
        return any(s == slot and st is not None and st.dtype == object for s, _, st in g.gathers)
    return False


def _static_value(expr: ex.Expr, g: Grounded, j: int) -> object:
    if isinstance(expr, ex.Const):
        return expr.value
    if isinstance(expr, ex.Var):
        return g.statics[j].get(expr.name)
    raise GroundingError("a computed head attribute that is not a number")


# A batch step costs about as much as one interpreter cycle of a small scene whatever the batch
# size, an interpreter cycle grows with the entities perceived, and a batch runs until its longest
# candidate stops (bench/planning.py): with fewer than this many candidates x percepts, the
# interpreter, one plan after another, is as fast or faster.
MIN_BATCH = 8


class BatchEvaluator:
    """Evaluate candidate plans in one numpy batch; the interpreter for what does not ground.

    Calls where plans x percepts is below ``min_batch`` go to the interpreter too (same results,
    faster).
    """

    def __init__(self, interpreter: Interpreter, min_batch: int = MIN_BATCH) -> None:
        self.interpreter = interpreter
        self.fallback = InterpreterEvaluator(interpreter)
        self.min_batch = min_batch
        self.fallbacks = 0  # calls the knowledge could not be grounded for
        self.small = 0  # calls too small to batch
        self.last_unsupported = ""

    def rollouts(
        self,
        percepts: Sequence[Entity],
        ledger: Ledger,
        plans: Sequence[Plan],
        horizon: int,
        until: Collection[InstanceKey] | None,
        budget: Budget,
        dt: float = 1.0,
        give_up: Sequence[tuple[InstanceKey, float] | None] | None = None,
    ) -> list[Rollout]:
        if not plans:
            return []
        if len(plans) * len(percepts) < self.min_batch:
            self.small += 1
            return self.fallback.rollouts(percepts, ledger, plans, horizon, until, budget, dt, give_up)
        union = list(dict.fromkeys(i for p in plans for i in p))
        try:
            sim = BatchSimulator(self.interpreter, percepts, union)
        except GroundingError as exc:
            self.fallbacks += 1
            self.last_unsupported = str(exc)
            return self.fallback.rollouts(percepts, ledger, plans, horizon, until, budget, dt, give_up)
        index = {i: n for n, i in enumerate(sim.intentions)}
        include = np.zeros((len(plans), len(sim.intentions)))
        for b, p in enumerate(plans):
            for i in p:
                include[b, index[i]] += 1.0
        out = sim.run(include, horizon, ledger, until, dt, give_up=give_up)
        rollouts = []
        for b, plan in enumerate(plans):
            negative = {
                sim.ukeys[k]: (int(out["neg_first"][b, k]), float(out["neg_total"][b, k]))
                for k in range(len(sim.ukeys))
                if out["neg_first"][b, k] >= 0
            }
            pending = {sim.ukeys[k] for k in range(len(sim.ukeys)) if out["pending"][b, k]}
            applicable = {i for i in plan if out["applicable"][b, index[i]]}
            paid = set(ledger.paid)
            for mi, m in enumerate(sim.motives):
                for k in np.flatnonzero(out["paid"][mi, b]):
                    paid.add((m.index, sim.ukeys[int(k)]))
            rollouts.append(
                Rollout(
                    tuple(plan),
                    float(out["total"][b]),
                    int(out["steps"][b]),
                    negative,
                    pending,
                    applicable,
                    sim.percepts_at(out["final_w"][b]),
                    Ledger(paid),
                    "gave up" if out["gave_up"][b] else ("horizon" if out["alive"][b] else "goals"),
                )
            )
            budget.steps += int(out["steps"][b])
            budget.sims += 1
        return rollouts
