"""One columnar step over a grounding: inference level by level, utilities, the controls of the
included intentions, predictions and the next numbers, for every row of the working array; and
what a single cycle needs to report beyond what a rollout reads (:class:`Detail`)."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from pug_agent.compiler import ir
from pug_agent.compiler.colgroup import GroupRun, full, read, scatter
from pug_agent.compiler.colinstances import best
from pug_agent.compiler.colmemory import advance, carry
from pug_agent.compiler.ground import Member
from pug_agent.frame import Arr

if TYPE_CHECKING:
    from pug_agent.compiler.colgrounding import Grounding


def run_step(g: Grounding, w: Arr, include: Arr, threshold: float, detail: Detail | None) -> Step:
    """:meth:`Grounding.step`, with numpy's floating-point errors already raising."""
    b = w.shape[0]
    codes = CodeView(g)
    for level, runs in zip(g.backend.levels, g.concepts, strict=True):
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
                    detail.failure(g, run, mem, bad, w, threshold, codes)
        for pred, (vs, oks, attrs) in per_pred.items():
            if detail is None and pred not in g.read:
                continue  # nothing reads its instances during a simulation
            inst = g.instances[pred]
            top, exists, out_attrs, choice = best(inst, vs, oks, attrs, {}, b)
            vcol, ecol, acols = g.inst_blocks[pred]
            n = inst.n
            w[:, vcol : vcol + n] = top
            w[:, ecol : ecol + n] = exists
            for name, a in zip(inst.numeric, out_attrs, strict=True):
                w[:, acols[name] : acols[name] + n] = a
            if detail is not None:
                detail.instances[pred] = (top, exists, out_attrs, choice)
    motives: dict[int, tuple[Arr, Arr, list[Arr], Arr | None]] = {}
    for run in g.motives:
        outs = run.run(w, threshold, codes)  # type: ignore[arg-type]  # the codes table is read-only here
        for mem, (values, ok, bad) in zip(run.members, outs, strict=True):
            inst = g.motive_inst[mem.rule.index]
            motives[mem.rule.index] = best(inst, [values[0]], [ok], [values[1:]], {}, b)
            if detail is not None:
                detail.failure(g, run, mem, bad, w, threshold, codes)
    # controls of the included intentions, written onto their entities
    n_int = include.shape[1]
    memory = None if g.memory is None else advance(g.memory, w, include)  # PID skills' (colmemory)
    oks = []
    ctl_parts = []
    for (run, which), lands in zip(g.skills, g.skill_outs, strict=True):
        ((values, ok, bad),) = run.run(w, threshold, codes)  # type: ignore[arg-type]  # the codes table is read-only here
        weight = include[:, which]
        ok = np.logical_and(ok, weight > 0)
        oks.append(ok)
        if detail is not None:
            (mem,) = run.members
            detail.failure(g, run, mem, bad, w, threshold, codes)
            # a value may be a view of a column of w (a variable read from an element), which the
            # controls written on below would change under the report: kept as it is now
            kept = [np.array(v) for v in values]
            detail.skills.append((run, which, kept, ok, full(1.0 - read(w, run.mismatch), b, run.n)))  # type: ignore[arg-type]  # the row of the detail is built from the same run
        for k, keep, _ in lands:
            if len(keep) == run.n:
                ctl_parts.append(np.where(ok, values[k] * weight, 0.0))
            else:
                ctl_parts.append(np.where(ok[:, keep], values[k][:, keep] * weight[:, keep], 0.0))
    if oks:
        got = np.concatenate(oks, axis=1) if len(oks) > 1 else oks[0]
        applicable = scatter(b, n_int, g.which_all, got.astype(float), g.flat(b, g.which_all, n_int)) > 0
    else:
        applicable = np.zeros((b, n_int), dtype=bool)
    # a single cycle needs sums, and next numbers, of the perceived entities' columns only
    width = g.width if detail is None else g.percept_width
    if ctl_parts:
        vals = np.concatenate(ctl_parts, axis=1) if len(ctl_parts) > 1 else ctl_parts[0]
        totals = scatter(b, width, g.ctl_all, vals, g.flat(b, g.ctl_all, width))
    else:
        totals = np.zeros((b, width))
    if g.ctl_limited is not None:  # ref.limit_controls over arrays
        cols, lo, hi = g.ctl_limited
        totals[:, cols] = np.minimum(np.maximum(totals[:, cols], lo), hi)
    wc = w
    before = None
    if len(g.ctl_written):
        if detail is not None:  # a single cycle reports the entities as they were, too
            before = (g.ctl_written, w[0, g.ctl_written].copy())
        wc[:, g.ctl_written] = totals[:, g.ctl_written]
    if memory is not None:
        assert g.memory is not None
        carry(g.memory, wc, include, *memory)
    # predictions
    chg_parts = []
    for run, per_member in zip(g.processes, g.change_outs, strict=True):
        outs_ = run.run(wc, threshold, codes)  # type: ignore[arg-type]  # the codes table is read-only here
        for mem, (values, ok, bad), per_output in zip(run.members, outs_, per_member, strict=True):
            if detail is not None:
                detail.failure(g, run, mem, bad, wc, threshold, codes)
                detail.processes.append((run, mem, values, ok))
            for v, (keep, _) in zip(values, per_output, strict=True):
                if len(keep) == run.n:  # every match lands: no need to pick
                    chg_parts.append(np.where(ok, v, 0.0))
                elif len(keep):
                    chg_parts.append(np.where(ok[:, keep], v[:, keep], 0.0))
    if chg_parts:
        vals = np.concatenate(chg_parts, axis=1) if len(chg_parts) > 1 else chg_parts[0]
        delta = scatter(b, width, g.chg_all, vals, g.flat(b, g.chg_all, width))
    else:
        delta = np.zeros((b, width))
    base = wc if width == g.width else wc[:, :width]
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
    # (b, width) control totals (a single cycle: up to the perceived entities' columns); None from
    # the generated step (npstep), which sums only the columns written onto entities, into wc
    controls: Arr | None
    before: tuple[Arr, Arr] | None = None  # a single cycle: the control columns and their values in w
    # the generated step (npstep): every motive's best utilities and existence (b, instances), the
    # motives in the grounding's motive order, side by side
    utilities: Arr | None = None
    exists: Arr | None = None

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


class CodeView(Mapping[str, int]):
    """Name constants' codes in a grounding's vocabulary, looked up as kernels ask."""

    def __init__(self, g: Grounding) -> None:
        self.g = g

    def __getitem__(self, name: str) -> int:
        return self.g.code(name)

    def __iter__(self) -> Iterator[str]:
        return iter(self.g.codes)

    def __len__(self) -> int:
        return len(self.g.codes)
