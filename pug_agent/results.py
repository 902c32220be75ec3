"""What one state-processing cycle computes, as one value: :class:`CycleResult`."""

from __future__ import annotations

from dataclasses import dataclass, field

from pug_agent.inference import BeliefState, Diagnostic, InstanceKey
from pug_agent.memory import Entity
from pug_agent.motives import Ledger, UtilityEntry
from pug_agent.processes import Changes, Prediction
from pug_agent.skills import Controls, IntentionResult


@dataclass
class CycleResult:
    state: BeliefState
    utilities: dict[InstanceKey, UtilityEntry]
    goals: list[UtilityEntry]
    intentions: list[IntentionResult]
    controls: Controls
    predictions: list[Prediction]
    changes: Changes
    next_percepts: list[Entity]
    ledger: Ledger
    diagnostics: list[Diagnostic] = field(default_factory=list)

    @property
    def beliefs(self) -> list[Entity]:
        return self.state.beliefs()

    def utility(self, key: InstanceKey) -> float:
        e = self.utilities.get(key)
        return 0.0 if e is None else e.utility

    @property
    def total_utility(self) -> float:
        return sum(e.utility for e in self.utilities.values())
