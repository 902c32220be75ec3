"""Short-term memory: percepts and beliefs, indexed for matching.

An :class:`Entity` is anything an element can match: a percept (veracity 1)
or an inferred belief.  :class:`Memory` indexes the entities that may be
matched (percepts and *held* beliefs) by type and by ``(type, id)``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator

EntityId = str | tuple[str, ...]
AttrValue = float | str


class Entity:
    """A typed entity with an id and attribute values."""

    __slots__ = ("attrs", "id", "type", "veracity")

    def __init__(
        self, type: str, id: EntityId, attrs: dict[str, AttrValue], veracity: float = 1.0
    ) -> None:
        self.type = type
        self.id = id
        self.attrs = attrs
        self.veracity = veracity

    @property
    def key(self) -> tuple[str, EntityId]:
        return (self.type, self.id)

    def copy(self) -> Entity:
        return Entity(self.type, self.id, dict(self.attrs), self.veracity)

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, Entity)
            and self.key == other.key
            and self.attrs == other.attrs
            and self.veracity == other.veracity
        )

    __hash__ = None  # type: ignore[assignment]  # mutable

    def __repr__(self) -> str:
        parts = [self.type, "^id", format_id(self.id), *(f"^{k} {v}" for k, v in self.attrs.items())]
        return f"({' '.join(parts)}) [{self.veracity:.3f}]"


def check_percepts(percepts: Iterable[Entity]) -> None:
    """Raise :class:`PugError` unless every attribute of every percept is a finite number or a name.

    Knowledge only ever sees such values: the reader and the message codec refuse the rest, and
    this catches an embedding program's own :class:`Entity` values.
    """
    for e in percepts:
        for k, v in e.attrs.items():
            c = v.__class__
            if c is float:
                if v - v == 0.0:  # type: ignore[operator]  # v is a float here
                    continue
            elif c is str or c is int:
                continue
            elif isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
                continue  # a subclass of float or int, such as numpy's
            from pug_agent.errors import PugError

            raise PugError(
                f"percept ({e.type} ^id {format_id(e.id)}): ^{k} is {v!r}, not a finite number or a name"
            )


def format_id(ident: EntityId) -> str:
    return ident if isinstance(ident, str) else "(" + " ".join(ident) + ")"


def id_key(ident: EntityId) -> str:
    """The text used for an id where a map key must be a string (JSON)."""
    return ident if isinstance(ident, str) else " ".join(ident)


class Memory:
    """Entities available to matching, indexed by type and by (type, id)."""

    __slots__ = ("by_key", "by_type")

    def __init__(self, entities: Iterable[Entity] = ()) -> None:
        self.by_type: dict[str, list[Entity]] = {}
        self.by_key: dict[tuple[str, EntityId], Entity] = {}
        by_type, by_key = self.by_type, self.by_key
        for e in entities:
            key = (e.type, e.id)
            if key in by_key:
                self.add(e)
                continue
            by_key[key] = e
            group = by_type.get(e.type)
            if group is None:
                by_type[e.type] = [e]
            else:
                group.append(e)

    def copy(self) -> Memory:
        new = Memory()
        new.by_type = {t: list(g) for t, g in self.by_type.items()}
        new.by_key = dict(self.by_key)
        return new

    def add(self, entity: Entity) -> None:
        key = (entity.type, entity.id)
        old = self.by_key.get(key)
        if old is not None:
            self.by_type[entity.type].remove(old)
        self.by_key[key] = entity
        self.by_type.setdefault(entity.type, []).append(entity)

    def remove_type(self, type: str) -> None:
        for e in self.by_type.pop(type, []):
            del self.by_key[(e.type, e.id)]

    def of_type(self, type: str) -> list[Entity]:
        return self.by_type.get(type, [])

    def get(self, type: str, ident: EntityId) -> Entity | None:
        return self.by_key.get((type, ident))

    def __iter__(self) -> Iterator[Entity]:
        for group in self.by_type.values():
            yield from group

    def __len__(self) -> int:
        return len(self.by_key)
