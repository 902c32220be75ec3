"""Grounding: every match of every rule against one frame of percepts, as index arrays.

During a cycle, and during a mental simulation, which entities exist and their ids and names
do not change; only numbers do.  So the columnar backend joins each rule's elements once, with
numpy, over the entities' codes (:mod:`pug_agent.frame`), and keeps what depends on numbers (a
numeric attribute equal to a constant or to another, whether a belief is held, tests and
values) for each step, over a working array ``W`` of shape (batch, width) that holds every
number: the percepts' attributes, a column per entity per attribute, then each possible
instance's veracity, existence and numeric attributes.

A join is level by level, in the written order of the elements: a scan is a cross product with
the entities of the element's type, a lookup (an id known from earlier elements) maps codes to
rows.  Rules of one shape share their join (as they share a loop nest in the scalar backend);
each rule then has its own conditions on it.

What this backend does not run raises :class:`Unsupported`, and the scalar backend runs it:
recursive concepts, a type that is both perceived and inferred, an attribute holding numbers in
some entities and names in others, a name where a number is needed, and (over several steps)
numbers that would appear or vanish: a change to an attribute an entity lacks or that holds a
name, a control attribute a controlled entity lacks.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pug_agent.compiler import ir
from pug_agent.compiler.builtins import Type
from pug_agent.errors import InternalError
from pug_agent.frame import Arr, Table, Vocabulary
from pug_agent.memory import EntityId

EMPTY = np.zeros(0, dtype=np.int64)


class Unsupported(InternalError):  # noqa: N818  # a reason to use the other backend, not an error
    """Knowledge or percepts this backend does not run (the scalar backend does); one that escaped
    would be a bug of pug."""


# --------------------------------------------------------------------------- the working array


class Layout:
    """Columns of the working array: blocks of one value per row of a table."""

    def __init__(self) -> None:
        self.parts: list[Arr] = [np.zeros(1), np.ones(1)]  # column 0 is 0.0, column 1 is 1.0
        self.width = 2
        self.consts: list[int] = []  # columns holding a constant

    ZERO, ONE = 0, 1

    def block(self, values: Arr) -> int:
        start = self.width
        self.parts.append(np.asarray(values, dtype=float))
        self.width += len(values)
        return start

    def const(self, value: float) -> int:
        col = self.block(np.array([value]))
        self.consts.append(col)
        return col

    def initial(self) -> Arr:
        return np.concatenate(self.parts)


@dataclass
class Source:
    """The rows an element of one type matches: percepts, or the possible instances of a predicate."""

    type: str
    ids: list[EntityId]
    id_codes: Arr
    parts: Arr | None  # (n, L) codes of the parts of compound ids; None: single names
    numbers: dict[str, tuple[int, Arr]] = field(default_factory=dict)  # attr -> (block start, present)
    names: dict[str, Arr] = field(default_factory=dict)  # attr -> codes, -1 where absent
    veracity: int = 0  # block start of veracities
    exists: int | None = None  # instances: block start of "is an instance this step" (1.0 or 0.0)
    mixed: set[str] = field(default_factory=set)  # attributes holding numbers and names
    _index: dict[int, Arr] = field(default_factory=dict)  # lookup tables, by key width

    @property
    def n(self) -> int:
        return len(self.ids)

    def row_of(self, keys: Arr, width: int) -> Arr:
        """The row of each id key (see :func:`id_keys`), -1 where none."""
        if self.n == 0 or len(keys) == 0:
            return np.full(len(keys), -1, dtype=np.int64)
        if width == 0 and self.parts is None:  # single names: a table indexed by code
            lut = self._index.get(-1)
            if lut is None:
                lut = np.full(int(self.id_codes.max()) + 2, -1, dtype=np.int64)
                lut[self.id_codes] = np.arange(self.n, dtype=np.int64)
                self._index[-1] = lut
            inside = (keys >= 0) & (keys < len(lut) - 1)
            return np.where(inside, lut[np.where(inside, keys, len(lut) - 1)], -1)
        table = self._index.get(width)
        if table is None:
            mine = self.keys(width)
            order = np.argsort(mine, kind="stable")
            table = self._index[width] = np.stack([mine[order], order])
        sorted_keys, rows = table
        at = np.searchsorted(sorted_keys, keys)
        at = np.minimum(at, len(sorted_keys) - 1)
        return np.where(sorted_keys[at] == keys, rows[at], -1)

    def keys(self, width: int) -> Arr:
        """Each row's id as an integer key (-1 when its id is not ``width`` names long; 0: a name)."""
        if width == 0:
            return self.id_codes if self.parts is None else np.full(self.n, -1, dtype=np.int64)
        if self.parts is None or self.parts.shape[1] != width:
            return np.full(self.n, -1, dtype=np.int64)
        return id_keys([self.parts[:, j] for j in range(width)])


