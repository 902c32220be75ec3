"""Batches of rollouts on the columnar backend: several candidate plans simulated together for
several steps on one grounding, keeping what the planners need (totals, negative utilities,
what is still pending, payments, where each plan ended)."""

from __future__ import annotations

import functools
from collections.abc import Callable, Collection, Sequence
from typing import TYPE_CHECKING, Any, Concatenate, ParamSpec, TypeVar

import numpy as np

from pug_agent.compiler.colgrounding import Grounding
from pug_agent.compiler.colgroup import WHERE, full, run_of
from pug_agent.compiler.colmemory import write_prior
from pug_agent.compiler.colstep import Step
from pug_agent.draws import CURRENT, KEYS, BatchDraws
from pug_agent.frame import Arr, Frame
from pug_agent.inference import InstanceKey
from pug_agent.motives import Ledger
from pug_agent.pid import NONE, Memory

if TYPE_CHECKING:
    from pug_agent.compiler.columnar import ColumnarBackend

P = ParamSpec("P")
R = TypeVar("R")


def _drawing(
    fn: Callable[Concatenate[ColumnarBackend, Grounding, P], R],
) -> Callable[Concatenate[ColumnarBackend, Grounding, P], R]:
    """Run ``fn`` with the grounding's draw keys set, and nominal draws unless it sets others, for
    knowledge that draws (pug_agent.draws); as it is for knowledge that does not."""

    @functools.wraps(fn)
    def run(backend: ColumnarBackend, g: Grounding, *args: P.args, **kwargs: P.kwargs) -> R:
        if not backend.program.stochastic:
            return fn(backend, g, *args, **kwargs)
        keys, current = KEYS.set(g.key_table()), CURRENT.set(None)
        try:
            return fn(backend, g, *args, **kwargs)
        finally:
            CURRENT.reset(current)
            KEYS.reset(keys)

    return run


