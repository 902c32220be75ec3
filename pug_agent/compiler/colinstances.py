"""The possible instances of a predicate (or of a motive's head) on a grounding, which matches give
each, and each instance's best match at every step, over arrays."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from pug_agent.compiler import ir
from pug_agent.compiler.ground import STATIC, Member, Source, Unsupported, id_keys
from pug_agent.frame import Arr
from pug_agent.memory import EntityId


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
