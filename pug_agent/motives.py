"""Utilities and goals.

Each motive is matched against percepts and held beliefs; every match gives a
utility for one instance of the motive's head, whether that instance is held
or not.  Motives with the same head add up per instance.  An achievement motive
pays an instance once: on the first cycle its utility is non-zero, after which
it contributes nothing to that instance; a maintenance motive pays on every
cycle.  Which achievements have paid is the agent's state, carried from cycle
to cycle in a :class:`Ledger`.

Goals are instances not held (veracity below threshold) that are still worth
reaching: their utility this cycle is positive, or an achievement motive that
matches them has not paid yet (docs/semantics.md, "Goals").
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pug_agent.inference import BeliefState, InstanceKey
from pug_agent.language.elements import Motive
from pug_agent.memory import AttrValue

PaidKey = tuple[int, InstanceKey]  # (motive index, instance)


@dataclass
class Ledger:
    """Which (motive, instance) achievements have paid already."""

    paid: set[PaidKey] = field(default_factory=set)

    def copy(self) -> Ledger:
        return Ledger(set(self.paid))


@dataclass
class Contribution:
    motive: Motive
    utility: float
    paid_now: bool = False  # an achievement paying on this cycle


@dataclass
class UtilityEntry:
    key: InstanceKey
    attrs: dict[str, AttrValue]
    utility: float = 0.0
    contributions: list[Contribution] = field(default_factory=list)
    pending_achievement: bool = False  # an achievement motive matches and has not paid


def goals(state: BeliefState, entries: dict[InstanceKey, UtilityEntry]) -> list[UtilityEntry]:
    """Instances worth reaching that are not held."""
    return [
        e
        for e in entries.values()
        if state.veracity(e.key) < state.threshold and (e.utility > 0.0 or e.pending_achievement)
    ]
