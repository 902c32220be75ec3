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

import math
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pug_agent import expressions as ex
from pug_agent.cycle import Interpreter
from pug_agent.inference import InstanceKey
from pug_agent.language.elements import Bind, IdPattern, Pattern
from pug_agent.memory import Entity, EntityId
from pug_agent.motives import Ledger
from pug_agent.planning.rollout import Budget, InterpreterEvaluator, Plan, Rollout
from pug_agent.skills import Intention

Arr = np.ndarray
VecFn = Callable[[list[Any]], Any]
ColKey = tuple[object, ...]


class GroundingError(Exception):
    """Knowledge the batch simulator cannot ground; the caller falls back to the interpreter."""


# --------------------------------------------------------------------------- expressions


def _wrap180(x: Arr) -> Arr:
    return np.remainder(x + 180.0, 360.0) - 180.0


def _moved(d: Arr, a: Arr, m: Arr) -> tuple[Arr, Arr]:
    rad = np.radians(a)
    x = d * np.cos(rad) - m
    y = d * np.sin(rad)
    return np.hypot(x, y), np.degrees(np.arctan2(y, x))


def _reduce(fn: Callable[[Any, Any], Any]) -> Callable[..., Any]:
    def run(*xs: Any) -> Any:
        out = xs[0]
        for x in xs[1:]:
            out = fn(out, x)
        return out

    return run


def _sub(*xs: Any) -> Any:
    if len(xs) == 1:
        return np.negative(xs[0])
    return _reduce(np.subtract)(*xs)


def _div(*xs: Any) -> Any:
    if len(xs) == 1:
        return np.divide(1.0, xs[0])
    return _reduce(np.divide)(*xs)


def _chain(op: Callable[[Any, Any], Any]) -> Callable[..., Any]:
    def run(*xs: Any) -> Any:
        out = op(xs[0], xs[1])
        for i in range(1, len(xs) - 1):
            out = np.logical_and(out, op(xs[i], xs[i + 1]))
        return out

    return run


def _eq(a: Any, b: Any) -> Any:
    return np.equal(a, b) if not (isinstance(a, str) and isinstance(b, str)) else a == b


def _ne(a: Any, b: Any) -> Any:
    return np.logical_not(_eq(a, b))


VEC: dict[str, Callable[..., Any]] = {
    "+": lambda *xs: _reduce(np.add)(*xs) if xs else 0.0,
    "-": _sub,
    "*": lambda *xs: _reduce(np.multiply)(*xs) if xs else 1.0,
    "/": _div,
    "<": _chain(np.less),
    ">": _chain(np.greater),
    "<=": _chain(np.less_equal),
    ">=": _chain(np.greater_equal),
    "=": _chain(_eq),
    "/=": _chain(_ne),
    "not": np.logical_not,
    "abs": np.abs,
    "min": _reduce(np.minimum),
    "max": _reduce(np.maximum),
    "sqrt": np.sqrt,
    "exp": np.exp,
    "log": np.log,
    "sign": np.sign,
    "*dd": lambda d, a, m: _moved(d, a, m)[0] - d,
    "*da": lambda d, a, m: _wrap180(_moved(d, a, m)[1] - a),
    "and": _reduce(np.logical_and),
    "or": _reduce(np.logical_or),
}
if set(VEC) - {"and", "or"} != set(ex.BUILTINS):  # a builtin added to the language must be added here
    raise ImportError(f"batch simulator builtins out of date: {sorted(set(ex.BUILTINS) ^ set(VEC))}")


