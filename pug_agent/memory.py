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

    def __init__(self, type: str, id: EntityId, attrs: dict[str, AttrValue], veracity: float = 1.0) -> None:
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


class PerceptList(list[Entity]):
    """Percepts pug made itself (a cycle's next percepts): already checked, so not checked again."""

    __slots__ = ()


def check_percepts(percepts: Iterable[Entity]) -> list[Entity]:
    """The percepts a cycle works on, or :class:`PugError`.

    Every attribute must be a finite number or a name; whole numbers become floats (in a copy of
    their entity), and of two percepts with one type and id the later one counts, in the place of
    the earlier (as when it replaces it).  Knowledge only ever sees such values: the reader and
    the message codec refuse the rest, and this catches an embedding program's own values.  A
    :class:`PerceptList` is returned as it is.
    """
    if percepts.__class__ is PerceptList:
        return percepts
    out = percepts if isinstance(percepts, list) else list(percepts)
    for e in out:  # the common case, every value a finite float or a name, checked fast
        for v in e.attrs.values():
            c = type(v)
            if not ((c is float and v - v == 0.0) or c is str):  # type: ignore[operator]  # v is a float there
                return _dedup(_fix_values(out))
    return _dedup(out)


def _fix_values(out: list[Entity]) -> list[Entity]:
    """Whole numbers (and subclasses of float) as floats, in copies of their entities; PugError
    for any other value."""
    fixed: dict[int, Entity] = {}
    for n, e in enumerate(out):
        for k, v in e.attrs.items():
            c = v.__class__
            if c is float:
                if v - v == 0.0:  # type: ignore[operator]  # v is a float here
                    continue
            elif c is str:
                continue
            elif isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
                mine = fixed.get(n) or Entity(e.type, e.id, dict(e.attrs), e.veracity)
                mine.attrs[k] = float(v)  # an int, or a subclass of float such as numpy's
                fixed[n] = mine
                continue
            from pug_agent.errors import PugError

            raise PugError(
                f"percept ({e.type} ^id {format_id(e.id)}): ^{k} is {v!r}, not a finite number or a name"
            )
    return [fixed.get(n, e) for n, e in enumerate(out)] if fixed else out


def _dedup(out: list[Entity]) -> list[Entity]:
    """Of two percepts with one type and id, the later one, in the place of the earlier."""
    if len({e.id for e in out}) == len(out):  # no id twice, so no (type, id) twice
        return out
    keys = {(e.type, e.id) for e in out}
    if len(keys) < len(out):
        place: dict[tuple[str, EntityId], int] = {}
        deduped: list[Entity] = []
        for e in out:
            at = place.get((e.type, e.id))
            if at is None:
                place[(e.type, e.id)] = len(deduped)
                deduped.append(e)
            else:
                deduped[at] = e
        return deduped
    return out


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


class WorkingMemory:
    """What elements match, in the layout generated code reads: entities grouped by type, in the
    order they came (percepts, then held beliefs); a type's id index is made the first time a
    lookup needs it.  It answers ``of_type`` and ``get`` as :class:`Memory` does."""

    __slots__ = ("_index", "by_type")

    def __init__(self, entities: Iterable[Entity] = ()) -> None:
        by_type: dict[str, list[Entity]] = {}
        for e in entities:  # one entity per (type, id): see check_percepts
            group = by_type.get(e.type)
            if group is None:
                by_type[e.type] = [e]
            else:
                group.append(e)
        self.by_type = by_type
        self._index: dict[str, dict[EntityId, Entity]] = {}

    @classmethod
    def grouped(cls, by_type: dict[str, list[Entity]]) -> WorkingMemory:
        """The working memory of entities already grouped by type (in their order)."""
        w = cls.__new__(cls)
        w.by_type = by_type
        w._index = {}
        return w

    def of_type(self, type: str) -> list[Entity]:
        return self.by_type.get(type, _EMPTY)

    def index(self, type: str) -> dict[EntityId, Entity]:
        ix = self._index.get(type)
        if ix is None:
            ix = self._index[type] = {e.id: e for e in self.by_type.get(type, _EMPTY)}
        return ix

    def get(self, type: str, ident: EntityId) -> Entity | None:
        return self.index(type).get(ident)

    def add_all(self, type: str, entities: list[Entity]) -> None:
        """Add entities of one type, each replacing one with its id (which moves to the end)."""
        group = self.by_type.get(type)
        if not group:
            self.by_type[type] = entities
            self._index.pop(type, None)
            return
        ix = self.index(type)
        for e in entities:
            old = ix.get(e.id)
            if old is not None:
                group.remove(old)
            group.append(e)
            ix[e.id] = e

    def remove_type(self, type: str) -> None:
        self.by_type.pop(type, None)
        self._index.pop(type, None)

    def replaced(self, entities: Iterable[Entity]) -> WorkingMemory:
        """A copy in which each of ``entities`` takes the place of the entity with its type and id."""
        new = WorkingMemory()
        new.by_type = dict(self.by_type)
        for e in entities:
            group = new.by_type.get(e.type)
            if group is None:
                continue
            if group is self.by_type.get(e.type):
                group = new.by_type[e.type] = list(group)
            for n, old in enumerate(group):
                if old.id == e.id:
                    group[n] = e
                    break
        return new


_EMPTY: list[Entity] = []
