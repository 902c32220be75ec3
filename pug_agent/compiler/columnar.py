"""The columnar backend: the IR over arrays, for large scenes and batches of rollouts.

One *grounding* (:mod:`~pug_agent.compiler.ground`) joins every rule once against a frame of
percepts; then each step evaluates every rule over arrays of shape (batch, matches) with one
generated kernel per group of rules sharing a join (:mod:`~pug_agent.compiler.npcode`), over a
working array ``W`` (batch, width) holding every number.  A row of the batch is one candidate
plan: plans differ only in which intentions they include (a (batch, intentions) count).

:meth:`ColumnarBackend.cycle` is one cycle on one frame (a batch of one) and gives what the
scalar backend gives; :meth:`ColumnarBackend.rollouts` simulates several plans for several
steps and keeps what the planners need.  A kernel runs with numpy's floating-point errors
raising; when one does (a failure somewhere, even where the reference would not evaluate),
that group is evaluated again carefully, match by match where it matters, and a single cycle
gets its diagnostics from the reference for exactly the matches that failed.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pug_agent.compiler import ir
from pug_agent.compiler import reference as ref
from pug_agent.compiler.codegen import Namespace
from pug_agent.compiler.ground import (
    NUM,
    STATIC,
    Join,
    Layout,
    Member,
    Source,
    Unsupported,
    decode,
    id_keys,
    join,
    member,
    needs_numbers,
    output_keys,
    percept_source,
)
from pug_agent.compiler.npcode import Careful, Kernel, KernelMember, kernel, member_outputs
from pug_agent.compiler.npstep import StepFn, step_function
from pug_agent.compiler.scalar import _groups, _levels
from pug_agent.frame import Arr, Frame
from pug_agent.inference import BeliefState, Diagnostic, InstanceKey
from pug_agent.memory import AttrValue, Entity, EntityId
from pug_agent.motives import Ledger
from pug_agent.processes import Changes, Prediction
from pug_agent.results import CycleResult
from pug_agent.skills import Controls, Intention, IntentionResult

Gather = tuple[str, Any]


def gather_spec(cols: Arr) -> Gather:
    """How to read columns ``cols`` of W for every match: one column, a slice, or a take."""
    if len(cols) == 0:
        return ("empty", None)
    first = int(cols[0])
    if (cols == first).all():
        return ("col", first)
    if (np.diff(cols) == 1).all():
        return ("slice", (first, first + len(cols)))
    return ("take", cols)


def read(w: Arr, g: Gather) -> Arr:
    kind, x = g
    if kind == "col":
        return w[:, x : x + 1]
    if kind == "slice":
        return w[:, x[0] : x[1]]
    if kind == "take":
        return w[:, x]
    return w[:, :0]


def full(x: Any, b: int, n: int) -> Arr:
    """``x`` (an array or a number or truth value) as a (b, n) array (itself when it is one)."""
    if x.__class__ is np.ndarray:
        if x.shape == (b, n):
            return x  # an array, as just checked
        out = np.empty((b, n), dtype=x.dtype)
    else:
        out = np.empty((b, n), dtype=bool if isinstance(x, (bool, np.bool_)) else float)
    out[...] = x  # much faster than np.broadcast_to for the small arrays of a simulation
    return out


def scatter(b: int, width: int, cols: Arr, values: Arr, flat: Arr | None = None) -> Arr:
    """(b, width) sums of ``values`` (b, n) into columns ``cols`` (n,), in match order (``flat``:
    the indices into the flattened result, when already made for this ``b``)."""
    if b == 1:
        return np.bincount(cols, weights=values[0], minlength=width)[None, :]
    if flat is None:
        flat = (np.arange(b, dtype=np.int64)[:, None] * width + cols[None, :]).ravel()
    return np.bincount(flat, weights=values.ravel(), minlength=b * width).reshape(b, width)


# --------------------------------------------------------------------------- one group on a grounding


@dataclass
class GroupRun:
    """Rules of one shape on a grounding: their join, conditions, kernel and its inputs."""

    rules: list[ir.Rule]
    join: Join
    members: list[Member]
    kernel: Kernel
    kmembers: list[KernelMember]
    gathers: dict[tuple[object, ...], Gather] = field(default_factory=dict)  # numeric places
    statics: dict[tuple[object, ...], Arr] = field(default_factory=dict)  # places of names and ids
    mismatch: Gather | None = None  # skills: their target's veracity per match
    _statics: list[Any] | None = None

    @property
    def n(self) -> int:
        return self.join.n

    def masks(self, w: Arr, threshold: float) -> list[Any]:
        out: list[Any] = []
        statics = self._statics
        if statics is None:
            statics = self._statics = [m.static if not m.static.all() else True for m in self.members]
        for m, mask in zip(self.members, statics, strict=True):
            if not m.equal and not m.held:
                out.append(mask)
                continue
            for a, b in m.equal:
                mask = np.logical_and(mask, w[:, a] == w[:, b])
            for e, v in m.held:
                mask = np.logical_and(mask, np.logical_and(w[:, e] > 0.5, w[:, v] >= threshold))
            out.append(mask)
        return out

    def inputs(self, w: Arr, masks: list[Any], codes: Mapping[str, int]) -> list[Any]:
        out: list[Any] = []
        for key in self.kernel.inputs:
            kind = key[0]
            if kind == "in":
                place: Any = key[1]
                if place == ("mismatch",):
                    assert self.mismatch is not None
                    out.append(1.0 - read(w, self.mismatch))
                elif place in self.gathers:
                    out.append(read(w, self.gathers[place]))
                else:
                    out.append(self.statics[place])
            elif kind == "mask":
                out.append(masks[key[1]])  # type: ignore[call-overload]  # an int: the member's place
            else:
                out.append(codes[key[1]])  # type: ignore[index]  # a name
        return out

    def run(self, w: Arr, threshold: float, codes: dict[str, int]) -> list[tuple[list[Arr], Arr, Arr | None]]:
        """Per member: its values (b, n) each, the matches that hold (b, n), and where a match
        failed (b, n) (None: none did)."""
        b, n = w.shape[0], self.n
        masks = self.masks(w, threshold)
        try:  # floating-point errors raise here: see Grounding.step
            outs = self.kernel.fn(*self.inputs(w, masks, codes))
        except (FloatingPointError, ArithmeticError, ValueError):  # numbers of Python's own raise too
            return self.careful(w, masks, codes)
        result: list[tuple[list[Arr], Arr, Arr | None]] = []
        for values, mask in outs:
            result.append(([full(v, b, n) for v in values], full(mask, b, n), None))
        return result

    def careful(
        self, w: Arr, masks: list[Any], codes: dict[str, int]
    ) -> list[tuple[list[Arr], Arr, Arr | None]]:
        """The members evaluated step by step, each failure where the reference would fail."""
        b, n = w.shape[0], self.n
        out = []
        for mem, km, mask in zip(self.members, self.kmembers, masks, strict=True):
            env: dict[int, Any] = {}
            for slot, place in km.places.items():
                if place == ("mismatch",):
                    assert self.mismatch is not None
                    env[slot] = 1.0 - read(w, self.mismatch)
                elif place in self.gathers:
                    env[slot] = read(w, self.gathers[place])
                else:
                    env[slot] = self.statics[place]
            ev = Careful(env, km.kinds, lambda name: codes[name])
            reach = full(mask, b, n).copy()
            bad = np.zeros((b, n), dtype=bool)
            for s in (st for part in (mem.rule.join.before, *mem.rule.join.after) for st in part):
                value, failed = ev(s.expr, reach)
                bad |= full(failed, b, n)
                reach &= ~full(failed, b, n)
                if isinstance(s, ir.Bind):
                    env[s.slot] = value
                else:
                    reach &= full(value, b, n).astype(bool)
            values = []
            for what, e in km.outputs:
                value, failed = ev(e, reach)
                bad |= full(failed, b, n)
                reach &= ~full(failed, b, n)
                v = full(value, b, n)
                if what == "value" and mem.rule.kind is ir.Kind.CONCEPT:
                    with np.errstate(all="ignore"):
                        v = np.minimum(np.maximum(v, 0.0), 1.0)
                values.append(v)
            values = [np.where(reach, v, 0.0) for v in values]
            out.append((values, reach, bad if bad.any() else None))
        return out


# --------------------------------------------------------------------------- instances


@dataclass
class Instances:
    """The possible instances of one predicate (or one motive's head), and the matches giving them."""

    pred: str
    parts: Arr  # (n_inst, parts) codes of each instance's id
    compound: bool  # its ids are lists of names
    vocab: Any
    of_match: list[Arr]  # per contributing member: instance of each match
    unique: bool  # at most one match per instance
    numeric: list[str]  # numeric attributes, in head order
    static: dict[str, Arr]  # name attributes: code per instance
    pad: Arr | None = None  # (n_inst, k) positions into the concatenated matches; -1 padded
    source: Source | None = None  # for elements that match these (concepts only)
    identity: bool = False  # one member, whose matches are the instances, in order
    ordered: Arr | None = None  # one member, some of whose matches (these) are the instances, in order
    _ids: list[EntityId] | None = None

    @property
    def n(self) -> int:
        return len(self.parts)

    @property
    def ids(self) -> list[EntityId]:
        """The instances' ids, made when first read."""
        got = self._ids
        if got is None:
            values = self.vocab.values
            cols = [[values[c] for c in col.tolist()] for col in self.parts.T]
            got = [tuple(p) for p in zip(*cols, strict=True)] if self.compound else (cols[0] if cols else [])
            self._ids = got
        return got


def id_parts(spec: ir.IdSpec, mem: Member, vocab: Any) -> list[Arr] | None:
    """The codes of each part of the id an output or head names, per match (None: a number in it)."""
    parts = []
    for t in spec.terms:
        if isinstance(t, ir.Const):
            parts.append(np.full(mem.n, vocab.code(t.value), dtype=np.int64))
        elif mem.kinds.get(t.slot) == STATIC:
            parts.append(mem.codes[t.slot])
        else:
            return None
    return parts


def instances(
    pred: str, members: list[tuple[Member, ir.Output]], vocab: Any, compound: bool | None
) -> Instances:
    keys_all, parts_all, widths = [], [], set()
    for mem, out in members:
        parts = id_parts(out.id, mem, vocab)
        if parts is None:
            raise Unsupported(f"{pred}: an id made of numbers")
        keys_all.append(id_keys(parts) if out.id.compound else parts[0])
        parts_all.append(parts)
        widths.add(len(parts) if out.id.compound else 0)
    if len(widths) > 1:
        raise Unsupported(f"{pred}: ids of different shapes")
    names = {tuple(a for a, _ in out.attrs) for _, out in members}
    if len(names) > 1:
        raise Unsupported(f"{pred}: rules with different head attributes")
    keys = np.concatenate(keys_all) if keys_all else np.zeros(0, dtype=np.int64)
    valid = np.concatenate([mem.static for mem, _ in members]) if members else np.zeros(0, dtype=bool)
    at = np.flatnonzero(valid)  # only matches whose ids and names fit give instances
    uniq, first, inverse = np.unique(keys[at], return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")  # instances in order of their first match
    rank = np.empty(len(order), dtype=np.int64)
    rank[order] = np.arange(len(order))
    inst = np.full(len(keys), -1, dtype=np.int64)
    inst[at] = rank[inverse.ravel()] if len(at) else inst[at]
    n_inst = len(uniq)
    # each instance's id: the parts' codes at its first match
    width = max(widths, default=0)
    every = (
        np.concatenate([np.stack(p, axis=1) for p in parts_all])
        if parts_all
        else np.zeros((0, 1), dtype=np.int64)
    )
    firsts = at[first[order]] if len(at) else np.zeros(0, dtype=np.int64)
    inst_parts = every[firsts] if len(firsts) else np.zeros((0, max(width, 1)), dtype=np.int64)
    offset = 0
    of_match = []
    for k in keys_all:
        of_match.append(inst[offset : offset + len(k)])
        offset += len(k)
    inst_valid = inst[inst >= 0]
    counts = (
        np.bincount(inst_valid, minlength=n_inst) if len(inst_valid) else np.zeros(n_inst, dtype=np.int64)
    )
    unique = bool((counts <= 1).all())
    head: ir.Output | None = members[0][1] if members else None
    numeric: list[str] = []
    static: dict[str, Arr] = {}
    if head is not None:
        for name, e in head.attrs:
            mem0 = members[0][0]
            if (isinstance(e, ir.Var) and mem0.kinds.get(e.slot) == STATIC) or e.type is ir.Type.NAME:
                if not unique:
                    raise Unsupported(f"{pred}: a name attribute of an instance several matches give")
                codes = np.full(n_inst, -1, dtype=np.int64)
                for (mem, h), mine in zip(members, of_match, strict=True):
                    ee = dict(h.attrs)[name]
                    fits = mine >= 0
                    if isinstance(ee, ir.Var) and mem.kinds.get(ee.slot) == STATIC:
                        codes[mine[fits]] = mem.codes[ee.slot][fits]
                    elif isinstance(ee, ir.Const) and isinstance(ee.value, str):
                        codes[mine[fits]] = vocab.code(ee.value)
                    else:
                        raise Unsupported(f"{pred}: ^{name} a name in one rule, a number in another")
                static[name] = codes
            else:
                numeric.append(name)
    made = Instances(pred, inst_parts, width > 0, vocab, of_match, unique, numeric, static)
    made.identity = len(of_match) == 1 and np.array_equal(of_match[0], np.arange(n_inst))
    if len(of_match) == 1 and unique:
        given = np.flatnonzero(of_match[0] >= 0)
        if np.array_equal(of_match[0][given], np.arange(n_inst)):
            made.ordered = given
    if not unique and len(inst_valid):
        kmax = int(counts.max())
        pad = np.full((n_inst, kmax), -1, dtype=np.int64)
        fill = np.zeros(n_inst, dtype=np.int64)
        for pos, i in enumerate(inst.tolist()):
            if i >= 0:
                pad[i, fill[i]] = pos
                fill[i] += 1
        made.pad = pad
    return made


def best(
    inst: Instances,
    values: list[Arr],
    valid: list[Arr],
    attrs: list[list[Arr]],
    ranks: dict[str, Arr],
    b: int,
) -> tuple[Arr, Arr, list[Arr], Arr | None]:
    """Each instance's best match: (best value, exists, numeric attributes, winning position or
    None when every instance has at most one match).  Ties go to the smaller attributes."""
    n_inst = inst.n
    if inst.identity and len(values) == 1:  # one match per instance, in order: nothing to move
        ok = valid[0]
        return (
            np.where(ok, values[0], 0.0),
            ok,
            [np.where(ok, a, 0.0) for a in attrs[0]],
            None,
        )
    if inst.ordered is not None and len(values) == 1:  # one match per instance, in order among some
        sel = inst.ordered
        ok = valid[0][:, sel]
        return (
            np.where(ok, values[0][:, sel], 0.0),
            ok,
            [np.where(ok, a[:, sel], 0.0) for a in attrs[0]],
            None,
        )
    v = np.concatenate(values, axis=1) if len(values) > 1 else values[0]
    ok = np.concatenate(valid, axis=1) if len(valid) > 1 else valid[0]
    cols = [
        np.concatenate([a[j] for a in attrs], axis=1) if len(attrs) > 1 else attrs[0][j]
        for j in range(len(inst.numeric))
    ]
    where = np.concatenate(inst.of_match) if len(inst.of_match) > 1 else inst.of_match[0]
    if inst.unique:
        top = np.zeros((b, n_inst))
        exists = np.zeros((b, n_inst), dtype=bool)
        if not (where >= 0).all():
            sel = np.flatnonzero(where >= 0)
            where, v, ok, cols = where[sel], v[:, sel], ok[:, sel], [c[:, sel] for c in cols]
        top[:, where] = np.where(ok, v, 0.0)
        exists[:, where] = ok
        out_attrs = []
        for c in cols:
            a = np.zeros((b, n_inst))
            a[:, where] = np.where(ok, c, 0.0)
            out_attrs.append(a)
        return top, exists, out_attrs, None
    assert inst.pad is not None
    pad = inst.pad
    score = np.concatenate([np.where(ok, v, -np.inf), np.full((b, 1), -np.inf)], axis=1)
    cand = score[:, pad]  # (b, n_inst, k); the pad picks the sentinel
    top = cand.max(axis=2)
    win = cand == top[:, :, None]
    names = sorted(inst.numeric)
    for name in names:  # ties: the smaller attributes, attribute by attribute
        c = cols[inst.numeric.index(name)]
        cc = np.concatenate([c, np.zeros((b, 1))], axis=1)[:, pad]
        lowest = np.where(win, cc, np.inf).min(axis=2)
        win &= cc == lowest[:, :, None]
    choice = np.take_along_axis(np.broadcast_to(pad, cand.shape), win.argmax(axis=2)[:, :, None], axis=2)[
        :, :, 0
    ]
    exists = np.isfinite(top)
    out_attrs = []
    for c in cols:
        cc = np.concatenate([c, np.zeros((b, 1))], axis=1)
        out_attrs.append(np.where(exists, np.take_along_axis(cc, np.maximum(choice, 0), axis=1), 0.0))
    return np.where(exists, top, 0.0), exists, out_attrs, np.where(exists, choice, -1)


# --------------------------------------------------------------------------- the grounding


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
        self._fused: list[tuple[str, StepFn]] = []  # the generated step, shared with copies (again)
        # the predicates whose instances a later rule matches, or a skill aims at
        self.read = {src.type for runs in (*self.concepts, self.motives, self.processes) for run in runs
                     for src in run.join.sources if src is not None and src.exists is not None}  # fmt: skip
        self.read |= {src.type for run, _ in self.skills for src in run.join.sources if src is not None}
        self.read |= {r.target.type for run, _ in self.skills for r in run.rules if r.target is not None}

    def fused(self) -> tuple[str, StepFn]:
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
            cut = dataclasses.replace(
                rule,
                join=ir.Join(rule.join.before, matches[: k + 1], rule.join.after[: k + 1]),
                head=None,
                value=None,
                outputs=(),
                target=None,
                mismatch=None,
            )
            run = self._run([cut], prebound)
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
            masked = not mem.static.all() or bool(mem.equal) or bool(mem.held)
            kms.append(KernelMember(mem.rule, places, kinds, masked, member_outputs(mem.rule, kinds)))
        kern = self.backend.kernel_for(rules, kms)
        run = GroupRun(rules, j, members, kern, kms)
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
        b = w.shape[0]
        codes = _CodeView(self)
        for level, runs in zip(self.backend.levels, self.concepts, strict=True):
            del level
            per_pred: dict[str, tuple[list[Arr], list[Arr], list[list[Arr]]]] = {}
            for run in runs:
                outs = run.run(w, threshold, codes)  # type: ignore[arg-type]  # the codes table is read-only here
                for mem, (values, ok, bad) in zip(run.members, outs, strict=True):
                    vs, oks, attrs = per_pred.setdefault(mem.rule.name, ([], [], []))
                    vs.append(values[0])
                    oks.append(ok)
                    attrs.append(values[1:])
                    if detail is not None:
                        detail.failure(self, run, mem, bad, w, threshold, codes)
            for pred, (vs, oks, attrs) in per_pred.items():
                if detail is None and pred not in self.read:
                    continue  # nothing reads its instances during a simulation
                inst = self.instances[pred]
                top, exists, out_attrs, choice = best(inst, vs, oks, attrs, {}, b)
                vcol, ecol, acols = self.inst_blocks[pred]
                n = inst.n
                w[:, vcol : vcol + n] = top
                w[:, ecol : ecol + n] = exists
                for name, a in zip(inst.numeric, out_attrs, strict=True):
                    w[:, acols[name] : acols[name] + n] = a
                if detail is not None:
                    detail.instances[pred] = (top, exists, out_attrs, choice)
        motives: dict[int, tuple[Arr, Arr, list[Arr], Arr | None]] = {}
        for run in self.motives:
            outs = run.run(w, threshold, codes)  # type: ignore[arg-type]  # the codes table is read-only here
            for mem, (values, ok, bad) in zip(run.members, outs, strict=True):
                inst = self.motive_inst[mem.rule.index]
                motives[mem.rule.index] = best(inst, [values[0]], [ok], [values[1:]], {}, b)
                if detail is not None:
                    detail.failure(self, run, mem, bad, w, threshold, codes)
        # controls of the included intentions, written onto their entities
        n_int = include.shape[1]
        oks = []
        ctl_parts = []
        for (run, which), lands in zip(self.skills, self.skill_outs, strict=True):
            ((values, ok, bad),) = run.run(w, threshold, codes)  # type: ignore[arg-type]  # the codes table is read-only here
            weight = include[:, which]
            ok = np.logical_and(ok, weight > 0)
            oks.append(ok)
            if detail is not None:
                (mem,) = run.members
                detail.failure(self, run, mem, bad, w, threshold, codes)
                detail.skills.append((run, which, values, ok, full(1.0 - read(w, run.mismatch), b, run.n)))  # type: ignore[arg-type]  # the row of the detail is built from the same run
            for k, keep, _ in lands:
                if len(keep) == run.n:
                    ctl_parts.append(np.where(ok, values[k] * weight, 0.0))
                else:
                    ctl_parts.append(np.where(ok[:, keep], values[k][:, keep] * weight[:, keep], 0.0))
        if oks:
            got = np.concatenate(oks, axis=1) if len(oks) > 1 else oks[0]
            applicable = (
                scatter(b, n_int, self.which_all, got.astype(float), self.flat(b, self.which_all, n_int)) > 0
            )
        else:
            applicable = np.zeros((b, n_int), dtype=bool)
        # a single cycle needs sums, and next numbers, of the perceived entities' columns only
        width = self.width if detail is None else self.percept_width
        if ctl_parts:
            vals = np.concatenate(ctl_parts, axis=1) if len(ctl_parts) > 1 else ctl_parts[0]
            totals = scatter(b, width, self.ctl_all, vals, self.flat(b, self.ctl_all, width))
        else:
            totals = np.zeros((b, width))
        if self.ctl_limited is not None:  # ref.limit_controls over arrays
            cols, lo, hi = self.ctl_limited
            totals[:, cols] = np.minimum(np.maximum(totals[:, cols], lo), hi)
        wc = w
        before = None
        if len(self.ctl_written):
            if detail is not None:  # a single cycle reports the entities as they were, too
                before = (self.ctl_written, w[0, self.ctl_written].copy())
            wc[:, self.ctl_written] = totals[:, self.ctl_written]
        # predictions
        chg_parts = []
        for run, per_member in zip(self.processes, self.change_outs, strict=True):
            outs_ = run.run(wc, threshold, codes)  # type: ignore[arg-type]  # the codes table is read-only here
            for mem, (values, ok, bad), per_output in zip(run.members, outs_, per_member, strict=True):
                if detail is not None:
                    detail.failure(self, run, mem, bad, wc, threshold, codes)
                    detail.processes.append((run, mem, values, ok))
                for v, (keep, _) in zip(values, per_output, strict=True):
                    if len(keep) == run.n:  # every match lands: no need to pick
                        chg_parts.append(np.where(ok, v, 0.0))
                    elif len(keep):
                        chg_parts.append(np.where(ok[:, keep], v[:, keep], 0.0))
        if chg_parts:
            vals = np.concatenate(chg_parts, axis=1) if len(chg_parts) > 1 else chg_parts[0]
            delta = scatter(b, width, self.chg_all, vals, self.flat(b, self.chg_all, width))
        else:
            delta = np.zeros((b, width))
        base = wc if width == self.width else wc[:, :width]
        try:
            with np.errstate(over="raise", invalid="raise"):
                nxt = base + delta
        except FloatingPointError:
            with np.errstate(all="ignore"):
                nxt = base + delta
            nxt = np.where(np.isfinite(nxt), nxt, base)  # a sum that overflows leaves the value as it was
            if detail is not None:
                detail.overflow = True
        return Step(w, wc, nxt, motives, applicable, totals, before)


@dataclass
class Step:
    w: Arr  # after inference
    wc: Arr  # with the controls written on
    next: Arr  # with the changes added
    motives: dict[
        int, tuple[Arr, Arr, list[Arr], Arr | None]
    ]  # motive index -> (best u, exists, attrs, choice)
    applicable: Arr  # (b, intentions)
    controls: Arr  # (b, width) control totals (a single cycle: up to the perceived entities' columns)
    before: tuple[Arr, Arr] | None = None  # a single cycle: the control columns and their values in w

    def entities_before(self) -> Arr:
        """Row 0 of the working array as the entities were perceived (controls not yet written)."""
        if self.before is None:
            return self.w[0]
        row = self.w[0].copy()
        row[self.before[0]] = self.before[1]
        return row


@dataclass
class Detail:
    """What a single cycle reports beyond what a rollout needs."""

    instances: dict[str, tuple[Arr, Arr, list[Arr], Arr | None]] = field(default_factory=dict)
    skills: list[tuple[GroupRun, Arr, list[Arr], Arr, Arr]] = field(default_factory=list)
    processes: list[tuple[GroupRun, Member, list[Arr], Arr]] = field(default_factory=list)
    failed: list[tuple[GroupRun, Member, Arr, ir.Rule, GroupRun]] = field(default_factory=list)
    overflow: bool = False

    def failure(
        self, g: Grounding, run: GroupRun, mem: Member, bad: Arr | None, w: Arr, threshold: float, codes: Any
    ) -> None:
        """Note the matches of ``mem`` that failed, and those of its checks (see ``_checks``)."""
        if bad is not None:
            self.failed.append((run, mem, bad, mem.rule, run))
        for check in g.checks.get(id(mem.rule), ()):
            ((_, _, cbad),) = check.run(w, threshold, codes)
            if cbad is not None:
                self.failed.append((check, check.members[0], cbad, mem.rule, run))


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


class _CodeView(Mapping[str, int]):
    """Name constants' codes in a grounding's vocabulary, looked up as kernels ask."""

    def __init__(self, g: Grounding) -> None:
        self.g = g

    def __getitem__(self, name: str) -> int:
        return self.g.code(name)

    def __iter__(self) -> Iterator[str]:
        return iter(self.g.codes)

    def __len__(self) -> int:
        return len(self.g.codes)


# --------------------------------------------------------------------------- the backend


class ColumnarBackend:
    """A program run over arrays."""

    def __init__(self, program: ir.Program) -> None:
        self.program = program
        self.unsupported = ""
        if any(s.recursive for s in program.strata):
            self.unsupported = "recursive concepts"
        self.levels = [_groups([r for s in level for r in s.rules]) for level in _levels(program)]
        self.motive_groups = _groups(list(program.motives))
        self.process_groups = _groups(list(program.processes))
        self.ns = Namespace()
        self._kernels: dict[object, Kernel] = {}
        self._groundings: dict[object, Grounding] = {}

    def kernel_for(self, rules: list[ir.Rule], members: list[KernelMember]) -> Kernel:
        key = tuple(
            (id(m.rule), tuple(sorted(m.kinds.items())), m.masked, tuple(w for w, _ in m.outputs))
            for m in members
        )
        got = self._kernels.get(key)
        if got is None:
            got = self._kernels[key] = kernel(self.ns, members, f"col{len(self._kernels)}")
        return got

    def ground(
        self, percepts: Sequence[Entity], intentions: Sequence[Intention], *, steps: bool
    ) -> Grounding:
        """The grounding of a frame (kept: a frame of the same entities, names and attributes,
        such as the next percepts of a cycle, reuses it with its own numbers)."""
        if self.unsupported:
            raise Unsupported(self.unsupported)
        frame = Frame.of(percepts)
        key = (
            tuple((t, id(tb.ids), id(tb.names), tuple(tb.numbers)) for t, tb in frame.tables.items()),
            id(frame.vocab),
            tuple(intentions),
            steps,
        )
        got = self._groundings.get(key)
        if got is not None:
            again = got.again(frame)
            if again is not None:
                return again
        g = Grounding(self, frame, intentions, steps=steps)
        if len(self._groundings) >= 8:
            self._groundings.clear()
        self._groundings[key] = g
        return g

    # ------------------------------------------------------------------ one cycle

    def cycle(
        self,
        percepts: Sequence[Entity],
        intentions: Sequence[Intention] = (),
        ledger: Ledger | None = None,
        threshold: float = 0.5,
        *,
        record: bool = True,
    ) -> CycleResult:
        ref.check_intentions(self.program, intentions)
        ledger = ledger or Ledger()
        g = self.ground(percepts, intentions, steps=False)
        include = np.ones((1, len(g.intentions)))
        detail = Detail()
        w = g.initial[None, :] if g.owns_initial else g.initial[None, :].copy()
        st = g.step(w, include, threshold, detail)
        return _Report(g, st, detail, ledger, threshold, record).result()

    # ------------------------------------------------------------------ rollouts

    def rollouts(
        self,
        g: Grounding,
        include: Arr,
        horizon: int,
        ledger: Ledger,
        until: Collection[InstanceKey] | None,
        threshold: float,
        dt: float = 1.0,
        give_up: Sequence[tuple[InstanceKey, float] | None] | None = None,
        stop_on_goals: bool = True,
    ) -> dict[str, Any]:
        """Simulate ``include.shape[0]`` plans (which intentions, how many times) together."""
        b = include.shape[0]
        nk = len(g.ukeys)
        uindex = {k: i for i, k in enumerate(g.ukeys)}
        paid = {
            mi: np.broadcast_to(
                np.array(
                    [(mi, (g.motive_inst[mi].pred, i)) in ledger.paid for i in g.motive_inst[mi].ids],
                    dtype=bool,
                ),
                (b, len(g.motive_inst[mi].ids)),
            ).copy()
            for mi in g.motive_order
        }
        achievement = {r.index: r.achievement for r in self.program.motives}
        focus = (
            None
            if until is None
            else np.array([uindex.get(k, -1) for k in until if k in uindex], dtype=np.int64)
        )
        cut_k = np.full(b, -1, dtype=np.int64)
        cut_floor = np.zeros(b)
        if give_up is not None:
            for i, cut in enumerate(give_up):
                if cut is not None and cut[0] in uindex:
                    cut_k[i], cut_floor[i] = uindex[cut[0]], cut[1]
        cutting = bool((cut_k >= 0).any())
        w = np.broadcast_to(g.initial, (b, g.width)).copy()
        total = np.zeros(b)
        steps = np.zeros(b, dtype=np.int64)
        neg_first = np.full((b, nk), -1, dtype=np.int64)
        neg_total = np.zeros((b, nk))
        applicable = np.zeros((b, include.shape[1]), dtype=bool)
        pending_end = np.zeros((b, nk), dtype=bool)
        alive = np.ones(b, dtype=bool)
        gave_up = np.zeros(b, dtype=bool)
        final_w = w.copy()
        final_paid = {mi: p.copy() for mi, p in paid.items()}
        step = g.fused()[1]
        plan = [(mi, g.ukey_of[mi], achievement[mi]) for mi in g.motive_order]
        everyone = True
        ran = 0
        pending = pending_end
        with np.errstate(over="raise", invalid="raise", divide="raise", under="ignore"):
            for t in range(horizon):
                st = step(w, include, threshold, b)
                util = np.zeros((b, nk))
                pending = np.zeros((b, nk), dtype=bool)
                new_paid = {}
                for mi, uk, achieving in plan:
                    u, exists, _, _ = st.motives[mi]
                    if not len(uk):
                        new_paid[mi] = paid[mi]
                        continue
                    if achieving:
                        before = paid[mi]
                        pays = exists & (u != 0.0) & ~before
                        pending[:, uk] |= exists & (u == 0.0) & ~before
                        util[:, uk] += np.where(pays, u, 0.0)
                        new_paid[mi] = before | pays
                    else:
                        util[:, uk] += np.where(exists, u * dt if dt != 1.0 else u, 0.0)
                        new_paid[mi] = paid[mi]
                nxt = st.next if dt == 1.0 else st.wc + (st.next - st.wc) * dt
                if everyone:  # no row has stopped yet
                    applicable |= st.applicable
                    total += util.sum(axis=1)
                    neg = util < 0.0
                else:
                    applicable |= st.applicable & alive[:, None]
                    total = np.where(alive, total + util.sum(axis=1), total)
                    neg = (util < 0.0) & alive[:, None]
                if neg.any():
                    neg_total += np.where(neg, util, 0.0)
                    neg_first = np.where(neg & (neg_first < 0), t, neg_first)
                paid = new_paid
                stop: Arr | None = None
                if stop_on_goals:
                    left = pending if focus is None else pending[:, focus]
                    stop = np.logical_not(left.any(axis=1))
                if cutting:
                    floor = neg_total[np.arange(b), np.maximum(cut_k, 0)]
                    quit_ = (cut_k >= 0) & (floor <= cut_floor)
                    if not everyone:
                        quit_ &= alive
                    gave_up |= quit_
                    stop = quit_ if stop is None else stop | quit_
                w = nxt
                ran = t + 1
                if stop is not None:
                    if not everyone:
                        stop &= alive
                    if stop.any():  # these rows end here, with this step's outcome
                        rows = np.flatnonzero(stop)
                        final_w[rows] = nxt[rows]
                        steps[rows] = ran
                        pending_end[rows] = pending[rows]
                        for mi in paid:
                            final_paid[mi][rows] = paid[mi][rows]
                        alive = alive & ~stop
                        everyone = False
                        if not alive.any():
                            break
        if ran and alive.any():  # the rows that ran to the horizon
            rows = np.flatnonzero(alive)
            final_w[rows] = w[rows]
            steps[rows] = ran
            pending_end[rows] = pending[rows]
            for mi in paid:
                final_paid[mi][rows] = paid[mi][rows]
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

    def percepts_at(self, g: Grounding, row: Arr) -> Frame:
        """The percepts with the numbers of one row of the working array (controls written on)."""
        numbers = {}
        controlled = {(t, a) for t, a, _ in g.control_cols}
        for t, src in g.sources.items():
            if t not in g.frame.tables:
                continue
            table = g.frame.tables[t]
            for a, (start, present) in src.numbers.items():
                if (t, a) in controlled:
                    present = np.ones(src.n, dtype=bool)
                values = row[start : start + src.n]
                if a in table.numbers:
                    numbers[(t, a)] = np.where(present, values, table.numbers[a])
                elif present.any():
                    numbers[(t, a)] = np.where(present, values, np.nan)
        return g.frame.with_numbers(numbers)


# --------------------------------------------------------------------------- what a single cycle reports


class _Report:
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
        stores = {p: _InstanceStore(g, p, detail.instances[p]) for p in g.instances}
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
        bests = [_MotiveStore(g, r.index, st.motives.get(r.index)) for r in program.motives]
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
            predictions, changes_made = [], _Lazy(lambda: self._changes()[1])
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


class _Lazy(Mapping[Any, Any]):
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


def _ident_index(inst: Instances) -> dict[EntityId, int]:
    got = getattr(inst, "_index", None)
    if got is None:
        got = {ident: i for i, ident in enumerate(inst.ids)}
        inst._index = got  # type: ignore[attr-defined]  # a cache kept on the instances, not a declared field
    return got


class _InstanceStore(Mapping[EntityId, tuple[float, dict[str, AttrValue]]]):
    """One predicate's instances of a single cycle, as the scalar backend's stores, made when read."""

    def __init__(self, g: Grounding, pred: str, data: tuple[Arr, Arr, list[Arr], Arr | None]) -> None:
        self.g, self.pred = g, pred
        self.inst = g.instances[pred]
        top, exists, attrs, _ = data
        self.top, self.exists, self.attrs = top[0], exists[0], [a[0] for a in attrs]
        self._dict: dict[EntityId, tuple[float, dict[str, AttrValue]]] | None = None

    def _all(self) -> dict[EntityId, tuple[float, dict[str, AttrValue]]]:
        got = self._dict
        if got is None:
            inst, values = self.inst, self.g.vocab.values
            at = np.flatnonzero(self.exists)
            top = self.top[at].tolist()
            cols = [a[at].tolist() for a in self.attrs]
            names = {k: c[at].tolist() for k, c in inst.static.items()}
            got = {}
            head = self.g.heads[self.pred]
            for n, i in enumerate(at.tolist()):
                attrs: dict[str, AttrValue] = {}
                for name in head:
                    if name in inst.static:
                        attrs[name] = values[names[name][n]]
                    else:
                        attrs[name] = cols[inst.numeric.index(name)][n]
                got[inst.ids[i]] = (top[n], attrs)
            self._dict = got
        return got

    def get(self, key: EntityId, default: Any = None) -> Any:
        i = _ident_index(self.inst).get(key)
        if i is None or not self.exists[i]:
            return default
        return self._all()[key]

    def __getitem__(self, key: EntityId) -> tuple[float, dict[str, AttrValue]]:
        got = self.get(key)
        if got is None:
            raise KeyError(key)
        return got

    def __iter__(self) -> Iterator[EntityId]:
        return iter(self._all())

    def __len__(self) -> int:
        return int(self.exists.sum())


class _MotiveStore(_InstanceStore):
    """One motive's best match per instance (utility, head attributes), made when read."""

    def __init__(self, g: Grounding, index: int, data: tuple[Arr, Arr, list[Arr], Arr | None] | None) -> None:
        self.g = g
        self.pred = g.backend.program.motives[index].name
        self.index = index
        self.inst = (
            g.motive_inst[index]
            if index in g.motive_inst
            else Instances(self.pred, np.zeros((0, 1), dtype=np.int64), False, g.vocab, [], True, [], {})
        )
        if data is None:
            z = np.zeros(0)
            self.top, self.exists, self.attrs = z, z.astype(bool), []
        else:
            top, exists, attrs, _ = data
            self.top, self.exists, self.attrs = top[0], exists[0], [a[0] for a in attrs]
        self._dict = None

    def _all(self) -> dict[EntityId, tuple[float, dict[str, AttrValue]]]:
        got = self._dict
        if got is None:
            rule = self.g.backend.program.motives[self.index]
            assert rule.head is not None
            inst, values = self.inst, self.g.vocab.values
            at = np.flatnonzero(self.exists)
            top = self.top[at].tolist()
            cols = [a[at].tolist() for a in self.attrs]
            got = {}
            for n, i in enumerate(at.tolist()):
                attrs: dict[str, AttrValue] = {}
                for name, _ in rule.head.attrs:
                    if name in inst.static:
                        attrs[name] = values[int(inst.static[name][i])]  # type: ignore[assignment]  # static columns hold attribute values
                    else:
                        attrs[name] = cols[inst.numeric.index(name)][n]
                got[inst.ids[i]] = (top[n], attrs)
            self._dict = got
        return got
