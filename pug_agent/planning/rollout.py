"""Rollouts: what the planners need to know about a simulated candidate plan.

An :class:`Evaluator` simulates many candidate plans from one starting point
and summarises each as a :class:`Rollout`.  :class:`InterpreterEvaluator` runs
the scalar backend through :func:`pug_agent.simulation.simulate`, one plan
after another; :class:`BatchEvaluator` grounds the candidates of a call (or of
every round of a planning call, see :meth:`BatchEvaluator.prepare`) once, and
simulates them together on the columnar backend
(:mod:`pug_agent.compiler.columnar`), or for smaller calls one after another
as generated scalar rollouts (:mod:`pug_agent.compiler.pyrollout`); it uses
the first for knowledge the columnar backend does not run, and for plans with
composite skills (their parts under way change from step to step).
"""

from __future__ import annotations

import math
import time
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from pug_agent.compiler import pyrollout
from pug_agent.compiler.colgrounding import Grounding
from pug_agent.compiler.colmemory import tracks
from pug_agent.compiler.ground import Unsupported
from pug_agent.cycle import Interpreter, columnar_backend
from pug_agent.hierarchy import Stage, has_composites, stages
from pug_agent.inference import InstanceKey
from pug_agent.memory import Entity
from pug_agent.motives import Ledger
from pug_agent.pid import Memory
from pug_agent.planning.trace import Sampled
from pug_agent.simulation import Trajectory, simulate
from pug_agent.skills import Intention

Plan = tuple[Intention, ...]


@dataclass
class Rollout:
    plan: Plan
    utility: float
    steps: int
    negative: dict[InstanceKey, tuple[int, float]]  # instance -> (first negative step, its total)
    pending: set[InstanceKey]  # achievement instances still unpaid at the end
    applicable: set[Intention]  # intentions that applied on some step
    final_percepts: Sequence[Entity]
    final_ledger: Ledger
    stopped: str
    final_memory: Memory = field(default_factory=dict)  # what PID skills' intentions carry on
    # knowledge that draws: the utility of each sampled simulation (``utility`` is their risk
    # measure, the rest is the nominal simulation's; see sampled_rollouts)
    samples: tuple[float, ...] = ()
    nominal: float = 0.0  # with samples: the nominal simulation's utility
    stages: tuple[Stage, ...] = ()  # the parts of its composite intentions along the way
    # with samples: per instance of ``negative``, how many of them gave it negative utility
    negative_in: dict[InstanceKey, int] = field(default_factory=dict)

    def score(self) -> tuple[float, int]:
        """Higher is better: utility first, then fewer steps."""
        return (round(self.utility, 9), -self.steps)

    def clear_of(self, key: InstanceKey) -> float:
        """The share of its simulations without negative utility for ``key``: 1 or 0 for one that
        was not sampled, else the share of its samples."""
        if not self.samples:
            return 0.0 if key in self.negative else 1.0
        return 1.0 - self.negative_in.get(key, 0) / len(self.samples)


@dataclass
class Budget:
    """Bounds on a planning run: wall-clock seconds (from creation, or :meth:`start`) and simulated steps."""

    seconds: float
    max_steps: int
    started: float = field(default_factory=time.perf_counter)
    steps: int = 0
    sims: int = 0
    exhausted: str = ""

    def start(self) -> Budget:
        self.started = time.perf_counter()
        return self

    def elapsed(self) -> float:
        return time.perf_counter() - self.started

    def spent(self) -> bool:
        if self.exhausted:
            return True
        if self.steps >= self.max_steps:
            self.exhausted = f"simulated-step limit ({self.max_steps}) reached"
        elif self.elapsed() >= self.seconds:
            self.exhausted = f"time limit ({self.seconds:g} s) reached"
        return bool(self.exhausted)


class Evaluator(Protocol):
    interpreter: Interpreter

    def prepare(self, percepts: Sequence[Entity], intentions: Sequence[Intention]) -> None:
        """The intentions the plans of the calls to come from ``percepts`` will mostly be made of
        (a hint: a plan may hold others)."""
        ...

    def rollouts(
        self,
        percepts: Sequence[Entity],
        ledger: Ledger,
        plans: Sequence[Plan],
        horizon: int,
        until: Collection[InstanceKey] | None,
        budget: Budget,
        dt: float = 1.0,
        give_up: Sequence[tuple[InstanceKey, float] | None] | None = None,
        memory: Memory | None = None,
        draws: tuple[int, Sequence[int]] | None = None,
    ) -> list[Rollout]:
        """Simulate each plan; ``give_up[b]`` and ``memory`` (what PID skills' intentions carry
        into the first step) as in :func:`pug_agent.simulation.simulate`; ``draws``, for knowledge
        that draws: (a seed, the sample each plan is simulated as), else nominal."""
        ...


