"""Percepts in columns: the working-memory layout of the columnar backend.

A :class:`Frame` holds the entities of each type as the rows of a :class:`Table`: their ids,
one float array per numeric attribute (NaN where a row has no number), one array of name codes
per attribute that holds names (-1 where a row has no name) and their veracities.  Names and ids
are coded through the frame's :class:`Vocabulary`, which the frames a cycle derives from it
share, so joins and comparisons on names are comparisons of integers.

A frame is a ``Sequence[Entity]``: reading an item makes its :class:`~pug_agent.memory.Entity`,
the public view, so a frame goes wherever percepts do.  :meth:`Frame.of` makes one from
entities; :meth:`Frame.build` from arrays, for scenes too large to write entity by entity.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, overload

import numpy as np

from pug_agent.errors import PugError
from pug_agent.memory import Entity, EntityId, check_percepts, format_id

Arr = np.ndarray


class Vocabulary:
    """Names and ids, each with an integer code (in order of first use)."""

    __slots__ = ("codes", "values")

    def __init__(self) -> None:
        self.codes: dict[object, int] = {}
        self.values: list[object] = []

    def code(self, value: object) -> int:
        c = self.codes.get(value)
        if c is None:
            c = self.codes[value] = len(self.values)
            self.values.append(value)
        return c

    def find(self, value: object) -> int:
        """The code of ``value``, or -2 when it was never seen (no entity holds it)."""
        return self.codes.get(value, -2)

    def encode(self, values: Iterable[object]) -> Arr:
        code = self.code
        return np.fromiter((code(v) for v in values), dtype=np.int64)

    def order(self) -> Arr:
        """Each code's rank when the names are sorted: names compare as text, not by code."""
        names = self.values
        ranks = np.empty(len(names), dtype=np.int64)
        keyed = sorted(range(len(names)), key=lambda i: (not isinstance(names[i], str), str(names[i])))
        ranks[keyed] = np.arange(len(names))
        return ranks


@dataclass
class Table:
    """The entities of one type."""

    type: str
    ids: list[EntityId]
    id_codes: Arr  # int64, one per row
    numbers: dict[str, Arr] = field(default_factory=dict)  # attr -> float64, NaN: no number in that row
    names: dict[str, Arr] = field(default_factory=dict)  # attr -> int64 codes, -1: no name in that row
    veracity: Arr | None = None  # float64; None: all 1

    @property
    def n(self) -> int:
        return len(self.ids)

    def attrs(self) -> list[str]:
        return list(dict.fromkeys([*self.numbers, *self.names]))


