"""One state-processing cycle, built from inference, utilities, skills and processes.

:class:`Interpreter` compiles a knowledge base once; :meth:`Interpreter.cycle`
runs one cycle on percepts and intentions and returns everything it computed
as a :class:`CycleResult`.  :class:`Agent` keeps what carries over between
cycles (which achievements have paid) for programs that run cycle after cycle.
"""

from __future__ import annotations

from collections.abc import Sequence

from pug_agent.inference import BeliefState, Inference
from pug_agent.knowledge import KnowledgeBase
from pug_agent.memory import Entity
from pug_agent.motives import Ledger, Utilities, goals
from pug_agent.processes import Projection
from pug_agent.results import CycleResult
from pug_agent.skills import Execution, Intention

DEFAULT_THRESHOLD = 0.5


class Interpreter:
    """A compiled knowledge base, ready to run cycles."""

    def __init__(self, kb: KnowledgeBase, threshold: float = DEFAULT_THRESHOLD) -> None:
        if not 0.0 <= threshold <= 1.0:
            raise ValueError(f"threshold must be within [0, 1], got {threshold}")
        self.kb = kb
        self.threshold = threshold
        self.inference = Inference(kb.concepts)
        self.utilities = Utilities(kb.motives)
        self.execution = Execution(kb.skills, kb.control_attrs())
        self.projection = Projection(kb.processes)

    def infer(self, percepts: Sequence[Entity]) -> BeliefState:
        return self.inference.run(percepts, self.threshold)

    def cycle(
        self,
        percepts: Sequence[Entity],
        intentions: Sequence[Intention] = (),
        ledger: Ledger | None = None,
        *,
        record: bool = True,
    ) -> CycleResult:
        """Infer, compute utilities, controls and predictions for one cycle."""
        self.execution.check(intentions)
        state = self.infer(percepts)
        entries, new_ledger = self.utilities.run(state, ledger or Ledger())
        results, controls = self.execution.run(state, intentions)
        predictions, changes, next_percepts = self.projection.run(state, controls, record=record)
        return CycleResult(
            state,
            entries,
            goals(state, entries),
            results,
            controls,
            predictions,
            changes,
            next_percepts,
            new_ledger,
            state.diagnostics,
        )

    def simulate(
        self,
        percepts: Sequence[Entity],
        intentions: Sequence[Intention],
        steps: int,
        ledger: Ledger | None = None,
    ) -> list[CycleResult]:
        """Repeat the cycle on its own predictions: the simplest mental simulation."""
        out = []
        ledger = ledger or Ledger()
        for _ in range(steps):
            r = self.cycle(percepts, intentions, ledger)
            out.append(r)
            percepts, ledger = r.next_percepts, r.ledger
        return out


class Agent:
    """An interpreter plus the state that carries across cycles, for embedding programs."""

    def __init__(self, kb: KnowledgeBase, threshold: float = DEFAULT_THRESHOLD) -> None:
        self.interpreter = Interpreter(kb, threshold)
        self.ledger = Ledger()
        self.intentions: list[Intention] = []
        self.last: CycleResult | None = None

    def step(self, percepts: Sequence[Entity], intentions: Sequence[Intention] | None = None) -> CycleResult:
        if intentions is not None:
            self.intentions = list(intentions)
        result = self.interpreter.cycle(percepts, self.intentions, self.ledger)
        self.ledger = result.ledger
        self.last = result
        return result
