"""One state-processing cycle: inference, utilities, controls and predictions, on a backend.

:class:`Interpreter` takes a knowledge base lowered to the IR (:mod:`pug_agent.compiler`) and
its compiled backend; :meth:`Interpreter.cycle` runs one cycle on percepts and intentions and
returns everything it computed as a :class:`CycleResult`.  :class:`Agent` keeps what carries
over between cycles (which achievements have paid) for programs that run cycle after cycle.
"""

from __future__ import annotations

from collections.abc import Sequence

from pug_agent.compiler import reference as ref
from pug_agent.compiler.scalar import ScalarBackend
from pug_agent.inference import BeliefState, Inference, InstanceKey
from pug_agent.knowledge import KnowledgeBase
from pug_agent.memory import Entity
from pug_agent.motives import Ledger, Utilities, UtilityEntry
from pug_agent.processes import Changes, Prediction, Projection
from pug_agent.results import CycleResult
from pug_agent.skills import Controls, Execution, Intention, IntentionResult

DEFAULT_THRESHOLD = 0.5

__all__ = ["DEFAULT_THRESHOLD", "Agent", "CycleResult", "Interpreter"]


def scalar_backend(kb: KnowledgeBase) -> ScalarBackend:
    """The knowledge base's generated code, compiled once and shared by its interpreters."""
    got = kb._compiled.get("scalar")
    if got is None:
        got = kb._compiled["scalar"] = ScalarBackend(kb.program())
    return got  # type: ignore[return-value]


class UtilitiesPhase:
    """``interpreter.utilities``: the utilities of a belief state."""

    def __init__(self, interpreter: Interpreter) -> None:
        self._interpreter = interpreter
        self.motives = Utilities(interpreter.kb.motives).motives  # for the old batch simulator

    def run(self, state: BeliefState, ledger: Ledger) -> tuple[dict[InstanceKey, UtilityEntry], Ledger]:
        """Utilities per instance this cycle, and the ledger after this cycle's payments."""
        return self._interpreter.backend.utilities(state, ledger)


class ExecutionPhase:
    """``interpreter.execution``: the controls of intentions on a belief state."""

    def __init__(self, interpreter: Interpreter) -> None:
        self._interpreter = interpreter
        old = Execution(interpreter.kb.skills, interpreter.kb.control_attrs())
        self.skills = old.skills  # for the old batch simulator
        self.control_attrs = old.control_attrs

    def check(self, intentions: Sequence[Intention]) -> None:
        """Raise :class:`PugError` for an intention naming no skill or with the wrong arity."""
        ref.check_intentions(self._interpreter.program, intentions)

    def run(
        self, state: BeliefState, intentions: Sequence[Intention]
    ) -> tuple[list[IntentionResult], Controls]:
        return self._interpreter.backend.execute(state, intentions)


class Interpreter:
    """A compiled knowledge base, ready to run cycles."""

    def __init__(self, kb: KnowledgeBase, threshold: float = DEFAULT_THRESHOLD) -> None:
        if not 0.0 <= threshold <= 1.0:
            raise ValueError(f"threshold must be within [0, 1], got {threshold}")
        self.kb = kb
        self.threshold = threshold
        self.program = kb.program()
        self.backend = scalar_backend(kb)
        self.utilities = UtilitiesPhase(self)
        self.execution = ExecutionPhase(self)
        # the old batch simulator grounds the knowledge through these
        self.inference = Inference(kb.concepts)
        self.projection = Projection(kb.processes)

    def infer(self, percepts: Sequence[Entity]) -> BeliefState:
        return self.backend.infer(percepts, self.threshold)

    def project(
        self, state: BeliefState, controls: Controls, *, record: bool = True
    ) -> tuple[list[Prediction], Changes, list[Entity]]:
        return self.backend.project(state, controls, record=record)

    def cycle(
        self,
        percepts: Sequence[Entity],
        intentions: Sequence[Intention] = (),
        ledger: Ledger | None = None,
        *,
        record: bool = True,
    ) -> CycleResult:
        """Infer, compute utilities, controls and predictions for one cycle."""
        return self.backend.cycle(percepts, intentions, ledger, self.threshold, record=record)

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