@_drawing
def rollouts(
    backend: ColumnarBackend,
    g: Grounding,
    include: Arr,
    horizon: int,
    ledger: Ledger,
    until: Collection[InstanceKey] | None,
    threshold: float,
    dt: float = 1.0,
    give_up: Sequence[tuple[InstanceKey, float] | None] | None = None,
    stop_on_goals: bool = True,
    memory: Memory | None = None,
    draws: tuple[int, Arr] | None = None,
) -> dict[str, Any]:
    """Simulate ``include.shape[0]`` plans (which intentions, how many times) together, the
    intentions of PID skills starting from ``memory`` (each row carries its own from step to step
    in its working array: colmemory).  With ``draws`` (a seed, and the sample each row is of), the
    knowledge's random draws are sampled, step ``t`` drawing as cycle ``t``; else nominal."""
    b = include.shape[0]
    nk = len(g.ukeys)
    uindex = {k: i for i, k in enumerate(g.ukeys)}
    mo = _motive_columns(backend, g)
    paid = np.zeros((b, mo.width), dtype=bool)  # every motive's instances side by side
    for mi, cols in mo.cols.items():
        paid[:, cols] = [(mi, (g.motive_inst[mi].pred, i)) in ledger.paid for i in g.motive_inst[mi].ids]
    focus = (
        None if until is None else np.array([uindex.get(k, -1) for k in until if k in uindex], dtype=np.int64)
    )
    cut_k = np.full(b, -1, dtype=np.int64)
    cut_floor = np.zeros(b)
    if give_up is not None:
        for i, cut in enumerate(give_up):
            if cut is not None and cut[0] in uindex:
                cut_k[i], cut_floor[i] = uindex[cut[0]], cut[1]
    cutting = bool((cut_k >= 0).any())
    unpaid = ~paid & mo.achieving  # the achievements still to pay, the rest of paid kept as it is
    kept_paid = paid & ~mo.achieving
    # column-major: a step reads and writes blocks of columns, each one piece of memory so
    w = np.broadcast_to(g.initial, (b, g.width)).copy(order="F")
    write_prior(g.memory, w, g.intentions, memory or NONE)
    total = np.zeros(b)
    steps = np.zeros(b, dtype=np.int64)
    neg_first = np.full((b, nk), -1, dtype=np.int64)
    neg_total = np.zeros((b, nk))
    applicable = np.zeros((b, include.shape[1]), dtype=bool)
    pending_end = np.zeros((b, nk), dtype=bool)
    alive = np.ones(b, dtype=bool)
    gave_up = np.zeros(b, dtype=bool)
    final_w = w.copy()
    final_paid = paid.copy()
    _, step, prepare = g.fused()
    scale = dt != 1.0 and mo.upkeep
    everyone = True
    ran = 0
    # what is still pending is made of the achievements waiting (each step's) only where it is
    # read: the rows that end, and the end; whether a goal is left is read off them directly
    waiting: Arr | None = None
    kept_exists: Arr | None = None  # the last step's existence of the motives' instances, and
    upkept: Arr | None = None  # where an upkeep motive's instance exists, made from it
    left_cols = mo.left(focus)
    with np.errstate(over="raise", invalid="raise", divide="raise", under="ignore"):
        given = prepare(w, include, b)
        for t in range(horizon):
            if draws is not None:
                CURRENT.set(BatchDraws(draws[0], draws[1], t))  # reset by the caller
            st = step(w, include, threshold, b, given)
            u, exists = (st.utilities, st.exists) if st.utilities is not None else mo.of(st, b)
            assert exists is not None
            # an achievement pays once, when it first rates its instance nonzero; an upkeep
            # motive every step its instance exists (times dt)
            if mo.achieves:
                fresh = exists & unpaid
                pays = fresh & (u != _ZERO)
                waiting = fresh ^ pays
                unpaid = unpaid ^ pays  # pays only where unpaid
                if mo.upkeep:
                    if exists is not kept_exists:  # the generated step's is the same at every step
                        kept_exists, upkept = exists, exists & mo.upkeep_cols
                    take = pays | upkept
                else:
                    take = pays
            else:
                take = exists
            gain = WHERE(take, np.where(mo.achieving, u, u * dt) if scale else u, _ZERO)
            util = mo.utilities(gain, b, nk)
            nxt = st.next if dt == 1.0 else st.wc + (st.next - st.wc) * dt
            if everyone:  # no row has stopped yet
                applicable |= st.applicable
                total += _SUM(util, 1)  # util.sum(axis=1), without its Python wrapper
                neg = util < _ZERO
            else:
                applicable |= st.applicable & alive[:, None]
                total = np.where(alive, total + util.sum(axis=1), total)
                neg = (util < 0.0) & alive[:, None]
            if _ANY(neg, None):
                neg_total += np.where(neg, util, 0.0)
                neg_first = np.where(neg & (neg_first < 0), t, neg_first)
            stop: Arr | None = None
            if stop_on_goals:  # none of the goals' achievements waiting
                stop = (
                    np.ones(b, dtype=bool)
                    if waiting is None or left_cols is None
                    else np.logical_not(_ANY(waiting if left_cols is ALL else waiting[:, left_cols], 1))
                )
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
                    pending_end[rows] = mo.pending(waiting, b, nk)[rows]
                    final_paid[rows] = ~unpaid[rows] & mo.achieving | kept_paid[rows]
                    alive = alive & ~stop
                    everyone = False
                    if not alive.any():
                        break
    if ran and alive.any():  # the rows that ran to the horizon
        rows = np.flatnonzero(alive)
        final_w[rows] = w[rows]
        steps[rows] = ran
        pending_end[rows] = mo.pending(waiting, b, nk)[rows]
        final_paid[rows] = ~unpaid[rows] & mo.achieving | kept_paid[rows]
    return {
        "total": total,
        "steps": steps,
        "neg_first": neg_first,
        "neg_total": neg_total,
        "applicable": applicable,
        "pending": pending_end,
        "final_w": final_w,
        "paid": {mi: final_paid[:, cols] for mi, cols in mo.cols.items()},
        "alive": alive,
        "gave_up": gave_up,
    }


