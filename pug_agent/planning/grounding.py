"""Grounding: every possible match of a rule, enumerated once for a fixed set of entities.

During a mental simulation the entities never change, only their numbers do.
:func:`ground` walks a rule's elements over the entities (and the possible
instances of concepts), settling everything that depends on types, ids and
strings, and leaves what depends on numbers (equalities between numeric
attributes, whether a belief is held) as masks to compute each step.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pug_agent import expressions as ex
from pug_agent.language.elements import Bind, IdPattern, Pattern
from pug_agent.memory import EntityId
from pug_agent.planning.vecexpr import Arr, VecFn, compile_vec, truth

ColKey = tuple[object, ...]


class GroundingError(Exception):
    """Knowledge the batch simulator cannot ground; the caller falls back to the interpreter."""


@dataclass
class Source:
    """Something an element can match: a percept or a possible instance of a concept."""

    type: str
    id: EntityId
    attrs: dict[str, tuple[str, object]]  # attr -> ("col", column) or ("static", value)
    veracity: tuple[str, object]
    held_col: int | None  # None for percepts (always present)


class Columns:
    """Column allocation of the working array."""

    def __init__(self) -> None:
        self.index: dict[ColKey, int] = {}
        self.init: list[float] = []

    def col(self, key: ColKey, init: float = 0.0) -> int:
        c = self.index.get(key)
        if c is None:
            c = self.index[key] = len(self.init)
            self.init.append(init)
        return c

    def const(self, value: float) -> int:
        return self.col(("const", value), value)


@dataclass
class Grounded:
    """All matches of one rule, with the arrays that evaluate it."""

    n: int
    var_slots: dict[str, int]
    gathers: list[tuple[int, Arr | None, Arr | None]]  # per var slot: (slot, column indices, statics)
    checks_a: Arr  # (n, P) columns that must equal ...
    checks_b: Arr  # (n, P) ... these columns
    held: Arr  # (n, Q) columns that must be > 0.5
    statics: list[dict[str, object]]  # per match: var name -> static value (strings, ids)
    binds: list[tuple[int, VecFn]]
    tests: list[VecFn]
    origin: Arr  # (n,) which prebound environment each match came from
    num_slots: list[int] = field(default_factory=list)
    num_idx: Arr | None = None
    static_vals: list[Any] = field(default_factory=list)
    rest: list[None] = field(default_factory=list)

    def __post_init__(self) -> None:
        numeric = [(slot, cols) for slot, cols, _ in self.gathers if cols is not None]
        self.num_slots = [slot for slot, _ in numeric]
        if self.num_slots != list(range(len(numeric))):
            raise AssertionError("numeric variables must take the first slots")
        self.num_idx = np.stack([cols for _, cols in numeric]) if numeric else None
        statics = sorted((slot, stat) for slot, cols, stat in self.gathers if cols is None)
        if [slot for slot, _ in statics] != list(range(len(numeric), len(numeric) + len(statics))):
            raise AssertionError("matched variables must come before bound ones")
        self.static_vals = [stat for _, stat in statics]
        self.rest = [None] * (len(self.var_slots) - len(numeric) - len(statics))

    def values(self, w: Arr) -> tuple[list[Any], Any]:
        """Per-slot values (B, n) or (n,) and the match mask (B, n) for working array ``w``."""
        # one gather for every numeric variable: (B, V, n), split into V views
        nums = list(w[:, self.num_idx].swapaxes(0, 1)) if self.num_idx is not None else []
        return self.values_from(nums, w)

    def values_from(self, nums: list[Arr], w: Arr) -> tuple[list[Any], Any]:
        """:meth:`values`, the numeric variables already gathered from ``w`` (one (B, n) each)."""
        vals: list[Any] = [*nums, *self.static_vals, *self.rest]
        mask: Any = True
        if len(self.checks_a):
            mask = np.all(w[:, self.checks_a] == w[:, self.checks_b], axis=2)  # (B, n, P) -> (B, n)
        if len(self.held):
            mask = np.logical_and(mask, np.all(w[:, self.held] > 0.5, axis=2))
        for slot, fn in self.binds:
            vals[slot] = fn(vals)
        for t in self.tests:
            held = truth(t(vals))
            mask = held if mask is True else np.logical_and(mask, held)
        return vals, mask


def ground(
    elements: Sequence[Pattern],
    tests: Sequence[ex.Expr],
    binds: Sequence[Bind],
    sources: dict[str, list[Source]],
    cols: Columns,
    prebound: Sequence[dict[str, str]] = ({},),
    extra: Sequence[str] = (),
) -> Grounded:
    """Enumerate the matches of a conjunction of elements over ``sources``."""
    bind_vars = {b.var.name for b in binds}
    one = cols.const(1.0)
    matches: list[tuple[dict[str, tuple[str, object]], list[tuple[int, int]], list[int]]] = []
    origin: list[int] = []
    current = [0]

    def walk(
        k: int, env: dict[str, tuple[str, object]], checks: list[tuple[int, int]], held: list[int]
    ) -> None:
        if k == len(elements):
            matches.append((dict(env), list(checks), list(held)))
            origin.append(current[0])
            return
        el = elements[k]
        for src in sources.get(el.type, ()):
            new = dict(env)
            chk = list(checks)
            ok = True
            if el.id is not None:
                parts = (src.id,) if not el.id.compound else src.id
                if el.id.compound != isinstance(src.id, tuple) or len(parts) != len(el.id.terms):
                    continue
                for term, part in zip(el.id.terms, parts, strict=True):
                    if isinstance(term, ex.Const):
                        ok = term.value == part
                    elif term.name in new:
                        kind, v = new[term.name]
                        if kind != "static":
                            raise GroundingError(f"{term.name} is an id in one element, a number in another")
                        ok = v == part
                    else:
                        new[term.name] = ("static", part)
                    if not ok:
                        break
            if not ok:
                continue
            for name, aterm in el.attrs:
                if not isinstance(aterm, (ex.Var, ex.Const)):
                    raise GroundingError("an element attribute that is an expression")
                term = aterm
                if isinstance(term, ex.Var) and term.name in bind_vars:
                    raise GroundingError(f"bound variable {term.name} used in an element")
                if isinstance(term, ex.Var) and name == "veracity":
                    new[term.name] = src.veracity
                    continue
                have = src.attrs.get(name)
                if have is None:
                    ok = False
                    break
                if isinstance(term, ex.Const):
                    kind, v = have
                    if kind == "static":
                        ok = v == term.value
                    elif isinstance(term.value, str):
                        ok = False
                    else:
                        chk.append((int(v), cols.const(float(term.value))))  # type: ignore[call-overload]  # v is a column index (kind col)
                elif term.name in new:
                    (k1, v1), (k2, v2) = new[term.name], have
                    if k1 == "static" and k2 == "static":
                        ok = v1 == v2
                    elif k1 == "col" and k2 == "col":
                        chk.append((int(v1), int(v2)))  # type: ignore[call-overload]  # both are column indices (kind col)
                    elif k1 == "col" or k2 == "col":
                        num = v2 if k1 == "col" else v1
                        if isinstance(num, str):
                            ok = False
                        else:
                            c = v1 if k1 == "col" else v2
                            chk.append((int(c), cols.const(float(num))))  # type: ignore[arg-type, call-overload]  # a column index and a number (a str was ruled out)
                else:
                    new[term.name] = have
                if not ok:
                    break
            if not ok:
                continue
            walk(k + 1, new, chk, [*held, src.held_col] if src.held_col is not None else held)

    for n_pre, pre in enumerate(prebound):
        current[0] = n_pre
        walk(0, {k: ("static", v) for k, v in pre.items()}, [], [])
    n = len(matches)
    names: list[str] = []
    for pre in prebound:
        names.extend(v for v in pre if v not in names)
    for el in elements:
        terms = [*(el.id.terms if el.id is not None else ()), *(t for _, t in el.attrs)]
        names.extend(t.name for t in terms if isinstance(t, ex.Var) and t.name not in names)
    for env, _, _ in matches:
        names.extend(v for v in env if v not in names)
    matched = [v for v in names if v not in bind_vars and v not in extra]
    kinds_of: dict[str, set[str]] = {}
    for v in matched:
        kinds = {env[v][0] for env, _, _ in matches if v in env}
        if len(kinds) > 1:
            # a number in some matches, a string in others: numbers become constant columns
            if any(isinstance(env[v][1], str) for env, _, _ in matches if env[v][0] == "static"):
                raise GroundingError(f"{v} is a number in some matches and a string in others")
            for env, _, _ in matches:
                if env[v][0] == "static":
                    env[v] = ("col", cols.const(float(env[v][1])))  # type: ignore[arg-type]  # a number: strings were refused above
            kinds = {"col"}
        kinds_of[v] = kinds
    # numeric variables take the first slots, so one gather fills them in order
    numeric = [v for v in matched if kinds_of[v] == {"col"}]
    names = numeric + [v for v in matched if v not in numeric]
    names += [b.var.name for b in binds if b.var.name not in names]
    names += [x for x in extra if x not in names]
    slots = {v: i for i, v in enumerate(names)}
    gathers: list[tuple[int, Arr | None, Arr | None]] = []
    statics: list[dict[str, object]] = [{} for _ in range(n)]
    for v in matched:
        if kinds_of[v] == {"col"}:
            gathers.append((slots[v], np.array([env[v][1] for env, _, _ in matches], dtype=np.intp), None))
        else:
            values = [env[v][1] for env, _, _ in matches]
            for i, x in enumerate(values):
                statics[i][v] = x
            if all(isinstance(x, (int, float)) for x in values):
                arr = np.array(values, dtype=float)
            else:
                arr = np.empty(n, dtype=object)
                arr[:] = values
            gathers.append((slots[v], None, arr))
    pmax = max((len(c) for _, c, _ in matches), default=0)
    qmax = max((len(h) for _, _, h in matches), default=0)
    ca = np.full((pmax, n), one, dtype=np.intp)
    cb = np.full((pmax, n), one, dtype=np.intp)
    hq = np.full((qmax, n), one, dtype=np.intp)
    for i, (_, chk, held) in enumerate(matches):
        for j, (ca_col, cb_col) in enumerate(chk):
            ca[j, i], cb[j, i] = ca_col, cb_col
        for j, h in enumerate(held):
            hq[j, i] = h
    return Grounded(
        n,
        slots,
        gathers,
        ca.T if pmax else np.empty((0,), dtype=np.intp),
        cb.T if pmax else np.empty((0,), dtype=np.intp),
        hq.T if qmax else np.empty((0,), dtype=np.intp),
        statics,
        [(slots[b.var.name], compile_vec(b.expr, slots)) for b in binds],
        [compile_vec(t, slots) for t in tests],
        np.array(origin, dtype=np.intp),
    )


class Gather:
    """The numeric variables of several rules read from one working array in one ``take``.

    :meth:`bind` allocates, for a batch size, a buffer holding each variable as a contiguous
    (B, n) block (faster to compute with than a strided view) and makes the views once; each
    :meth:`read` overwrites the buffer in place.  What a step computes from the views must not be
    kept past the next read without a copy.
    """

    def __init__(self, rules: Sequence[Grounded]) -> None:
        self.blocks: list[list[Arr]] = []  # per rule, the columns of each numeric variable
        for g in rules:
            self.blocks.append(list(g.num_idx) if g.num_idx is not None else [])

    def bind(self, b: int, width: int) -> tuple[Arr, Arr, list[list[Arr]]]:
        """For ``b`` candidates and a working array ``width`` wide: the flat indices, the buffer
        and, per rule, the views of its variables into it."""
        rows = np.arange(b, dtype=np.intp)[:, None] * width
        parts = [(rows + cols[None, :]).ravel() for blocks in self.blocks for cols in blocks]
        flat = np.concatenate(parts) if parts else np.zeros(0, dtype=np.intp)
        buf = np.empty(len(flat))
        views: list[list[Arr]] = []
        offset = 0
        for blocks in self.blocks:
            mine = []
            for cols in blocks:
                mine.append(buf[offset : offset + b * len(cols)].reshape(b, len(cols)))
                offset += b * len(cols)
            views.append(mine)
        return flat, buf, views

    @staticmethod
    def read(w: Arr, bound: tuple[Arr, Arr, list[list[Arr]]]) -> list[list[Arr]]:
        """Per rule, its numeric variables in ``w`` (B, width), one (B, n) array each."""
        flat, buf, views = bound
        if len(flat):
            np.take(w.reshape(-1), flat, out=buf, mode="wrap")  # indices in range: wrap never wraps
        return views


def scatter_matrix(dests: Sequence[Arr], width: int) -> Arr:
    """A (terms x matches, width) 0/1 matrix adding each term's values into its column."""
    n = len(dests[0]) if dests else 0
    out = np.zeros((len(dests) * n, width))
    for k, tc in enumerate(dests):
        for j, c in enumerate(tc):
            if c >= 0:
                out[k * n + j, c] = 1.0
    return out


def make_id(pattern: IdPattern, static: dict[str, object]) -> EntityId:
    parts = []
    for t in pattern.terms:
        parts.append(t.value if isinstance(t, ex.Const) else static.get(t.name))
    if any(not isinstance(p, str) for p in parts):
        raise GroundingError("an id built from a number")
    return tuple(parts) if pattern.compound else parts[0]  # type: ignore[return-value,arg-type]  # every part is a str, checked above


def full_shape(x: Any, b: int, n: int) -> Arr:
    if isinstance(x, np.ndarray) and x.shape == (b, n) and x.dtype != object:
        return x
    return np.broadcast_to(np.asarray(x, dtype=float), (b, n))