RISKS = ("expected", "cvar")


@dataclass(frozen=True)
class Sampling:
    """How a candidate is scored when the knowledge draws random numbers (:mod:`pug_agent.draws`):
    simulated ``samples`` times (samples 0 to K-1 of ``seed``), besides once with nominal draws, and
    scored by the ``risk`` measure of the sampled utilities: ``expected``, their mean, or ``cvar``,
    the mean of the worst ``tail`` of them (at least one).  ``samples`` 0: the nominal simulation
    only, as for knowledge without draws (a deterministic planner, which sees no spread)."""

    samples: int = 16
    seed: int = 0
    risk: str = "expected"
    tail: float = 0.1

    def __post_init__(self) -> None:
        if self.samples < 0:
            raise ValueError(f"samples must be 0 or more, got {self.samples}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or not 0 <= self.seed < 2**64:
            raise ValueError(f"seed must be an integer from 0 to 2**64-1, got {self.seed!r}")
        if self.risk not in RISKS:
            raise ValueError(f"risk is one of {', '.join(RISKS)}, got {self.risk!r}")
        if not 0.0 < self.tail <= 1.0:
            raise ValueError(f"tail must be within (0, 1], got {self.tail}")

    def explain(self, ro: Rollout) -> Sampled | None:
        """What a rollout's utility measures, for the planning trace (None: it was not sampled)."""
        if not ro.samples:
            return None
        return Sampled(ro.samples, self.risk, self.tail, ro.nominal)

    def score(self, utilities: Sequence[float]) -> float:
        """The risk measure of sampled utilities."""
        if self.risk == "expected":
            return sum(utilities) / len(utilities)
        worst = sorted(utilities)[: max(1, math.ceil(self.tail * len(utilities) - 1e-9))]
        return sum(worst) / len(worst)


def sampled_rollouts(
    evaluator: Evaluator,
    sampling: Sampling,
    percepts: Sequence[Entity],
    ledger: Ledger,
    plans: Sequence[Plan],
    horizon: int,
    until: Collection[InstanceKey] | None,
    budget: Budget,
    dt: float = 1.0,
    give_up: Sequence[tuple[InstanceKey, float] | None] | None = None,
    memory: Memory | None = None,
) -> list[Rollout]:
    """``evaluator.rollouts`` for knowledge without draws.  For knowledge that draws, each plan is
    simulated with nominal draws (its path: final percepts, pending goals, the steps) and
    ``sampling.samples`` times sampled; its utility is the samples' risk measure, its negative
    utilities per instance are the samples' mean (so that repairs aim at what the samples meet,
    a near miss the nominal path only grazes), and an intention applies when it applies in any
    of them (the planner drops the intentions that never apply; and a repair removes an instance
    in the share of the samples without its negative utility, :meth:`Rollout.clear_of`).  Nothing
    gives up early: a truncated sample would bias the measure.  With ``sampling.samples`` 0 every
    plan is simulated nominally, once, as for knowledge without draws."""
    if not evaluator.interpreter.program.stochastic or sampling.samples == 0:
        return evaluator.rollouts(percepts, ledger, plans, horizon, until, budget, dt, give_up, memory=memory)
    nominal = evaluator.rollouts(percepts, ledger, plans, horizon, until, budget, dt, None, memory=memory)
    k = sampling.samples
    every = evaluator.rollouts(
        percepts, ledger, [ro.plan for ro in nominal for _ in range(k)], horizon, until, budget, dt, None,
        memory=memory, draws=(sampling.seed, [s for _ in nominal for s in range(k)]),
    )  # fmt: skip
    for n, ro in enumerate(nominal):
        runs = every[n * k : (n + 1) * k]
        negative: dict[InstanceKey, tuple[int, float]] = {}
        negative_in: dict[InstanceKey, int] = {}
        for r in runs:
            for key, (first, total) in r.negative.items():
                was_first, was_total = negative.get(key, (first, 0.0))
                negative[key] = (min(first, was_first), was_total + total / len(runs))
                negative_in[key] = negative_in.get(key, 0) + 1
            ro.applicable |= r.applicable  # one that applies in some sample does not change nothing
        ro.samples = tuple(r.utility for r in runs)
        ro.nominal = ro.utility
        ro.utility = sampling.score(ro.samples)
        ro.negative = negative
        ro.negative_in = negative_in
    return nominal


def summary(plan: Plan, t: Trajectory, budget: Budget) -> Rollout:
    """A simulated plan as a rollout (its steps counted in ``budget``)."""
    negative: dict[InstanceKey, tuple[int, float]] = {}
    for s in t.steps:
        for key, u in s.utilities.items():
            if u < 0.0:
                first, tot = negative.get(key, (s.index, 0.0))
                negative[key] = (first, tot + u)
    last = t.steps[-1].result if t.steps else None
    pending = {e.key for e in last.utilities.values() if e.pending_achievement} if last else set()
    budget.steps += len(t.steps)
    budget.sims += 1
    return Rollout(
        plan,
        t.total_utility,
        len(t.steps),
        negative,
        pending,
        t.applicable(),
        t.final_percepts,
        t.final_ledger,
        t.stopped,
        t.final_memory,
        stages=stages([s.result.intentions for s in t.steps]),
    )


class InterpreterEvaluator:
    """Simulate each plan on the interpreter (its scalar backend), one after another."""

    def __init__(self, interpreter: Interpreter) -> None:
        self.interpreter = interpreter

    def prepare(self, percepts: Sequence[Entity], intentions: Sequence[Intention]) -> None:
        del percepts, intentions  # one plan after another: nothing to make ahead

    def rollouts(
        self,
        percepts: Sequence[Entity],
        ledger: Ledger,
        plans: Sequence[Plan],
        horizon: int,
        until: Collection[InstanceKey] | None,
        budget: Budget,
        dt: float = 1.0,
        give_up: Sequence[tuple[InstanceKey, float] | None] | None = None,
        memory: Memory | None = None,
        draws: tuple[int, Sequence[int]] | None = None,
    ) -> list[Rollout]:
        out = []
        for n, plan in enumerate(plans):
            cut = give_up[n] if give_up is not None else None
            seed, sample = (None, 0) if draws is None else (draws[0], draws[1][n])
            t = simulate(
                self.interpreter, percepts, plan, horizon, ledger,
                until=until, dt=dt, give_up=cut, memory=memory, seed=seed, sample=sample,
            )  # fmt: skip
            out.append(summary(plan, t, budget))
        return out


# A columnar batch step costs about the same whatever the batch size, up to a few hundred plans; a
# generated scalar rollout costs about half a microsecond per percept per step; and a batch runs
# until its longest candidate stops: with fewer than this many candidates x percepts, generated
# rollouts one plan after another are as fast or faster (bench/planning.py, section 5: a planner's
# own rounds on the scenes of its section 3 cross over at about 550 to 600).
MIN_BATCH = 576
# Knowledge and percepts with more matches than pyrollout.MAX_MATCHES cost more to write out as a
# rollout function than a planner's call simulates: below this many candidates x percepts they go
# to the scalar backend, from it to a columnar batch (as a batch step costs about three or four
# scalar cycles of a small scene).
SCALAR_BELOW = 32


class BatchEvaluator:
    """Evaluate candidate plans together on the columnar backend; the scalar one when that does
    not run the knowledge, or for calls of fewer than ``min_batch`` candidates x percepts."""

    def __init__(self, interpreter: Interpreter, min_batch: int = MIN_BATCH) -> None:
        self.interpreter = interpreter
        self.backend = columnar_backend(interpreter.kb)
        self.fallback = InterpreterEvaluator(interpreter)
        self.min_batch = min_batch
        self.fallbacks = 0  # calls the columnar backend could not run
        self.composite = 0  # calls with composite skills: simulated on the scalar backend
        self.small = 0  # calls too small to batch: each plan a generated scalar rollout
        self.careful = 0  # plans whose generated rollout raised: simulated on the columnar backend
        self.last_unsupported = ""
        # the percepts of the calls to come, the intentions to ground with, and that grounding
        self._pool: tuple[Sequence[Entity], list[Intention], Grounding | None] | None = None
        self.groundings = 0  # groundings made

    def prepare(self, percepts: Sequence[Entity], intentions: Sequence[Intention]) -> None:
        """Ground the calls from ``percepts`` with ``intentions`` (and what their plans add), once:
        rounds of one planning call then share one grounding and its generated code."""
        self._pool = (percepts, list(dict.fromkeys(intentions)), None)

    def _ground(
        self, percepts: Sequence[Entity], union: list[Intention]
    ) -> tuple[Grounding, list[Intention]]:
        pool = self._pool
        if pool is not None and pool[0] is percepts:
            known, g = pool[1], pool[2]
            have = set(known)
            extra = [i for i in union if i not in have]
            if g is None or extra:
                known = known + extra
                g = self.backend.ground(percepts, known, steps=True)
                self.groundings += 1
                self._pool = (percepts, known, g)
            return g, known
        self.groundings += 1
        return self.backend.ground(percepts, union, steps=True), union

    def rollouts(
        self,
        percepts: Sequence[Entity],
        ledger: Ledger,
        plans: Sequence[Plan],
        horizon: int,
        until: Collection[InstanceKey] | None,
        budget: Budget,
        dt: float = 1.0,
        give_up: Sequence[tuple[InstanceKey, float] | None] | None = None,
        memory: Memory | None = None,
        draws: tuple[int, Sequence[int]] | None = None,
    ) -> list[Rollout]:
        if not plans:
            return []
        self.interpreter.execution.check([i for p in plans for i in p])
        union = list(dict.fromkeys(i for p in plans for i in p))
        if has_composites(self.interpreter.program, union):  # parts change along the way: cycle by cycle
            self.composite += 1
            return self.fallback.rollouts(
                percepts, ledger, plans, horizon, until, budget, dt, give_up, memory, draws
            )
        try:
            g, union = self._ground(percepts, union)
        except Unsupported as exc:
            self.fallbacks += 1
            self.last_unsupported = str(exc)
            return self.fallback.rollouts(
                percepts, ledger, plans, horizon, until, budget, dt, give_up, memory, draws
            )
        index = {i: n for n, i in enumerate(union)}
        include = np.zeros((len(plans), len(union)))
        for b, p in enumerate(plans):
            for i in p:
                include[b, index[i]] += 1.0
        threshold = self.interpreter.threshold
        size = len(plans) * len(percepts)
        # small calls go one plan after another, but samples of knowledge that draws in a batch
        # (the generated scalar rollouts draw nominally; a batch draws for all its rows at once)
        small = size < self.min_batch and (draws is None or not self.interpreter.program.stochastic)
        if small and not pyrollout.fits(g):
            # too many matches for a rollout function to be worth writing: a columnar batch from
            # SCALAR_BELOW candidates x percepts, else the scalar backend one plan after another
            if size < min(SCALAR_BELOW, self.min_batch):
                self.small += 1
                return self.fallback.rollouts(
                    percepts, ledger, plans, horizon, until, budget, dt, give_up, memory, draws
                )
        elif small:
            self.small += 1
            rollouts = []
            for b, plan in enumerate(plans):
                cut = give_up[b] if give_up is not None else None
                try:
                    out = pyrollout.rollout(
                        g, include[b], horizon, ledger, until, threshold, dt, cut, memory=memory
                    )
                except pyrollout.ERRORS:  # the columnar backend evaluates the failing rules carefully
                    self.careful += 1
                    out = self.backend.rollouts(
                        g, include[b : b + 1], horizon, ledger, until, threshold, dt, [cut], memory=memory
                    )
                rollouts.append(self._rollout(g, out, 0, plan, index, ledger, budget))
            return rollouts
        rows = None if draws is None else (draws[0], np.asarray(draws[1], dtype=np.uint64))
        out = self.backend.rollouts(
            g, include, horizon, ledger, until, threshold, dt, give_up, memory=memory, draws=rows
        )
        return [self._rollout(g, out, b, plan, index, ledger, budget) for b, plan in enumerate(plans)]

    def _rollout(
        self,
        g: Grounding,
        out: dict[str, Any],
        b: int,
        plan: Plan,
        index: dict[Intention, int],
        ledger: Ledger,
        budget: Budget,
    ) -> Rollout:
        """Row ``b`` of a batch's outcome as a rollout."""
        keys = g.ukeys
        firsts = out["neg_first"][b]
        negative = {
            keys[k]: (int(firsts[k]), float(out["neg_total"][b, k])) for k in np.flatnonzero(firsts >= 0)
        }
        pending = {keys[k] for k in np.flatnonzero(out["pending"][b])}
        applicable = {i for i in plan if out["applicable"][b, index[i]]}
        paid = set(ledger.paid)
        for mi, got in out["paid"].items():
            inst = g.motive_inst[mi]
            for k in np.flatnonzero(got[b]):
                paid.add((mi, (inst.pred, inst.ids[int(k)])))
        budget.steps += int(out["steps"][b])
        budget.sims += 1
        mine = {index[i] for i in plan}  # the grounding's intentions this plan includes
        return Rollout(
            tuple(plan),
            float(out["total"][b]),
            int(out["steps"][b]),
            negative,
            pending,
            applicable,
            self.backend.percepts_at(g, out["final_w"][b]),
            Ledger(paid),
            "gave up" if out["gave_up"][b] else ("horizon" if out["alive"][b] else "goals"),
            {g.intentions[n]: t for n, t in tracks(g.memory, out["final_w"][b]).items() if n in mine},
        )