class _Motives:
    """Every motive's instances side by side (the columns of ``Step.utilities``), in the
    grounding's motive order, and how they land on the utility instances (``Grounding.ukeys``)."""

    def __init__(self, backend: ColumnarBackend, g: Grounding) -> None:
        from pug_agent.compiler.npstep import distinct_runs

        achievement = {r.index: r.achievement for r in backend.program.motives}
        self.cols: dict[int, slice] = {}
        at = 0
        for mi in g.motive_order:
            n = len(g.ukey_of[mi])
            self.cols[mi] = slice(at, at + n)
            at += n
        self.width = at
        self.order = list(g.motive_order)
        self.achieving = np.zeros(at, dtype=bool)
        for mi, cols in self.cols.items():
            self.achieving[cols] = achievement[mi]
        self.upkeep_cols = ~self.achieving
        self.achieves = bool(self.achieving.any())
        self.upkeep = bool(self.upkeep_cols.any())
        keys = np.concatenate([g.ukey_of[mi] for mi in g.motive_order]) if at else np.zeros(0, dtype=np.int64)
        # runs of columns whose instances are distinct, each added at once in motive order
        self.runs = [(_slice_of(r), _slice_of(keys[r])) for r in distinct_runs(keys)]
        self.keys = keys
        # the first run lands on every utility instance in order: its sums are its values + 0.0
        self.first_whole = bool(self.runs) and (
            isinstance(self.runs[0][1], slice) and self.runs[0][1] == slice(0, len(g.ukeys))
        )

    def utilities(self, gain: Arr, b: int, nk: int) -> Arr:
        """(b, utility instances): the sums of each's motives' ``gain``, from +0.0 in motive order."""
        runs = self.runs
        if self.first_whole:
            util = gain[:, runs[0][0]] + _ZERO
            runs = runs[1:]
        else:
            util = np.zeros((b, nk))
        for at, keys in runs:  # the motives' instances onto their utility instances, in order
            if keys.__class__ is slice:  # a view: added where it is
                view = util[:, keys]
                view += gain[:, at]
            else:
                util[:, keys] += gain[:, at]
        return util

    def pending(self, waiting: Arr | None, b: int, nk: int) -> Arr:
        """(b, utility instances): whether some achievement of each is still to pay, from what
        ``waiting`` (a step's) says per motive instance (none without)."""
        out = np.zeros((b, nk), dtype=bool)
        if waiting is not None:
            for at, keys in self.runs:
                out[:, keys] |= waiting[:, at]
        return out

    def left(self, focus: Arr | None) -> Arr | slice | None:
        """The motive instances whose utility instances are the goals (``focus``; every one, ALL,
        when None), or None when there are none."""
        if focus is None:
            return ALL if self.width else None
        cols = np.flatnonzero(np.isin(self.keys, focus))
        return cols if len(cols) else None

    def of(self, st: Step, b: int) -> tuple[Arr, Arr]:
        """The utilities and existence of a step the general path made (``Step.motives``)."""
        if not self.order:
            return np.zeros((b, 0)), np.zeros((b, 0), dtype=bool)
        us, es = [], []
        for mi in self.order:
            n = self.cols[mi].stop - self.cols[mi].start
            u, exists, _, _ = st.motives[mi]
            us.append(full(u, b, n))
            es.append(full(exists, b, n))
        return np.concatenate(us, axis=1), np.concatenate(es, axis=1)


_ZERO = np.array(0.0)  # a numpy operand, which costs less than a Python float in an operation
ALL = slice(None)
# the functions themselves, without the Python wrappers of ndarray.sum and .any (and colgroup.WHERE)
_SUM = np.add.reduce
_ANY = np.logical_or.reduce


def _slice_of(idx: Arr) -> Any:
    """``idx`` as a slice when it is a run of columns, else itself."""
    run = run_of(idx)
    return idx if run is None else run


def _motive_columns(backend: ColumnarBackend, g: Grounding) -> _Motives:
    got = g.rollout_motives
    if not isinstance(got, _Motives):
        got = g.rollout_motives = _Motives(backend, g)
    return got


def percepts_at(g: Grounding, row: Arr) -> Frame:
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
