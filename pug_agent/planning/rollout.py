"""Rollouts: what the planners need to know about a simulated candidate plan.

An :class:`Evaluator` simulates many candidate plans from one starting point
and summarises each as a :class:`Rollout`.  :class:`InterpreterEvaluator` runs
the generic interpreter through :func:`pug_agent.simulation.simulate`, one plan
after another; :class:`pug_agent.planning.batch.BatchEvaluator` simulates all
candidates of a call together in numpy and falls back to this one for knowledge
it cannot compile.
"""

from __future__ import annotations

import time
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field
from typing import Protocol

from pug_agent.cycle import Interpreter
from pug_agent.inference import InstanceKey
from pug_agent.memory import Entity
from pug_agent.motives import Ledger
from pug_agent.simulation import simulate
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
    final_percepts: list[Entity]
    final_ledger: Ledger
    stopped: str

    def score(self) -> tuple[float, int]:
        """Higher is better: utility first, then fewer steps."""
        return (round(self.utility, 9), -self.steps)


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
    ) -> list[Rollout]:
        """Simulate each plan; ``give_up[b]`` as in :func:`pug_agent.simulation.simulate`."""
        ...


class InterpreterEvaluator:
    """Simulate each plan with the generic interpreter."""

    def __init__(self, interpreter: Interpreter) -> None:
        self.interpreter = interpreter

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
    ) -> list[Rollout]:
        out = []
        for n, plan in enumerate(plans):
            cut = give_up[n] if give_up is not None else None
            t = simulate(self.interpreter, percepts, plan, horizon, ledger, until=until, dt=dt, give_up=cut)
            negative: dict[InstanceKey, tuple[int, float]] = {}
            for s in t.steps:
                for key, u in s.utilities.items():
                    if u < 0.0:
                        first, tot = negative.get(key, (s.index, 0.0))
                        negative[key] = (first, tot + u)
            last = t.steps[-1].result if t.steps else None
            pending = {e.key for e in last.utilities.values() if e.pending_achievement} if last else set()
            out.append(
                Rollout(
                    plan,
                    t.total_utility,
                    len(t.steps),
                    negative,
                    pending,
                    t.applicable(),
                    t.final_percepts,
                    t.final_ledger,
                    t.stopped,
                )
            )
            budget.steps += len(t.steps)
            budget.sims += 1
        return out
