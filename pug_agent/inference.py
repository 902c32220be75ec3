"""Belief processing's results: the instances inferred from percepts, and what went wrong.

Every match of a concept gives a graded *instance* of its head with a veracity; an instance is a
held *belief*, visible to later matching, when its veracity is at least the threshold.  How the
instances are inferred is the compiler's business (:mod:`pug_agent.compiler`: the IR, its
reference semantics and its backends); this module holds what a :class:`BeliefState` says.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from pug_agent.memory import AttrValue, Entity, EntityId, Memory

InstanceKey = tuple[str, EntityId]


@dataclass(frozen=True)
class Diagnostic:
    """A problem found while running (not loading): an expression that failed on one match."""

    where: str
    message: str


# one predicate's instances: id -> (veracity, attributes)
Store = dict[EntityId, tuple[float, dict[str, AttrValue]]]


class BeliefState:
    """Percepts and inferred instances; ``memory`` holds percepts and held beliefs.

    A backend may keep the instances in its own layout, ``stores`` (per predicate, each id's
    veracity and attributes), with its working memory ``wm`` and the ``origin`` that made them:
    ``instances`` (as :class:`Entity` values) and ``memory`` are then made when first read.
    """

    __slots__ = (
        "_instances",
        "_memory",
        "diagnostics",
        "origin",
        "percepts",
        "stores",
        "threshold",
        "wm",
    )

    def __init__(
        self,
        percepts: Sequence[Entity],
        memory: Memory | None = None,
        instances: dict[InstanceKey, Entity] | None = None,
        threshold: float = 0.5,
        diagnostics: list[Diagnostic] | None = None,
        *,
        stores: Mapping[str, Mapping[EntityId, tuple[float, dict[str, AttrValue]]]] | None = None,
        wm: object = None,
        origin: object = None,
    ) -> None:
        self.percepts = percepts
        self._memory = memory
        self._instances = instances
        self.threshold = threshold
        self.diagnostics = diagnostics if diagnostics is not None else []
        self.stores = stores
        self.wm = wm
        self.origin = origin

    @classmethod
    def stored(
        cls,
        percepts: Sequence[Entity],
        threshold: float,
        diagnostics: list[Diagnostic],
        stores: Mapping[str, Mapping[EntityId, tuple[float, dict[str, AttrValue]]]],
        wm: object,
        origin: object,
    ) -> BeliefState:
        """A state a backend made in its own layout (as ``__init__`` with ``stores``, ``wm`` and
        ``origin``), made the fast way: each cycle's result makes one."""
        b = cls.__new__(cls)
        b.percepts = percepts
        b._memory = None
        b._instances = None
        b.threshold = threshold
        b.diagnostics = diagnostics
        b.stores = stores
        b.wm = wm
        b.origin = origin
        return b

    @property
    def instances(self) -> dict[InstanceKey, Entity]:
        got = self._instances
        if got is None:
            got = {}
            for pred, store in (self.stores or {}).items():
                for ident, (v, attrs) in store.items():
                    got[(pred, ident)] = Entity(pred, ident, attrs, v)
            self._instances = got
        return got

    @property
    def memory(self) -> Memory:
        got = self._memory
        if got is None:
            got = Memory(self.percepts)
            for b in self.beliefs():
                got.add(b)
            self._memory = got
        return got

    def veracity(self, key: InstanceKey) -> float:
        stores = self.stores
        if stores is not None:
            store = stores.get(key[0])
            rec = store.get(key[1]) if store is not None else None
            return 0.0 if rec is None else rec[0]
        inst = self.instances.get(key)
        return 0.0 if inst is None else inst.veracity

    def held(self, key: InstanceKey) -> bool:
        return self.veracity(key) >= self.threshold

    def beliefs(self) -> list[Entity]:
        t = self.threshold
        return [b for b in self.instances.values() if b.veracity >= t]