def _truth(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x if x.dtype == bool else x.astype(bool)
    return bool(x)


RISKY = frozenset({"/", "log", "sqrt", "exp"})


def may_fail(expr: ex.Expr) -> bool:
    """Could the expression give a non-finite value from finite inputs?

    Division by a non-zero constant cannot; division by anything else, ``log``,
    ``sqrt`` and ``exp`` of anything but a constant can.
    """
    if isinstance(expr, ex.Call):
        if any(may_fail(a) for a in expr.args):
            return True
        if expr.op == "/":
            rest = expr.args[1:] if len(expr.args) > 1 else expr.args
            return not all(isinstance(a, ex.Const) and a.value != 0 for a in rest)
        return expr.op in RISKY and not all(isinstance(a, ex.Const) for a in expr.args)
    if isinstance(expr, ex.Cond):
        return any(may_fail(x) for clause in expr.clauses for x in clause)
    return False


def _failed_as_nan(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return np.where(np.isfinite(x), x, np.nan)
    return x if math.isfinite(x) else math.nan


def _checked(ok: Any, v: Arr, risky: bool) -> Any:
    return np.logical_and(ok, np.isfinite(v)) if risky else ok


def compile_vec(expr: ex.Expr, slots: dict[str, int]) -> VecFn:
    """Compile an expression into ``f(values) -> array`` over per-match value arrays."""
    if isinstance(expr, ex.Const):
        v = expr.value
        return lambda vals: v
    if isinstance(expr, ex.TrueLit):
        return lambda vals: True
    if isinstance(expr, ex.Var):
        i = slots[expr.name]
        return lambda vals: vals[i]
    if isinstance(expr, ex.Mismatch):
        i = slots[ex.MISMATCH]
        return lambda vals: vals[i]
    if isinstance(expr, ex.Cond):
        pairs = [(compile_vec(t, slots), compile_vec(v, slots)) for t, v in expr.clauses]

        last_true = bool(expr.clauses) and isinstance(expr.clauses[-1][0], ex.TrueLit)
        rest = pairs[:-1] if last_true else pairs
        default: VecFn = pairs[-1][1] if last_true else (lambda vals: 0.0)

        def cond(vals: list[Any]) -> Any:
            # the first clause whose test holds: nested where, from the last clause back
            out = default(vals)
            for t, v in reversed(rest):
                out = np.where(t(vals), v(vals), out)
            return out

        return cond
    assert isinstance(expr, ex.Call)
    fn = VEC[expr.op]
    if expr.op in RISKY and may_fail(
        ex.Call(expr.op, tuple(a if not may_fail(a) else ex.Const(1.0) for a in expr.args))
    ):
        # where the interpreter would raise (x/0, log of a negative), give NaN, which every
        # later arithmetic step keeps, so the match's result is not finite and it is dropped
        raw = fn
        fn = lambda *xs: _failed_as_nan(raw(*xs))
    args = [compile_vec(a, slots) for a in expr.args]
    if len(args) == 1:
        (a0,) = args
        return lambda vals: fn(a0(vals))
    if len(args) == 2:
        a0, a1 = args
        return lambda vals: fn(a0(vals), a1(vals))
    return lambda vals: fn(*[a(vals) for a in args])


# --------------------------------------------------------------------------- grounding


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
        if self.num_idx is not None:
            # one gather for every numeric variable: (B, V, n), split into V views
            vals: list[Any] = [*w[:, self.num_idx].swapaxes(0, 1), *self.static_vals, *self.rest]
        else:
            vals = [*self.static_vals, *self.rest]
        mask: Any = True
        if len(self.checks_a):
            mask = np.all(w[:, self.checks_a] == w[:, self.checks_b], axis=2)  # (B, n, P) -> (B, n)
        if len(self.held):
            mask = np.logical_and(mask, np.all(w[:, self.held] > 0.5, axis=2))
        for slot, fn in self.binds:
            vals[slot] = fn(vals)
        for t in self.tests:
            mask = np.logical_and(mask, _truth(t(vals)))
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
                        chk.append((int(v), cols.const(float(term.value))))  # type: ignore[arg-type,call-overload]
                elif term.name in new:
                    (k1, v1), (k2, v2) = new[term.name], have
                    if k1 == "static" and k2 == "static":
                        ok = v1 == v2
                    elif k1 == "col" and k2 == "col":
                        chk.append((int(v1), int(v2)))  # type: ignore[call-overload]
                    elif k1 == "col" or k2 == "col":
                        num = v2 if k1 == "col" else v1
                        if isinstance(num, str):
                            ok = False
                        else:
                            c = v1 if k1 == "col" else v2
                            chk.append((int(c), cols.const(float(num))))  # type: ignore[arg-type, call-overload]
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
                    env[v] = ("col", cols.const(float(env[v][1])))  # type: ignore[arg-type]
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


def _scatter(dests: Sequence[Arr], width: int) -> Arr:
    """A (terms x matches, width) 0/1 matrix adding each term's values into its column."""
    n = len(dests[0]) if dests else 0
    out = np.zeros((len(dests) * n, width))
    for k, tc in enumerate(dests):
        for j, c in enumerate(tc):
            if c >= 0:
                out[k * n + j, c] = 1.0
    return out


def _make_id(pattern: IdPattern, static: dict[str, object]) -> EntityId:
    parts = []
    for t in pattern.terms:
        parts.append(t.value if isinstance(t, ex.Const) else static.get(t.name))
    if any(not isinstance(p, str) for p in parts):
        raise GroundingError("an id built from a number")
    return tuple(parts) if pattern.compound else parts[0]  # type: ignore[return-value,arg-type]


def _bn(x: Any, b: int, n: int) -> Arr:
    if isinstance(x, np.ndarray) and x.shape == (b, n) and x.dtype != object:
        return x
    return np.broadcast_to(np.asarray(x, dtype=float), (b, n))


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


@dataclass
class _InstanceGroup:
    """The instances of one predicate and the matches (over all its rules) that give them."""

    predicate: str
    rules: list[_Concept]
    keys: list[InstanceKey]
    pad: Arr  # (n_inst, k) match index into the concatenation, -1 padded
    ver_cols: Arr
    held_cols: Arr
    exist_cols: Arr
    num_attrs: list[tuple[str, Arr]]  # attr -> (n_inst,) columns
    # what later rules read (filled in once everything is grounded)
    needed: bool = True
    need_ver: bool = True
    need_held: bool = True
    single: bool = False
    identity: bool = False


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
        blocks = [_scatter([tc for tc, _ in ctl], width) for _, _, _, ctl, _ in self.skills]
        self.skill_scatter = np.concatenate(blocks) if blocks else np.zeros((0, width))
        self.all_owners = (
            np.concatenate([owners for _, owners, _, _, _ in self.skills])
            if self.skills
            else np.zeros(0, dtype=np.intp)
        )
        self.owner_scatter = np.zeros((len(self.all_owners), len(self.intentions)))
        self.owner_scatter[np.arange(len(self.all_owners)), self.all_owners] = 1.0
        self.process_scatter = [_scatter([tc for tc, _ in ch], width) for _, ch, _ in self.processes]
        self.motive_unique = [len(set(m.inst.tolist())) == len(m.inst) for m in self.motives]

    def _concepts(self, interpreter: Interpreter, sources: dict[str, list[Source]], cols: Columns) -> None:
        # concepts, stratum by stratum
        self.groups: list[_InstanceGroup] = []
        self.inst_cols: dict[InstanceKey, int] = {}
        for stratum, _ in interpreter.inference.strata:
            by_pred: dict[str, list[_Concept]] = {}
            for cc in stratum:
                c = cc.concept
                g = ground(c.elements, c.tests, c.binds, sources, cols)
                assert c.head.id is not None
                ids = [_make_id(c.head.id, st) for st in g.statics]
                numeric = [(a, compile_vec(e, g.var_slots)) for a, e in c.head.attrs if not _is_static(e, g)]
                static = [(a, e) for a, e in c.head.attrs if _is_static(e, g)]
                by_pred.setdefault(c.head.type, []).append(
                    _Concept(
                        c.head.type,
                        g,
                        compile_vec(c.veracity, g.var_slots),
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
                exist = np.array([cols.col(("e", k)) for k in keys], dtype=np.intp)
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
                self.groups.append(_InstanceGroup(pred, rules, keys, pad, ver, held, exist, num_attrs))
            for pred, srcs in new_sources.items():
                sources.setdefault(pred, []).extend(srcs)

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
                key = (m.head.type, _make_id(m.head.id, s))
                if key not in uindex:
                    uindex[key] = len(self.ukeys)
                    self.ukeys.append(key)
                inst.append(uindex[key])
            self.motives.append(
                _Motive(
                    cm.index,
                    cm.achievement,
                    g,
                    compile_vec(m.utility, g.var_slots),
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
                key = (aim.type, _make_id(aim.id, s))
                tcols.append(self.inst_cols.get(key, cols.const(0.0)))
            controls: list[tuple[Arr, VecFn]] = []
            risky = any(may_fail(e) for p in skill.control for _, e in p.attrs)
            for p in skill.control:
                assert p.id is not None
                for a, expr in p.attrs:
                    dests = []
                    for s in g.statics:
                        c = self.pcols.get((p.type, _make_id(p.id, s), a))
                        dests.append(-1 if c is None or c not in self.ctrl_cols else c)
                    controls.append((np.array(dests, dtype=np.intp), compile_vec(expr, g.var_slots)))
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
            for p in pr.changes:
                assert p.id is not None
                for a, expr in p.attrs:
                    dests = []
                    for s in g.statics:
                        ident = _make_id(p.id, s)
                        c = self.pcols.get((p.type, ident, a))
                        if c is None and any(x.type == p.type and x.id == ident for x in self.percepts):
                            raise GroundingError(
                                f"process {pr.name} changes ^{a}, missing from {p.type} {ident}"
                            )
                        dests.append(-1 if c is None else c)
                    changes.append((np.array(dests, dtype=np.intp), compile_vec(expr, g.var_slots)))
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
    ) -> dict[str, Arr]:
        """Simulate ``include.shape[0]`` candidates; ``include[b, i]``: how many times plan b has
        intention i (a boolean mask for once; the interpreter sums a repeated intention's controls).

        Each candidate stops as :func:`pug_agent.simulation.simulate` would, or
        runs the whole horizon without ``stop_on_goals``.
        """
        b_n = include.shape[0]
        counts = include.astype(float)
        repeated = bool(counts.max(initial=0.0) > 1.0)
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
        with np.errstate(all="ignore"):
            for t in range(horizon):
                self._infer(w)
                util = np.zeros((b_n, n_u))
                pending = np.zeros((b_n, n_u), dtype=bool)
                new_paid = paid.copy()
                for mi, m in enumerate(self.motives):
                    vals, mask = m.g.values(w)
                    u = _bn(m.utility(vals), b_n, m.g.n)
                    ok = _bn(_checked(mask, u, m.risky), b_n, m.g.n)
                    best = np.full((b_n, n_u), -np.inf)
                    if self.motive_unique[mi]:
                        best[:, m.inst] = np.where(ok, u, -np.inf)
                    else:
                        np.maximum.at(best, (slice(None), m.inst), np.where(ok, u, -np.inf))  # type: ignore[arg-type]
                    matched = best > -np.inf
                    best = np.where(matched, best, 0.0)
                    if m.achievement:
                        fresh = np.logical_and(matched, ~paid[mi])
                        pays = np.logical_and(fresh, best != 0.0)
                        util += np.where(pays, best, 0.0)
                        pending |= np.logical_and(fresh, best == 0.0)
                        new_paid[mi] |= pays
                    else:
                        util += best * dt
                # controls
                terms: list[Arr] = []
                oks: list[Arr] = []
                for g, owners, tcols, controls, risky in self.skills:
                    vals, mask = g.values(w)
                    vals[g.var_slots[ex.MISMATCH]] = 1.0 - w[:, tcols]
                    ok = np.logical_and(mask, counts[:, owners] > 0.0)
                    outs = [_bn(fn(vals), b_n, g.n) for _, fn in controls]
                    if repeated:
                        outs = [v * counts[:, owners] for v in outs]
                    if risky:
                        for v in outs:
                            ok = np.logical_and(ok, np.isfinite(v))
                    terms.extend(np.where(ok, v, 0.0) for v in outs)
                    oks.append(ok)
                ctrl = np.concatenate(terms, axis=1) @ self.skill_scatter if terms else np.zeros_like(w)
                if oks:
                    app = (np.concatenate(oks, axis=1) @ self.owner_scatter) > 0.0
                    applicable |= np.logical_and(app, alive[:, None])
                wc = np.where(ctrl_mask, ctrl, w)
                delta = np.zeros_like(w)
                for (g, changes, risky), sc in zip(self.processes, self.process_scatter, strict=True):
                    vals, mask = g.values(wc)
                    ok = _bn(mask, b_n, g.n)
                    outs = [_bn(fn(vals), b_n, g.n) for _, fn in changes]
                    if risky:
                        for v in outs:
                            ok = np.logical_and(ok, np.isfinite(v))
                    if outs:
                        delta += np.concatenate([np.where(ok, v, 0.0) for v in outs], axis=1) @ sc
                w_next = wc + delta * dt
                # bookkeeping for the live candidates
                a = alive
                every = bool(a.all())
                if every:
                    total = total + util.sum(axis=1)
                    neg = util < 0.0
                    steps = np.full_like(steps, t + 1)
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
                done = ~(pending if focus is None else pending[:, focus]).any(axis=1)
                stop = np.logical_and(a, done) if stop_on_goals else np.zeros_like(a)
                if every:
                    final_w, final_paid = w_next, paid
                else:
                    final_w = final_w.copy()
                    final_w[a] = w_next[a]
                    final_paid = final_paid.copy()
                    final_paid[:, a] = paid[:, a]
                alive = np.logical_and(alive, ~stop)
                w = w_next
                if not alive.any():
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
        }

    def _all_grounded(self) -> list[Grounded]:
        out = [r.g for grp in self.groups for r in grp.rules]
        out += [m.g for m in self.motives]
        out += [g for g, *_ in self.skills]
        out += [g for g, *_ in self.processes]
        return out

    def _infer(self, w: Arr) -> None:
        b_n = w.shape[0]
        thr = self.threshold
        for grp in self.groups:
            if not grp.needed:
                continue
            vs, oks, attr_vals = [], [], []
            for r in grp.rules:
                vals, mask = r.g.values(w)
                v = _bn(r.veracity(vals), b_n, r.g.n)
                ok = _bn(_checked(mask, v, r.risky), b_n, r.g.n)
                hv = []
                for _, fn in r.attrs:
                    x = _bn(fn(vals), b_n, r.g.n)
                    ok = _checked(ok, x, r.risky)
                    hv.append(x)
                vs.append(np.minimum(np.maximum(v, 0.0), 1.0))
                oks.append(ok)
                attr_vals.append(dict(zip([a for a, _ in r.attrs], hv, strict=True)))
            v = np.concatenate(vs, axis=1) if len(vs) > 1 else vs[0]
            ok = np.concatenate(oks, axis=1) if len(oks) > 1 else oks[0]
            scored = np.where(ok, v, -1.0)  # -1: no match gives the instance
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
            if grp.need_ver:
                w[:, grp.ver_cols] = np.maximum(top, 0.0)  # an instance no match gives has veracity 0
            if grp.need_held:
                w[:, grp.held_cols] = top >= thr
            for a, acols in grp.num_attrs:
                if acols[0] not in self.needed:
                    continue
                allv = (
                    np.concatenate([d[a] for d in attr_vals], axis=1)
                    if len(attr_vals) > 1
                    else attr_vals[0][a]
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


class BatchEvaluator:
    """Evaluate candidate plans in one numpy batch; the interpreter for what does not ground."""

    def __init__(self, interpreter: Interpreter) -> None:
        self.interpreter = interpreter
        self.fallback = InterpreterEvaluator(interpreter)
        self.fallbacks = 0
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
    ) -> list[Rollout]:
        if not plans:
            return []
        union = list(dict.fromkeys(i for p in plans for i in p))
        try:
            sim = BatchSimulator(self.interpreter, percepts, union)
        except GroundingError as exc:
            self.fallbacks += 1
            self.last_unsupported = str(exc)
            return self.fallback.rollouts(percepts, ledger, plans, horizon, until, budget, dt)
        index = {i: n for n, i in enumerate(sim.intentions)}
        include = np.zeros((len(plans), len(sim.intentions)))
        for b, p in enumerate(plans):
            for i in p:
                include[b, index[i]] += 1.0
        out = sim.run(include, horizon, ledger, until, dt)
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
                    "horizon" if out["alive"][b] else "goals",
                )
            )
            budget.steps += int(out["steps"][b])
            budget.sims += 1
        return rollouts