class Frame(Sequence[Entity]):
    """Percepts as columns; a sequence of :class:`Entity` views."""

    __slots__ = ("_entities", "order", "tables", "vocab")

    def __init__(self, tables: dict[str, Table], order: list[tuple[str, int]], vocab: Vocabulary) -> None:
        self.tables = tables
        self.order = order  # (type, row) of each entity, in percept order
        self.vocab = vocab
        self._entities: list[Entity] | None = None

    # ------------------------------------------------------------------ making frames

    @staticmethod
    def of(entities: Iterable[Entity], vocab: Vocabulary | None = None) -> Frame:
        """The frame of some percepts (checked as every cycle checks them)."""
        if isinstance(entities, Frame):
            return entities
        ents = check_percepts(entities)
        vocab = vocab or Vocabulary()
        by_type: dict[str, list[Entity]] = {}
        order: list[tuple[str, int]] = []
        for e in ents:
            group = by_type.setdefault(e.type, [])
            order.append((e.type, len(group)))
            group.append(e)
        tables: dict[str, Table] = {}
        for t, group in by_type.items():
            table = Table(t, [e.id for e in group], vocab.encode(e.id for e in group))
            names: dict[str, list[int]] = {}
            numbers: dict[str, list[float]] = {}
            n = len(group)
            code = vocab.code
            for i, e in enumerate(group):
                for k, v in e.attrs.items():
                    if v.__class__ is str:
                        col = names.get(k)
                        if col is None:
                            col = names[k] = [-1] * n
                        col[i] = code(v)
                    else:
                        got = numbers.get(k)
                        if got is None:
                            got = numbers[k] = [math.nan] * n
                        got[i] = v  # type: ignore[assignment]  # a float: checked above
            table.numbers = {k: np.array(v, dtype=float) for k, v in numbers.items()}
            table.names = {k: np.array(v, dtype=np.int64) for k, v in names.items()}
            if any(e.veracity != 1.0 for e in group):
                table.veracity = np.array([e.veracity for e in group], dtype=float)
            tables[t] = table
        out = Frame(tables, order, vocab)
        out._entities = list(ents)
        return out

    @staticmethod
    def build(
        types: Mapping[str, tuple[Sequence[EntityId], Mapping[str, Any]]], vocab: Vocabulary | None = None
    ) -> Frame:
        """A frame from columns: ``{type: (ids, {attr: values})}``, values an array of numbers (NaN
        for none) or a sequence of names (None for none).  Entities come type by type."""
        vocab = vocab or Vocabulary()
        tables: dict[str, Table] = {}
        order: list[tuple[str, int]] = []
        for t, (ids, attrs) in types.items():
            ids = list(ids)
            if len(set(ids)) < len(ids):
                raise PugError(f"percepts of type {t}: an id is given twice")
            table = Table(t, ids, vocab.encode(ids))
            for k, values in attrs.items():
                arr = np.asarray(values)
                if arr.shape != (len(ids),):
                    raise PugError(
                        f"percepts of type {t}: ^{k} has {arr.size} values for {len(ids)} entities"
                    )
                if arr.dtype.kind in "fiu":
                    nums = arr.astype(float)
                    if np.isinf(nums).any():
                        raise PugError(f"percepts of type {t}: ^{k} holds a number that is not finite")
                    table.numbers[k] = nums
                else:
                    codes = [-1 if v is None else vocab.code(_name(t, k, v)) for v in arr.tolist()]
                    table.names[k] = np.array(codes, dtype=np.int64)
            tables[t] = table
            order.extend((t, i) for i in range(len(ids)))
        return Frame(tables, order, vocab)

    def with_numbers(self, numbers: Mapping[tuple[str, str], Arr]) -> Frame:
        """A frame like this one with some numeric columns replaced (or added)."""
        tables = {}
        for t, table in self.tables.items():
            mine = {k: a for (tt, k), a in numbers.items() if tt == t}
            if mine:
                table = Table(
                    table.type,
                    table.ids,
                    table.id_codes,
                    {**table.numbers, **mine},
                    table.names,
                    table.veracity,
                )
            tables[t] = table
        return Frame(tables, self.order, self.vocab)

    # ------------------------------------------------------------------ entity views

    def entities(self) -> list[Entity]:
        got = self._entities
        if got is None:
            values = self.vocab.values
            cols: dict[str, list[tuple[str, list[float], list[int]]]] = {}
            for t, table in self.tables.items():
                parts = []
                for k in table.attrs():
                    got_nums = table.numbers.get(k)
                    got_names = table.names.get(k)
                    parts.append(
                        (
                            k,
                            got_nums.tolist() if got_nums is not None else [],
                            got_names.tolist() if got_names is not None else [],
                        )
                    )
                cols[t] = parts
            got = []
            for t, row in self.order:
                table = self.tables[t]
                attrs: dict[str, Any] = {}
                for k, nums, names in cols[t]:
                    if nums and nums[row] == nums[row]:
                        attrs[k] = nums[row]
                    elif names and names[row] >= 0:
                        attrs[k] = values[names[row]]
                v = 1.0 if table.veracity is None else float(table.veracity[row])
                got.append(Entity(t, table.ids[row], attrs, v))
            self._entities = got
        return got

    def __len__(self) -> int:
        return len(self.order)

    @overload
    def __getitem__(self, i: int) -> Entity: ...
    @overload
    def __getitem__(self, i: slice) -> list[Entity]: ...
    def __getitem__(self, i: int | slice) -> Entity | list[Entity]:
        return self.entities()[i]

    def __iter__(self) -> Iterator[Entity]:
        return iter(self.entities())

    def __repr__(self) -> str:
        return f"Frame({', '.join(f'{t}: {tb.n}' for t, tb in self.tables.items())})"


def _name(t: str, k: str, v: object) -> str:
    if not isinstance(v, str):
        raise PugError(f"percepts of type {t}: ^{k} holds {v!r}, not a number or a name")
    return v


def describe(e: Entity) -> str:
    return f"({e.type} ^id {format_id(e.id)})"