def id_keys(parts: Sequence[Arr]) -> Arr:
    """One integer per compound id from the codes of its parts (up to three, codes below 2**20)."""
    if len(parts) > 3:
        raise Unsupported("an id of more than three names")
    key = np.zeros(len(parts[0]), dtype=np.int64)
    for p in parts:
        if len(p) and (p.max() >= 1 << 20):
            raise Unsupported("more than a million names")
        key = key * (1 << 20) + np.where(p < 0, (1 << 20) - 1, p)
    return key


def percept_source(table: Table, layout: Layout, vocab: Vocabulary) -> Source:
    src = Source(table.type, table.ids, table.id_codes, compound_parts(table, vocab))
    for k, nums in table.numbers.items():
        present = nums == nums
        if k in table.names and (table.names[k] >= 0).any():
            if present.any():
                src.mixed.add(k)  # numbers and names in one attribute: only if no rule reads it
                continue
        elif not present.any():
            continue
        src.numbers[k] = (layout.block(np.where(present, nums, 0.0)), present)
    for k, codes in table.names.items():
        if k not in src.mixed and (codes >= 0).any():
            src.names[k] = codes
    ver = table.veracity if table.veracity is not None else np.ones(table.n)
    src.veracity = layout.block(ver)
    return src


def compound_parts(table: Table, vocab: Vocabulary) -> Arr | None:
    """The codes of the parts of a table's compound ids (None when its ids are single names); kept
    with the table, which the frames a cycle derives from it share."""
    have: Any = getattr(table, "_parts", False)
    if have is not False:
        return have
    got = _compound_parts(table, vocab)
    table._parts = got  # type: ignore[attr-defined]  # a cache, not a field
    return got


def _compound_parts(table: Table, vocab: Vocabulary) -> Arr | None:
    shapes = {len(i) if isinstance(i, tuple) else 0 for i in table.ids}
    if len(shapes) > 1:
        raise Unsupported(f"ids of {table.type} of different shapes")
    if shapes != {0} and shapes:
        return np.array([[vocab.code(p) for p in ident] for ident in table.ids], dtype=np.int64)
    return None


# --------------------------------------------------------------------------- one group's join


@dataclass
class Join:
    """The matches of rules of one shape: for each element, the source row of each match."""

    n: int
    rows: list[Arr]  # per element: source row of each full match
    sources: list[Source | None]
    places: dict[tuple[object, ...], Arr]  # static codes of id-bound variables, by place, per full match
    prebound: Arr | None = None  # skills: the intention of each match


def _cross(n_prev: int, cand: Arr) -> tuple[Arr, Arr]:
    m = len(cand)
    parent = np.repeat(np.arange(n_prev, dtype=np.int64), m)
    rows = np.tile(cand, n_prev)
    return parent, rows


