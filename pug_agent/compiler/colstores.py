"""A single columnar cycle's instances and motives' best matches, read as the scalar backend's
stores (``id -> (value, attributes)``), made when first read."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np

from pug_agent.compiler.colgrounding import Grounding
from pug_agent.compiler.colinstances import Instances
from pug_agent.frame import Arr
from pug_agent.memory import AttrValue, EntityId


def _ident_index(inst: Instances) -> dict[EntityId, int]:
    got = getattr(inst, "_index", None)
    if got is None:
        got = {ident: i for i, ident in enumerate(inst.ids)}
        inst._index = got  # type: ignore[attr-defined]  # a cache kept on the instances, not a declared field
    return got


class InstanceStore(Mapping[EntityId, tuple[float, dict[str, AttrValue]]]):
    """One predicate's instances of a single cycle, as the scalar backend's stores, made when read."""

    def __init__(self, g: Grounding, pred: str, data: tuple[Arr, Arr, list[Arr], Arr | None]) -> None:
        self.g, self.pred = g, pred
        self.inst = g.instances[pred]
        top, exists, attrs, _ = data
        self.top, self.exists, self.attrs = top[0], exists[0], [a[0] for a in attrs]
        self._dict: dict[EntityId, tuple[float, dict[str, AttrValue]]] | None = None

    def _all(self) -> dict[EntityId, tuple[float, dict[str, AttrValue]]]:
        got = self._dict
        if got is None:
            inst, values = self.inst, self.g.vocab.values
            at = np.flatnonzero(self.exists)
            top = self.top[at].tolist()
            cols = [a[at].tolist() for a in self.attrs]
            names = {k: c[at].tolist() for k, c in inst.static.items()}
            got = {}
            head = self.g.heads[self.pred]
            for n, i in enumerate(at.tolist()):
                attrs: dict[str, AttrValue] = {}
                for name in head:
                    if name in inst.static:
                        attrs[name] = values[names[name][n]]
                    else:
                        attrs[name] = cols[inst.numeric.index(name)][n]
                got[inst.ids[i]] = (top[n], attrs)
            self._dict = got
        return got

    def get(self, key: EntityId, default: Any = None) -> Any:
        i = _ident_index(self.inst).get(key)
        if i is None or not self.exists[i]:
            return default
        return self._all()[key]

    def __getitem__(self, key: EntityId) -> tuple[float, dict[str, AttrValue]]:
        got = self.get(key)
        if got is None:
            raise KeyError(key)
        return got

    def __iter__(self) -> Iterator[EntityId]:
        return iter(self._all())

    def __len__(self) -> int:
        return int(self.exists.sum())


class MotiveStore(InstanceStore):
    """One motive's best match per instance (utility, head attributes), made when read."""

    def __init__(self, g: Grounding, index: int, data: tuple[Arr, Arr, list[Arr], Arr | None] | None) -> None:
        self.g = g
        self.pred = g.backend.program.motives[index].name
        self.index = index
        self.inst = (
            g.motive_inst[index]
            if index in g.motive_inst
            else Instances(self.pred, np.zeros((0, 1), dtype=np.int64), False, g.vocab, [], True, [], {})
        )
        if data is None:
            z = np.zeros(0)
            self.top, self.exists, self.attrs = z, z.astype(bool), []
        else:
            top, exists, attrs, _ = data
            self.top, self.exists, self.attrs = top[0], exists[0], [a[0] for a in attrs]
        self._dict = None

    def _all(self) -> dict[EntityId, tuple[float, dict[str, AttrValue]]]:
        got = self._dict
        if got is None:
            rule = self.g.backend.program.motives[self.index]
            assert rule.head is not None
            inst, values = self.inst, self.g.vocab.values
            at = np.flatnonzero(self.exists)
            top = self.top[at].tolist()
            cols = [a[at].tolist() for a in self.attrs]
            got = {}
            for n, i in enumerate(at.tolist()):
                attrs: dict[str, AttrValue] = {}
                for name, _ in rule.head.attrs:
                    if name in inst.static:
                        attrs[name] = values[int(inst.static[name][i])]  # type: ignore[assignment]  # static columns hold attribute values
                    else:
                        attrs[name] = cols[inst.numeric.index(name)][n]
                got[inst.ids[i]] = (top[n], attrs)
            self._dict = got
        return got
