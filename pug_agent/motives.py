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

from collections.abc import Sequence
from dataclasses import dataclass, field

from pug_agent.inference import (
    BeliefState,
    Diagnostic,
    InstanceKey,
    attrs_maker,
    id_builder,
    where,
)
from pug_agent.language.elements import Motive
from pug_agent.matching import MatchPlan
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


class CompiledMotive:
    def __init__(self, index: int, motive: Motive) -> None:
        self.index = index
        self.motive = motive
        self.predicate = motive.head.type
        self.achievement = motive.type == "achievement"
        self.plan = MatchPlan(motive.conditions, motive.tests)
        assert motive.head.id is not None
        self.make_id = id_builder(motive.head.id, self.plan)
        self.head_attrs = attrs_maker(motive.head, self.plan)
        self.utility = self.plan.compile(motive.utility)
        self.where = where(motive)


class Utilities:
    def __init__(self, motives: Sequence[Motive]) -> None:
        self.motives = [CompiledMotive(i, m) for i, m in enumerate(motives)]

    def run(
        self, state: BeliefState, ledger: Ledger
    ) -> tuple[dict[InstanceKey, UtilityEntry], Ledger]:
        """Utilities per instance this cycle, and the ledger after this cycle's payments."""
        entries: dict[InstanceKey, UtilityEntry] = {}
        new_ledger = ledger.copy()
        diagnostics = state.diagnostics
        for cm in self.motives:
            best = _best_matches(cm, state, diagnostics)
            for key, (u, attrs) in best.items():
                entry = entries.get(key)
                if entry is None:
                    inst = state.instances.get(key)
                    entry = UtilityEntry(key, dict(inst.attrs) if inst is not None else attrs)
                    entries[key] = entry
                if cm.achievement:
                    paid_key = (cm.index, key)
                    if paid_key in ledger.paid:
                        entry.contributions.append(Contribution(cm.motive, 0.0))
                        continue
                    if u != 0.0:
                        new_ledger.paid.add(paid_key)
                        entry.contributions.append(Contribution(cm.motive, u, paid_now=True))
                        entry.utility += u
                    else:
                        entry.pending_achievement = True
                        entry.contributions.append(Contribution(cm.motive, 0.0))
                else:
                    entry.contributions.append(Contribution(cm.motive, u))
                    entry.utility += u
        return entries, new_ledger


def _best_matches(
    cm: CompiledMotive, state: BeliefState, diagnostics: list[Diagnostic]
) -> dict[InstanceKey, tuple[float, dict[str, AttrValue]]]:
    """Each instance's utility from one motive: the highest over its matches."""
    best: dict[InstanceKey, tuple[float, dict[str, AttrValue]]] = {}
    make_id, head_attrs, utility, predicate = cm.make_id, cm.head_attrs, cm.utility, cm.predicate

    def emit(env: list[object]) -> None:
        try:
            u = utility(env)
            if isinstance(u, bool) or not isinstance(u, (int, float)) or u != u:
                raise ValueError(f"utility is not a number: {u!r}")
            attrs = head_attrs(env)
        except (ArithmeticError, ValueError, TypeError) as exc:
            diagnostics.append(Diagnostic(cm.where, f"motive {predicate}: {exc}"))
            return
        key = (predicate, make_id(env))
        old = best.get(key)
        if old is None or u > old[0]:
            best[key] = (float(u), attrs)

    for message in cm.plan.run(state.memory, cm.plan.new_env(), emit):
        diagnostics.append(Diagnostic(cm.where, f"motive {predicate}: {message}"))
    return best


def goals(state: BeliefState, entries: dict[InstanceKey, UtilityEntry]) -> list[UtilityEntry]:
    """Instances worth reaching that are not held."""
    return [
        e
        for e in entries.values()
        if state.veracity(e.key) < state.threshold and (e.utility > 0.0 or e.pending_achievement)
    ]