def join(
    rule: ir.Rule,
    sources: dict[str, Source],
    vocab: Vocabulary,
    prebound: list[tuple[int, ...]] | None = None,
) -> Join:
    """Every full match of the elements of ``rule`` (and of every rule of its shape)."""
    matches = rule.join.matches
    n_prev = 1 if prebound is None else len(prebound)
    if prebound == [] and not rule.args:  # a rule whose first steps did not hold: nothing
        n_prev, prebound = 0, None
    # per variable place: codes per current prefix; a place is where a variable was bound
    codes_at: dict[tuple[object, ...], Arr] = {}
    slot_place: dict[int, tuple[object, ...]] = {}
    if prebound is not None:
        args = np.array(prebound, dtype=np.int64).reshape(n_prev, len(rule.args))
        for j, slot in enumerate(rule.args):
            slot_place[slot] = ("arg", j)
            codes_at[("arg", j)] = args[:, j]
    history: list[tuple[Arr, Arr]] = []  # per level: (parent index, rows)
    srcs: list[Source | None] = []
    for k, m in enumerate(matches):
        src = sources.get(m.type)
        srcs.append(src)
        if src is None or src.n == 0 or n_prev == 0:
            parent, rows = EMPTY, EMPTY
        elif m.lookup:
            assert m.ids is not None
            key_parts = []
            for t in m.ids:
                if t.op is ir.Op.CONST:
                    key_parts.append(np.full(n_prev, vocab.find(t.value), dtype=np.int64))
                else:
                    place = slot_place.get(t.slot)
                    key_parts.append(codes_at[place] if place is not None else np.full(n_prev, -2))
            keys = key_parts[0] if not m.compound else id_keys(key_parts)
            found = src.row_of(keys, len(key_parts) if m.compound else 0)
            parent = np.flatnonzero(found >= 0)
            rows = found[parent]
        else:
            cand = np.arange(src.n, dtype=np.int64)
            if m.ids is not None:
                width = len(m.ids) if m.compound else 0
                ok = src.keys(width) >= 0 if m.compound else np.full(src.n, src.parts is None)
                for j, t in enumerate(m.ids):
                    if t.op is ir.Op.CONST:
                        part = src.parts[:, j] if (m.compound and src.parts is not None) else src.id_codes
                        ok &= part == vocab.find(t.value)
                cand = cand[ok]
            parent, rows = _cross(n_prev, cand)
        # carry the places bound so far to the new prefixes, then the checks and binds of this element
        codes_at = {p: c[parent] for p, c in codes_at.items()}
        keep = np.ones(len(rows), dtype=bool)
        if m.ids is not None and src is not None and not m.lookup:
            for j, t in enumerate(m.ids):
                part = src.parts[rows, j] if (m.compound and src.parts is not None) else src.id_codes[rows]
                if t.op is ir.Op.CHECK:
                    place = slot_place.get(t.slot)
                    keep &= part == (codes_at[place] if place is not None else -2)
                elif t.op is ir.Op.BIND:
                    slot_place[t.slot] = ("id", k, j)
                    codes_at[("id", k, j)] = part
        for name, t in m.attrs:
            if t.op is ir.Op.BIND and src is not None and name in src.names:
                slot_place[t.slot] = ("attr", k, name)
                codes_at[("attr", k, name)] = src.names[name][rows]
        if not keep.all():
            idx = np.flatnonzero(keep)
            parent, rows = parent[idx], rows[idx]
            codes_at = {p: c[idx] for p, c in codes_at.items()}
        history.append((parent, rows))
        n_prev = len(rows)
    n = n_prev
    # the source row of each full match at each level, through the parents
    full_rows: list[Arr] = [EMPTY] * len(matches)
    anc = np.arange(n, dtype=np.int64)
    for k in range(len(matches) - 1, -1, -1):
        parent, rows = history[k]
        full_rows[k] = rows[anc]
        anc = parent[anc]
    pre = anc if prebound is not None else None
    if not matches:
        n = n_prev
        pre = np.arange(n_prev, dtype=np.int64) if prebound is not None else None
    return Join(n, full_rows, srcs, codes_at, pre)


# --------------------------------------------------------------------------- one rule on a join


NUM, STATIC = "num", "static"


@dataclass
class Member:
    """One rule on its group's join: its conditions, and where each variable's values come from."""

    rule: ir.Rule
    n: int
    static: Arr  # (n,) bool: the conditions on ids and names
    equal: list[tuple[Arr, Arr]]  # numeric equalities: W columns that must hold equal numbers
    held: list[tuple[Arr, Arr]]  # beliefs matched: (exists columns, veracity columns)
    cols: dict[int, Arr]  # numeric slots: W column per match
    codes: dict[int, Arr]  # static slots (names, ids): codes per match
    kinds: dict[int, str]  # slot -> NUM or STATIC, for every slot bound by an element
    prebound: Arr | None = None
    places: dict[int, tuple[object, ...]] = field(default_factory=dict)  # slot -> where it is bound


