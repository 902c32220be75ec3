"""The memory of PID skills on a grounding: the columns of the working array that hold it, and
the step's part in it (:mod:`pug_agent.pid` says what it means; the reference computes it with
:func:`pug_agent.compiler.reference.remember`).

For the intentions of skills that remember (their ``:control`` uses ``$mismatch-integral`` or
``$mismatch-rate``), ``W`` has five blocks of one column per intention: the *prior* track (the
integral, the mismatch and whether there was a previous cycle) and this step's integral and rate.
A step reads the prior blocks and the target's veracity, writes this step's blocks before the
skills read them (like an instance block: made again from the same prior when a step starts
over), and, once the controls are summed, writes the track into the prior blocks of the next
numbers for the rows whose plan includes the intention.  So a rollout carries the memory of
each candidate from step to step in its working array, and a single cycle reads it from there.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from pug_agent.compiler import reference as ref
from pug_agent.compiler.colgroup import GroupRun, gather_spec
from pug_agent.compiler.ground import Layout, id_keys
from pug_agent.frame import Arr
from pug_agent.pid import Memory, Track
from pug_agent.skills import Intention

if TYPE_CHECKING:
    from pug_agent.compiler.colgrounding import Grounding


@dataclass
class MemoryBlocks:
    positions: Arr  # (k,) the index among the grounding's intentions of each that remembers
    index: dict[int, int]  # intention index -> its place among those
    target: Arr  # (k,) the column of each one's target veracity (Layout.ZERO: no such instance)
    limit: Arr  # (k,) each one's :integral-limit (inf without)
    prior_integral: int  # block starts
    prior_mismatch: int
    prior_seen: int  # 1.0 when the intention had a cycle before, else 0.0
    integral: int
    rate: int

    @property
    def k(self) -> int:
        return len(self.positions)


def memory_blocks(g: Grounding) -> MemoryBlocks | None:
    """The memory columns of ``g``'s intentions that remember (None: no intention does)."""
    program = g.backend.program
    mine = [n for n, it in enumerate(g.intentions) if program.skills[it.skill].remembers]
    if not mine:
        return None
    targets, limits = [], []
    for n in mine:
        it = g.intentions[n]
        rule = program.skills[it.skill]
        targets.append(_target_column(g, rule, it))
        limits.append(rule.integral_limit)
    k = len(mine)
    layout = g.layout
    starts = [layout.block(np.zeros(k)) for _ in range(5)]
    return MemoryBlocks(
        np.array(mine, dtype=np.int64),
        {n: i for i, n in enumerate(mine)},
        np.array(targets, dtype=np.int64),
        np.array(limits, dtype=float),
        *starts,
    )


def _target_column(g: Grounding, rule: Any, it: Intention) -> int:
    """The column of the veracity of the instance the intention's arguments name as its target."""
    target = rule.target
    env: list[Any] = [None] * len(rule.slots)
    for slot, value in zip(rule.args, it.args, strict=True):
        env[slot] = value
    ident = ref.make_id(target.id, env, target.span)
    inst = g.instances.get(target.type)
    if inst is None or inst.source is None:
        return Layout.ZERO
    find = g.vocab.find
    if isinstance(ident, tuple):
        keys = id_keys([np.array([find(p)], dtype=np.int64) for p in ident])
        rows = inst.source.row_of(keys, len(ident))
    else:
        rows = inst.source.row_of(np.array([find(ident)], dtype=np.int64), 0)
    return Layout.ZERO if rows[0] < 0 else inst.source.veracity + int(rows[0])


def gathers(mb: MemoryBlocks, run: GroupRun, which: Arr) -> None:
    """Where a remembering skill's matches read their intention's integral and rate."""
    at = np.array([mb.index[int(n)] for n in which], dtype=np.int64)
    run.integral = gather_spec(mb.integral + at)
    run.rate = gather_spec(mb.rate + at)


def advance(mb: MemoryBlocks, w: Arr, include: Arr) -> tuple[Arr, Arr]:
    """This step's integral and rate (as :func:`pug_agent.pid.advance`), written into ``w``; the
    integral and the mismatch, for :func:`carry`."""
    k = mb.k
    e = 1.0 - w[:, mb.target]
    seen = w[:, mb.prior_seen : mb.prior_seen + k] > 0.5
    integral = np.minimum(np.where(seen, w[:, mb.prior_integral : mb.prior_integral + k], 0.0) + e, mb.limit)
    w[:, mb.integral : mb.integral + k] = integral
    w[:, mb.rate : mb.rate + k] = np.where(seen, e - w[:, mb.prior_mismatch : mb.prior_mismatch + k], 0.0)
    return integral, e


def carry(mb: MemoryBlocks, wc: Arr, include: Arr, integral: Arr, e: Arr) -> None:
    """The track into the prior blocks of ``wc`` (the next numbers start from it), for the rows
    whose plan includes the intention; the others keep theirs."""
    k = mb.k
    inc = include[:, mb.positions] > 0
    pi, pm, ps = (slice(s, s + k) for s in (mb.prior_integral, mb.prior_mismatch, mb.prior_seen))
    wc[:, pi] = np.where(inc, integral, wc[:, pi])
    wc[:, pm] = np.where(inc, e, wc[:, pm])
    wc[:, ps] = np.where(inc, 1.0, wc[:, ps])


def write_prior(mb: MemoryBlocks | None, w: Arr, intentions: Sequence[Intention], memory: Memory) -> None:
    """The memory of the previous cycle into the prior blocks of every row of ``w``."""
    if mb is None:
        return
    for i, n in enumerate(mb.positions.tolist()):
        track = memory.get(intentions[n])
        w[..., mb.prior_integral + i] = 0.0 if track is None else track.integral
        w[..., mb.prior_mismatch + i] = 0.0 if track is None else track.mismatch
        w[..., mb.prior_seen + i] = 0.0 if track is None else 1.0


def tracks(mb: MemoryBlocks | None, row: Arr) -> dict[int, Track]:
    """Each remembering intention's track of the step that left ``row`` (by intention index)."""
    if mb is None:
        return {}
    return {
        int(n): Track(float(row[mb.integral + i]), float(row[mb.prior_mismatch + i]), float(row[mb.rate + i]))
        for i, n in enumerate(mb.positions.tolist())
    }
