"""A grounding: a program's rules joined once against one frame of percepts, with the intentions
its skills run, and the layout of the working array ``W`` (batch, width) its steps work over.

During a cycle, and during a mental simulation, which entities exist and their ids and names do
not change, only numbers do, so one grounding serves every step of every candidate plan
(:meth:`Grounding.again` reuses it for another frame of the same entities).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from pug_agent.compiler import ir
from pug_agent.compiler import reference as ref
from pug_agent.compiler.colgroup import GroupRun, gather_spec
from pug_agent.compiler.colinstances import Instances, id_parts, instances
from pug_agent.compiler.colmemory import gathers, memory_blocks
from pug_agent.compiler.colstep import Detail, Step, run_step
from pug_agent.compiler.ground import (
    NUM,
    Layout,
    Member,
    Source,
    Unsupported,
    id_keys,
    join,
    member,
    needs_numbers,
    output_keys,
    percept_source,
)
from pug_agent.compiler.npcode import KernelMember, member_outputs
from pug_agent.compiler.npstep import PreFn, StepFn, step_function
from pug_agent.draws import value_key
from pug_agent.frame import Arr, Frame
from pug_agent.inference import Diagnostic, InstanceKey
from pug_agent.memory import EntityId
from pug_agent.skills import Intention

if TYPE_CHECKING:
    from pug_agent.compiler.columnar import ColumnarBackend


class Grounding:
    """A program's rules joined against one frame, with the intentions its skills run."""

    def __init__(
        self, backend: ColumnarBackend, frame: Frame, intentions: Sequence[Intention], *, steps: bool
    ) -> None:
        program = backend.program
        self.backend = backend
        self.steps = steps
        self.frame = frame
        self.vocab = vocab = frame.vocab
        self.layout = layout = Layout()
        self.intentions = list(intentions)
        self.sources: dict[str, Source] = {
            t: percept_source(tb, layout, vocab) for t, tb in frame.tables.items()
        }
        self.codes: dict[str, int] = {}
        self._key_table: Arr | None = None  # draws: the key of each code (key_table)
        self.diagnostics: list[Diagnostic] = []  # of steps run once, before any element
        self.checks: dict[int, list[GroupRun]] = {}  # a rule's steps before its last element, on their own
        self.kept: dict[int, list[int]] = {}  # a skill's intentions its first steps let through
        self.concepts: list[list[GroupRun]] = []
        self.instances: dict[str, Instances] = {}
        self.inst_blocks: dict[str, tuple[int, int, dict[str, int]]] = {}  # pred -> (veracity, exists, attrs)
        self.heads: dict[str, list[str]] = {}  # pred -> its head attributes, in order
        for level in backend.levels:
            runs = [self._group(g) for g in level]
            self.concepts.append(runs)
            by_pred: dict[str, list[tuple[Member, ir.Output]]] = {}
            for run in runs:
                for mem in run.members:
                    assert mem.rule.head is not None
                    by_pred.setdefault(mem.rule.name, []).append((mem, mem.rule.head))
            for pred, mems in by_pred.items():
                if pred in self.sources:
                    raise Unsupported(f"{pred} is both perceived and inferred")
                inst = instances(pred, mems, vocab, None)
                self.instances[pred] = inst
                self.heads[pred] = [a for a, _ in mems[0][1].attrs]
                self._instance_source(inst)
        # motives: each with its instances; utility instances shared by motives of one head
        self.motives = [self._group(g) for g in backend.motive_groups]
        self.motive_inst: dict[int, Instances] = {}
        for run in self.motives:
            for mem in run.members:
                assert mem.rule.head is not None
                self.motive_inst[mem.rule.index] = instances(
                    mem.rule.name, [(mem, mem.rule.head)], vocab, None
                )
        self.motive_order = sorted(self.motive_inst)
        self._ukeys: tuple[list[InstanceKey], dict[int, Arr]] | None = None
        # skills, one grounding each over its intentions
        self.memory = memory_blocks(self)  # the PID skills' memory, per intention
        self.skills: list[tuple[GroupRun, Arr]] = []  # (group, intention index per match)
        for rule in program.skills.values():
            mine = [(n, it) for n, it in enumerate(self.intentions) if it.skill == rule.name]
            if not mine:
                continue
            pre = [tuple(vocab.code(a) for a in it.args) for _, it in mine]
            run = self._group([rule], prebound=pre, positions=[n for n, _ in mine])
            assert run.join.prebound is not None
            which = np.array(self.kept[id(rule)], dtype=np.int64)[run.join.prebound]
            self._mismatch(run)
            if rule.remembers:
                assert self.memory is not None
                gathers(self.memory, run, which)
            self.skills.append((run, which))
        # control columns: every declared attribute of every perceived entity of its type
        self.control_cols: list[tuple[str, str, Arr]] = []
        for t, attrs in program.controls.items():
            src = self.sources.get(t)
            if src is None:
                continue
            for a in attrs:
                if a not in src.numbers:
                    if steps or a in src.names or a in src.mixed:
                        raise Unsupported(f"control ^{a} missing from entities of {t}")
                    src.numbers[a] = (layout.block(np.zeros(src.n)), np.zeros(src.n, dtype=bool))
                start, present = src.numbers[a]
                if steps and not present.all():
                    raise Unsupported(f"control ^{a} missing from some entities of {t}")
                self.control_cols.append((t, a, start + np.arange(src.n, dtype=np.int64)))
        saved = {}
        for t, a, _ in self.control_cols:  # once written, every controlled entity has them
            src = self.sources[t]
            saved[(t, a)] = src.numbers[a]
            src.numbers[a] = (src.numbers[a][0], np.ones(src.n, dtype=bool))
        self.processes = [self._group(g) for g in backend.process_groups]
        self.change_cols: list[list[list[Arr]]] = []  # per group, member, output attr: W column or -1
        for run in self.processes:
            per_member = []
            for mem in run.members:
                per_output = []
                for o in mem.rule.outputs:
                    src = self.sources.get(o.type)
                    got = output_keys(o.id, mem, vocab)
                    rows = (
                        src.row_of(got[0], got[1])
                        if (src is not None and got is not None)
                        else np.full(mem.n, -1, dtype=np.int64)
                    )
                    for name, _ in o.attrs:
                        if src is not None and name in src.numbers:
                            start, present = src.numbers[name]
                            cols = np.where(rows >= 0, start + rows, -1)
                            if steps and not present[rows[rows >= 0]].all():
                                raise Unsupported(f"a change to ^{name} some entities of {o.type} lack")
                        else:
                            if steps and src is not None and (rows >= 0).any():
                                raise Unsupported(f"a change to ^{name}, which {o.type} lacks or names")
                            cols = np.full(mem.n, -1, dtype=np.int64)
                        per_output.append(cols)
                per_member.append(per_output)
            self.change_cols.append(per_member)
        for (t, a), kept in saved.items():
            self.sources[t].numbers[a] = kept
        self.lacking = self._lacking()
        self.width = layout.width
        self.initial = layout.initial()
        self._prepare()

    def _prepare(self) -> None:
        """What every step needs that depends only on the grounding, made once."""
        # each skill's outputs that land on a perceived entity's attribute: (value index, matches, columns)
        self.skill_outs: list[list[tuple[int, Arr, Arr]]] = []
        ctl_cols = []
        for run, _ in self.skills:
            (mem,) = run.members
            outs = []
            k = 0
            for o in mem.rule.outputs:
                src = self.sources.get(o.type)
                keys = output_keys(o.id, mem, self.vocab)
                rows = src.row_of(keys[0], keys[1]) if (src is not None and keys is not None) else None
                for name, _ in o.attrs:
                    if rows is not None and src is not None and name in src.numbers:
                        start, _ = src.numbers[name]
                        keep = np.flatnonzero(rows >= 0)
                        if len(keep):
                            outs.append((k, keep, start + rows[keep]))
                            ctl_cols.append(start + rows[keep])
                    k += 1
            self.skill_outs.append(outs)
        self.ctl_all = np.concatenate(ctl_cols) if ctl_cols else np.zeros(0, dtype=np.int64)
        self.which_all = (
            np.concatenate([which for _, which in self.skills])
            if self.skills
            else np.zeros(0, dtype=np.int64)
        )
        chg_cols = []
        self.change_outs: list[list[list[tuple[Arr, Arr]]]] = []
        for per_member in self.change_cols:
            mine = []
            for per_output in per_member:
                pairs = []
                for cols in per_output:
                    keep = np.flatnonzero(cols >= 0)
                    pairs.append((keep, cols[keep]))
                    chg_cols.append(cols[keep])
                mine.append(pairs)
            self.change_outs.append(mine)
        self.chg_all = np.concatenate(chg_cols) if chg_cols else np.zeros(0, dtype=np.int64)
        self.ctl_written = (
            np.concatenate([cols for _, _, cols in self.control_cols])
            if self.control_cols
            else np.zeros(0, dtype=np.int64)
        )
        # the control columns with declared limits, and their limits: the sums are kept within them
        limits = self.backend.program.limits
        held = [(cols, *limits[t][a]) for t, a, cols in self.control_cols if a in limits.get(t, {})]
        self.ctl_limited: tuple[Arr, Arr, Arr] | None = (
            (
                np.concatenate([cols for cols, _, _ in held]),
                np.concatenate([np.full(len(cols), lo) for cols, lo, _ in held]),
                np.concatenate([np.full(len(cols), hi) for cols, _, hi in held]),
            )
            if held
            else None
        )
        self._flat: dict[tuple[int, int, int], Arr] = {}
        self.owns_initial = False  # its initial array is shared with later groundings (again)
        # the columns of perceived entities come first: a single cycle's controls and changes
        # land there, and its next percepts are read from there
        ends = [2]  # Layout.ZERO and Layout.ONE
        for t in self.frame.tables:
            src = self.sources[t]
            ends.append(src.veracity + src.n)
            ends.extend(start + src.n for start, _ in src.numbers.values())
        self.percept_width = p = max(ends)
        # beyond them: the instances' blocks, which a single cycle's step writes in full, and constants
        self.tail_consts = np.array([c for c in self.layout.consts if c >= p], dtype=np.int64)
        self._fused: list[tuple[str, StepFn, PreFn]] = []  # the generated step, shared with copies (again)
        self.rollout_motives: object = None  # colrollouts' layout of the motives' instances, when made
        self._rollouts: dict[object, Any] = {}  # pyrollout's generated rollouts, shared with copies too
        # the predicates whose instances a later rule matches, or a skill aims at
        self.read = {src.type for runs in (*self.concepts, self.motives, self.processes) for run in runs
                     for src in run.join.sources if src is not None and src.exists is not None}  # fmt: skip
        self.read |= {src.type for run, _ in self.skills for src in run.join.sources if src is not None}
        self.read |= {r.target.type for run, _ in self.skills for r in run.rules if r.target is not None}

    def steady_columns(self) -> set[int]:
        """The columns of the working array no simulated step writes: the constants and the
        percepts' veracities and numbers that are neither controls nor changed.  What is made of
        them alone is the same at every step (the generated steps compute it once)."""
        fixed = {Layout.ZERO, Layout.ONE}
        for t in self.frame.tables:
            src = self.sources[t]
            fixed.update(range(src.veracity, src.veracity + src.n))
            for start, _ in src.numbers.values():
                fixed.update(range(start, start + src.n))
        return fixed - set(self.ctl_written.tolist()) - set(self.chg_all.tolist())

    def fused(self) -> tuple[str, StepFn, PreFn]:
        """The generated source of a simulated step on this grounding, and its function
        (:mod:`pug_agent.compiler.npstep`), made when first asked for."""
        if not self._fused:
            self._fused.append(step_function(self))
        return self._fused[0]

    def flat(self, b: int, cols: Arr, width: int) -> Arr | None:
        if b == 1:
            return None
        key = (b, id(cols), width)
        got = self._flat.get(key)
        if got is None:
            got = self._flat[key] = (np.arange(b, dtype=np.int64)[:, None] * width + cols[None, :]).ravel()
        return got

    # ------------------------------------------------------------------ pieces

    def key_table(self) -> Arr:
        """The draw key (:func:`pug_agent.draws.value_key`) of each code of the vocabulary, what a
        random draw makes its instance's key of (made again when the vocabulary has grown)."""
        values = self.vocab.values
        got = self._key_table
        if got is None or len(got) < len(values):
            keys = (value_key(v) if isinstance(v, (str, int, float)) else 0 for v in values)
            got = self._key_table = np.fromiter(keys, dtype=np.uint64, count=len(values))
        return got

    def again(self, frame: Frame) -> Grounding | None:
        """This grounding for another frame of the same entities, names and attributes present
        (only its numbers differ), or None when they are not the same."""
        if self.steps:
            initial = self.initial.copy()
        else:  # a single cycle writes every instance block before reading it: left as it comes
            initial = np.empty_like(self.initial)
            p, tail = self.percept_width, self.tail_consts
            initial[:p] = self.initial[:p]
            initial[tail] = self.initial[tail]
        for t, tb in frame.tables.items():
            src = self.sources.get(t)
            mine = self.frame.tables.get(t)
            if src is None or mine is None or tb.ids is not mine.ids or tb.names is not mine.names:
                return None
            for k, nums in tb.numbers.items():
                have = src.numbers.get(k)
                present = nums == nums
                if have is None:
                    if present.any() and k not in src.mixed:
                        return None
                    continue
                start, was = have
                if not np.array_equal(present, was):
                    return None
                initial[start : start + src.n] = np.where(present, nums, 0.0)
            ver = tb.veracity if tb.veracity is not None else None
            if ver is not None:
                initial[src.veracity : src.veracity + src.n] = ver
        copy = dataclasses.replace(self) if dataclasses.is_dataclass(self) else _shallow(self)
        copy.frame = frame
        copy.initial = initial
        copy.owns_initial = True  # a single cycle may work in it
        return copy

    def _lacking(self) -> bool:
        """Can a change land where the working array holds no number for it (an attribute a
        perceived entity lacks or holds a name in)?  Then a single cycle adds it afterwards."""
        controlled = {(t, a) for t, a, _ in self.control_cols}
        for run in self.processes:
            for mem in run.members:
                for o in mem.rule.outputs:
                    src = self.sources.get(o.type)
                    got = id_parts(o.id, mem, self.vocab)
                    if src is None or got is None or o.type not in self.frame.tables:
                        continue
                    keys = id_keys(got) if o.id.compound else got[0]
                    rows = src.row_of(keys, len(got) if o.id.compound else 0)
                    hit = rows[(rows >= 0) & mem.static]
                    if not len(hit):
                        continue
                    for name, _ in o.attrs:
                        if (o.type, name) in controlled:
                            continue
                        have = src.numbers.get(name)
                        if have is None or not have[1][hit].all():
                            return True
        return False

    def _utility_keys(self) -> tuple[list[InstanceKey], dict[int, Arr]]:
        """The instances utilities are for, motives of one head sharing them, and where each
        motive's instances are among them (made when a simulation first needs them)."""
        got = self._ukeys
        if got is None:
            ukeys: list[InstanceKey] = []
            ukey_of: dict[int, Arr] = {}
            uindex: dict[InstanceKey, int] = {}
            for mi in self.motive_order:
                inst = self.motive_inst[mi]
                ks = []
                for ident in inst.ids:
                    key = (inst.pred, ident)
                    if key not in uindex:
                        uindex[key] = len(ukeys)
                        ukeys.append(key)
                    ks.append(uindex[key])
                ukey_of[mi] = np.array(ks, dtype=np.int64)
            got = self._ukeys = (ukeys, ukey_of)
        return got

    @property
    def ukeys(self) -> list[InstanceKey]:
        return self._utility_keys()[0]

    @property
    def ukey_of(self) -> dict[int, Arr]:
        return self._utility_keys()[1]

    def code(self, name: str) -> int:
        c = self.codes.get(name)
        if c is None:
            c = self.codes[name] = self.vocab.find(name)
        return c

    def _instance_source(self, inst: Instances) -> None:
        layout = self.layout
        n = inst.n
        parts = inst.parts if inst.compound else None
        codes = inst.parts[:, 0] if not inst.compound and n else np.zeros(n, dtype=np.int64)
        src = Source(inst.pred, _LazyIds(inst), codes, parts)  # type: ignore[arg-type]  # the lazy ids read as the list they stand for
        src.veracity = layout.block(np.zeros(n))
        src.exists = layout.block(np.zeros(n))
        attrs = {}
        for a in inst.numeric:
            attrs[a] = layout.block(np.zeros(n))
            src.numbers[a] = (attrs[a], np.ones(n, dtype=bool))
        src.names = dict(inst.static)
        inst.source = src
        self.sources[inst.pred] = src
        self.inst_blocks[inst.pred] = (src.veracity, src.exists, attrs)

    def _before(
        self, rule: ir.Rule, pre: list[tuple[int, ...]] | None, positions: list[int]
    ) -> list[tuple[int, ...]] | None:
        """A rule's steps before its first element, on constants and arguments only: run once here
        (per intention for a skill), by the reference; a failure is a diagnostic."""
        values = self.vocab.values
        keep: list[tuple[int, ...]] = []
        kept: list[int] = []
        for n, args in enumerate(pre if pre is not None else [()]):
            env: list[Any] = [None] * len(rule.slots)
            for slot, c in zip(rule.args, args, strict=False):
                env[slot] = values[c]
            try:
                if ref.run_steps(rule.join.before, env):
                    keep.append(args)
                    kept.append(positions[n] if positions else n)
            except ref.MatchError as f:
                self.diagnostics.append(f.diagnostic(rule))
        self.kept[id(rule)] = kept
        if pre is None:
            return None if keep else []
        return keep

    def _group(
        self,
        rules: list[ir.Rule],
        prebound: list[tuple[int, ...]] | None = None,
        positions: list[int] | None = None,
    ) -> GroupRun:
        if prebound is not None:
            self.kept[id(rules[0])] = list(positions or range(len(prebound)))
        if rules[0].join.before:
            (rule,) = rules  # such a rule is alone in its group
            prebound = self._before(rule, prebound, positions or [])
        if not self.steps:
            for r in rules:
                self._checks(r, prebound)
        return self._run(rules, prebound)

    def _checks(self, rule: ir.Rule, prebound: list[tuple[int, ...]] | None) -> None:
        """A single cycle reports a failing step once per partial match, even one no later element
        extends: the steps after element ``k`` are checked on the matches of the elements up to
        ``k`` (the rule cut there, without its values)."""
        matches = rule.join.matches
        for k in range(len(matches) - 1):
            if not rule.join.after[k]:
                continue
            run = self._run([self.backend.cut(rule, k)], prebound)
            self.checks.setdefault(id(rule), []).append(run)

    def _run(self, rules: list[ir.Rule], prebound: list[tuple[int, ...]] | None) -> GroupRun:
        j = join(rules[0], self.sources, self.vocab, prebound)
        members = [member(r, j, self.layout, self.vocab) for r in rules]
        kms = []
        for mem in members:
            needs_numbers(mem.rule, mem.kinds)
            places = dict(mem.places)
            kinds = dict(mem.kinds)
            if mem.rule.mismatch is not None:
                places[mem.rule.mismatch] = ("mismatch",)
                kinds[mem.rule.mismatch] = NUM
            for slot, term in ((mem.rule.integral, "integral"), (mem.rule.rate, "rate")):
                if slot is not None:  # a PID skill's, per intention (colmemory)
                    places[slot] = (term,)
                    kinds[slot] = NUM
            masked = not mem.static.all() or bool(mem.equal) or bool(mem.held)
            kms.append(KernelMember(mem.rule, places, kinds, masked, member_outputs(mem.rule, kinds)))
        backend = self.backend
        run = GroupRun(rules, j, members, lambda: backend.kernel_for(rules, kms), kms)
        for mem in members:
            for slot, place in mem.places.items():
                if mem.kinds[slot] == NUM:
                    run.gathers.setdefault(place, gather_spec(mem.cols[slot]))
                else:
                    run.statics.setdefault(place, mem.codes[slot])
        return run

    def _mismatch(self, run: GroupRun) -> None:
        (mem,) = run.members
        target = mem.rule.target
        assert target is not None
        inst = self.instances.get(target.type)
        got = output_keys(target.id, mem, self.vocab)
        if inst is None or inst.source is None or got is None:
            run.mismatch = ("col", Layout.ZERO)
            return
        rows = inst.source.row_of(got[0], got[1])
        cols = np.where(rows >= 0, inst.source.veracity + rows, Layout.ZERO)
        run.mismatch = gather_spec(cols)

    # ------------------------------------------------------------------ one step

    def step(self, w: Arr, include: Arr, threshold: float, detail: Detail | None = None) -> Step:
        """One cycle for every row of ``w`` (which it writes the instances into, and, in a
        simulation, the controls): inference, utilities, controls, predictions."""
        with np.errstate(over="raise", invalid="raise", divide="raise", under="ignore"):
            return self._step(w, include, threshold, detail)

    def _step(self, w: Arr, include: Arr, threshold: float, detail: Detail | None) -> Step:
        return run_step(self, w, include, threshold, detail)


def _shallow(g: Grounding) -> Grounding:
    new = Grounding.__new__(Grounding)
    new.__dict__.update(g.__dict__)
    return new


class _LazyIds(Sequence[EntityId]):
    """An instance table's ids, made only if read."""

    def __init__(self, inst: Instances) -> None:
        self.inst = inst

    def __len__(self) -> int:
        return self.inst.n

    def __getitem__(self, i: Any) -> Any:
        return self.inst.ids[i]