def member(rule: ir.Rule, j: Join, layout: Layout, vocab: Vocabulary) -> Member:
    n = j.n
    static = np.ones(n, dtype=bool)
    equal: list[tuple[Arr, Arr]] = []
    held: list[tuple[Arr, Arr]] = []
    cols: dict[int, Arr] = {}
    codes: dict[int, Arr] = {}
    kinds: dict[int, str] = {}
    places: dict[int, tuple[object, ...]] = {}
    for j_slot, slot in enumerate(rule.args):
        if j.prebound is not None:
            codes[slot] = j.places[("arg", j_slot)]
            kinds[slot] = STATIC
            places[slot] = ("arg", j_slot)
    for k, m in enumerate(rule.join.matches):
        src = j.sources[k]
        rows = j.rows[k]
        if src is None:
            static[:] = False
            continue
        if m.ids is not None and not m.lookup:
            for jj, t in enumerate(m.ids):
                if t.op is ir.Op.BIND:
                    part = (
                        src.parts[rows, jj] if (m.compound and src.parts is not None) else src.id_codes[rows]
                    )
                    codes[t.slot] = part
                    kinds[t.slot] = STATIC
                    places[t.slot] = ("id", k, jj)
        if src.exists is not None:
            held.append((src.exists + rows, src.veracity + rows))
        for name, t in m.attrs:
            if name == "veracity":
                kind, where = NUM, src.veracity + rows
                present = None
            elif name in src.numbers:
                start, pres = src.numbers[name]
                kind, where, present = NUM, start + rows, pres[rows]
            elif name in src.names:
                kind, where, present = STATIC, src.names[name][rows], src.names[name][rows] >= 0
            elif name in src.mixed:
                raise Unsupported(f"^{name} of {m.type} holds numbers and names")
            else:
                static[:] = False  # no entity of this type has it
                continue
            if present is not None:
                static &= present
            if t.op is ir.Op.BIND:
                kinds[t.slot] = kind
                (cols if kind == NUM else codes)[t.slot] = where
                places[t.slot] = ("attr", k, name)
            elif t.op is ir.Op.CONST:
                if kind == NUM and not isinstance(t.value, str):
                    equal.append((where, np.full(n, layout.const(float(t.value)), dtype=np.int64)))  # type: ignore[arg-type]  # a numeric constant, not a name, on this branch
                elif kind == STATIC and isinstance(t.value, str):
                    static &= where == vocab.find(t.value)
                else:
                    static[:] = False  # a number never equals a name
            else:
                other = kinds.get(t.slot)
                if other == NUM and kind == NUM:
                    equal.append((where, cols[t.slot]))
                elif other == STATIC and kind == STATIC:
                    static &= where == codes[t.slot]
                else:
                    static[:] = False
    for k, m in enumerate(rule.join.matches):  # a variable of an element nothing matches: a zero, unread
        terms: list[tuple[tuple[object, ...], ir.Term]] = [
            (("id", k, jj), t) for jj, t in enumerate(m.ids or ())
        ]
        terms += [(("attr", k, name), t) for name, t in m.attrs]
        for place, t in terms:
            if t.op is ir.Op.BIND and t.slot not in kinds:
                kinds[t.slot], places[t.slot] = NUM, place
                cols[t.slot] = np.full(n, Layout.ZERO, dtype=np.int64)
    return Member(rule, n, static, equal, held, cols, codes, kinds, j.prebound, places)


def needs_numbers(rule: ir.Rule, kinds: dict[int, str]) -> None:
    """Refuse a rule where a variable bound to names stands anywhere but as an argument of ``=``
    or ``/=`` or as a whole head attribute: elsewhere a number is needed (or a truth value)."""

    def walk(e: ir.Expr, ok: bool) -> None:
        if isinstance(e, ir.Var):
            if kinds.get(e.slot) == STATIC and not ok:
                raise Unsupported(f"{rule.title()}: {e.name} holds names where a number is needed")
        elif isinstance(e, ir.Call):
            for i, a in enumerate(e.args):  # (a draw's instance is names)
                walk(a, e.fn.arg is Type.ANY or not e.fn.written(i))
        elif isinstance(e, ir.Cond):
            for t, v in e.clauses:
                walk(t, False)
                walk(v, False)
            walk(e.default, False)

    for steps in (rule.join.before, *rule.join.after):
        for st in steps:
            walk(st.expr, False)
    if rule.value is not None:
        walk(rule.value, False)
    for o in rule.outputs:
        for _, e in o.attrs:
            walk(e, False)
    if rule.head is not None:
        for _, e in rule.head.attrs:
            walk(e, isinstance(e, ir.Var))


def _expressions(rule: ir.Rule) -> list[ir.Expr]:
    out: list[ir.Expr] = [s.expr for steps in (rule.join.before, *rule.join.after) for s in steps]
    if rule.value is not None:
        out.append(rule.value)
    for o in (rule.head, *rule.outputs):
        if o is not None:
            out.extend(e for _, e in o.attrs)
    return out


def output_keys(spec: ir.IdSpec, mem: Member, vocab: Vocabulary) -> tuple[Arr, int] | None:
    """Each match's id for an output or a head, as keys (see :func:`id_keys`), and the key width;
    None when a part is a number (no entity has such an id)."""
    parts = []
    for t in spec.terms:
        if isinstance(t, ir.Const):
            parts.append(np.full(mem.n, vocab.find(t.value), dtype=np.int64))
        elif mem.kinds.get(t.slot) == STATIC:
            parts.append(mem.codes[t.slot])
        else:
            return None
    if spec.compound:
        return id_keys(parts), len(parts)
    return parts[0], 0


def decode(spec: ir.IdSpec, mem: Member, vocab: Vocabulary, at: Arr) -> list[EntityId]:
    """The ids an output or head names, for the matches ``at``."""
    values = vocab.values
    cols: list[list[Any]] = []
    for t in spec.terms:
        if isinstance(t, ir.Const):
            cols.append([t.value] * len(at))
        else:
            cols.append([values[c] for c in mem.codes[t.slot][at].tolist()])
    if spec.compound:
        return [tuple(p) for p in zip(*cols, strict=True)]
    return cols[0]
