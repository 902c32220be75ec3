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
from collections.abc import Collection, Sequence
from typing import Any

import numpy as np

from pug_agent.compiler import ir
from pug_agent.compiler import reference as ref
from pug_agent.compiler.codegen import Namespace
from pug_agent.compiler.colgrounding import Grounding
from pug_agent.compiler.colmemory import write_prior
from pug_agent.compiler.colreport import Report
from pug_agent.compiler.colrollouts import percepts_at, rollouts
from pug_agent.compiler.colstep import Detail
from pug_agent.compiler.ground import Unsupported
from pug_agent.compiler.npcode import Kernel, KernelMember, kernel
from pug_agent.compiler.scalar import _groups, _levels
from pug_agent.draws import KEYS
from pug_agent.frame import Arr, Frame, Table
from pug_agent.inference import InstanceKey
from pug_agent.memory import Entity
from pug_agent.motives import Ledger
from pug_agent.pid import NONE, Memory
from pug_agent.results import CycleResult
from pug_agent.skills import Intention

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
        self._cuts: dict[tuple[int, int], ir.Rule] = {}  # (id of a rule of the program, k) -> the rule cut
        self._groundings: dict[object, Grounding] = {}
        self._by_entities: dict[object, Grounding] = {}  # by what the entities are (_same_entities)

    def cut(self, rule: ir.Rule, k: int) -> ir.Rule:
        """``rule`` cut after its element ``k``, without its values (what a single cycle checks the
        steps after element ``k`` with: :meth:`Grounding._checks`), made once: a kernel is kept by
        the identity of its rules, so each must live as long as the backend (a rule made anew for
        each grounding could take the place in memory of one gone, and its kernel)."""
        key = (id(rule), k)  # the program's rules live as long as the backend
        got = self._cuts.get(key)
        if got is None:
            matches = rule.join.matches
            got = self._cuts[key] = dataclasses.replace(
                rule,
                join=ir.Join(rule.join.before, matches[: k + 1], rule.join.after[: k + 1]),
                head=None,
                value=None,
                outputs=(),
                target=None,
                mismatch=None,
                integral=None,
                rate=None,
            )
        return got

    def kernel_for(self, rules: list[ir.Rule], members: list[KernelMember]) -> Kernel:
        key = tuple(
            (
                id(m.rule),  # a rule of the program, or one of its cuts (self.cut): alive as long as self
                tuple(sorted(m.kinds.items())),
                tuple(sorted(m.places.items())),
                m.masked,
                tuple(w for w, _ in m.outputs),
            )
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
        # for a simulation, the same entities and names in new objects (as each call of a planner
        # on new percepts has them): the grounding of the first, its numbers these (and its
        # generated code kept)
        same = _same_entities(frame, intentions, steps) if steps else None
        got = self._by_entities.get(same) if steps else None
        if got is not None:
            again = got.again(_renumbered(got.frame, frame))
            if again is not None:
                return again
        g = Grounding(self, frame, intentions, steps=steps)
        if len(self._groundings) >= 8:
            self._groundings.clear()
        if len(self._by_entities) >= 8:
            self._by_entities.clear()
        self._groundings[key] = g
        if steps:
            self._by_entities[same] = g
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
        memory: Memory | None = None,
    ) -> CycleResult:
        ref.check_intentions(self.program, intentions)
        ledger = ledger or Ledger()
        g = self.ground(percepts, intentions, steps=False)
        include = np.ones((1, len(g.intentions)))
        detail = Detail()
        w = g.initial[None, :] if g.owns_initial else g.initial[None, :].copy()
        write_prior(g.memory, w, g.intentions, memory or NONE)
        token = KEYS.set(g.key_table()) if self.program.stochastic else None  # (the draws: the caller's)
        try:
            st = g.step(w, include, threshold, detail)
            return Report(g, st, detail, ledger, threshold, record).result()
        finally:
            if token is not None:
                KEYS.reset(token)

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
        memory: Memory | None = None,
        draws: tuple[int, Arr] | None = None,
    ) -> dict[str, Any]:
        """Simulate ``include.shape[0]`` plans (which intentions, how many times) together
        (:func:`pug_agent.compiler.colrollouts.rollouts`), PID skills' intentions starting from
        ``memory``; ``draws`` (seed, the sample of each row): sampled, else nominal."""
        return rollouts(
            self, g, include, horizon, ledger, until, threshold, dt, give_up, stop_on_goals, memory, draws
        )

    def percepts_at(self, g: Grounding, row: Arr) -> Frame:
        """The percepts with the numbers of one row of the working array (controls written on)."""
        return percepts_at(g, row)


def _same_entities(frame: Frame, intentions: Sequence[Intention], steps: bool) -> object:
    """What a grounding depends on besides numbers: the entities (types, ids, order), their
    names and which attributes hold numbers, the intentions."""
    values = frame.vocab.values

    def names(codes: Arr) -> tuple[object, ...]:
        return tuple(values[c] if c >= 0 else None for c in codes.tolist())

    tables = tuple(
        (
            t,
            tuple(tb.ids),
            tuple((a, names(codes)) for a, codes in tb.names.items()),
            tuple(tb.numbers),
            tb.veracity is None,
        )
        for t, tb in frame.tables.items()
    )
    return (tables, tuple(frame.order), tuple(intentions), steps)


def _renumbered(mine: Frame, other: Frame) -> Frame:
    """``mine`` (its ids and names, the same as ``other``'s) with ``other``'s numbers and veracities."""
    tables = {}
    for t, tb in mine.tables.items():
        new = other.tables[t]
        tables[t] = Table(tb.type, tb.ids, tb.id_codes, new.numbers, tb.names, new.veracity)
    return Frame(tables, mine.order, mine.vocab)
