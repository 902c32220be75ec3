"""What one state-processing cycle computes, as one value: :class:`CycleResult`."""

from __future__ import annotations

from collections.abc import Callable, Sequence

from pug_agent.hierarchy import walk
from pug_agent.inference import BeliefState, Diagnostic, InstanceKey
from pug_agent.memory import Entity
from pug_agent.motives import Ledger, UtilityEntry, goals
from pug_agent.pid import Track
from pug_agent.processes import Changes, Prediction
from pug_agent.skills import Controls, Intention, IntentionResult


class CycleResult:
    """Beliefs, utilities, goals, intentions, controls, predictions and next percepts of one cycle.

    ``state``, ``utilities`` and ``ledger`` may each be given as a function, called the first time
    it is read (a backend that keeps them in its own layout makes them only for a program that
    reads them); ``goals`` are then made from the utilities when first read.
    """

    __slots__ = (
        "_goals",
        "_ledger",
        "_state",
        "_totals",
        "_utilities",
        "changes",
        "controls",
        "diagnostics",
        "intentions",
        "next_percepts",
        "predictions",
    )

    def __init__(
        self,
        state: BeliefState | Callable[[], BeliefState],
        utilities: dict[InstanceKey, UtilityEntry] | Callable[[], dict[InstanceKey, UtilityEntry]],
        goals: list[UtilityEntry] | None,
        intentions: list[IntentionResult],
        controls: Controls,
        predictions: list[Prediction],
        changes: Changes,
        next_percepts: Sequence[Entity],
        ledger: Ledger | Callable[[], Ledger],
        diagnostics: list[Diagnostic] | None = None,
        totals: Callable[[float], tuple[dict[InstanceKey, float], set[InstanceKey]]] | None = None,
    ) -> None:
        self._totals = totals
        self._state = state
        self._utilities = utilities
        self._goals = goals
        self.intentions = intentions
        self.controls = controls
        self.predictions = predictions
        self.changes = changes
        self.next_percepts = next_percepts
        self._ledger = ledger
        self.diagnostics = diagnostics if diagnostics is not None else self.state.diagnostics

    @property
    def state(self) -> BeliefState:
        """The percepts and every inferred instance."""
        got = self._state
        if not isinstance(got, BeliefState):
            got = self._state = got()
        return got

    @property
    def ledger(self) -> Ledger:
        """Which achievements have paid, after this cycle's payments."""
        got = self._ledger
        if not isinstance(got, Ledger):
            got = self._ledger = got()
        return got

    @property
    def utilities(self) -> dict[InstanceKey, UtilityEntry]:
        got = self._utilities
        if callable(got):
            got = self._utilities = got()
        return got

    @property
    def goals(self) -> list[UtilityEntry]:
        got = self._goals
        if got is None:
            got = self._goals = goals(self.state, self.utilities)
        return got

    def utility_totals(self, dt: float = 1.0) -> tuple[dict[InstanceKey, float], set[InstanceKey]]:
        """Each instance's utility this cycle when not 0 (maintenance motives' scaled by ``dt``, the
        step in cycles), and the instances an achievement motive has still to pay: what a mental
        simulation needs of :attr:`utilities`, without making them."""
        if self._totals is not None:
            return self._totals(dt)
        if dt == 1.0:
            per = {k: e.utility for k, e in self.utilities.items() if e.utility != 0.0}
        else:  # not 0 once scaled: a maintenance motive's share scaled can leave an achievement's
            scaled = {
                k: sum(c.utility * (1.0 if c.motive.type == "achievement" else dt) for c in e.contributions)
                for k, e in self.utilities.items()
            }
            per = {k: u for k, u in scaled.items() if u != 0.0}
        return per, {e.key for e in self.utilities.values() if e.pending_achievement}

    @property
    def memory(self) -> dict[Intention, Track]:
        """What the intentions of PID skills and composite skills (and their parts under way) carry
        into the next cycle (:mod:`pug_agent.pid`, :mod:`pug_agent.hierarchy`): this cycle's
        intentions only, so one that is not in the next cycle's set starts again from 0."""
        rs = self.intentions
        if any(r.parts for r in rs):
            rs = list(walk(rs))
        return {r.intention: r.memory for r in rs if r.memory is not None}

    @property
    def beliefs(self) -> list[Entity]:
        return self.state.beliefs()

    def utility(self, key: InstanceKey) -> float:
        e = self.utilities.get(key)
        return 0.0 if e is None else e.utility

    @property
    def total_utility(self) -> float:
        return sum(e.utility for e in self.utilities.values())

    def __repr__(self) -> str:
        return (
            f"CycleResult({len(self.state.percepts)} percepts, {len(self.intentions)} intentions, "
            f"{len(self.diagnostics)} diagnostics)"
        )
