"""One group of rules sharing a join, on a grounding: its masks, its kernel's inputs, and its
careful evaluation when the kernel raises.  Also the small array helpers every columnar step uses
(reading columns of the working array, broadcasting, summing into columns)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pug_agent.compiler import ir
from pug_agent.compiler.ground import Join, Member
from pug_agent.compiler.npcode import Careful, Kernel, KernelMember
from pug_agent.frame import Arr

Gather = tuple[str, Any]
MEMORY = (("integral",), ("rate",))  # the places of a PID skill's integral and rate


def gather_spec(cols: Arr) -> Gather:
    """How to read columns ``cols`` of W for every match: one column, a slice, or a take."""
    if len(cols) == 0:
        return ("empty", None)
    first = int(cols[0])
    if (cols == first).all():
        return ("col", first)
    if (np.diff(cols) == 1).all():
        return ("slice", (first, first + len(cols)))
    return ("take", cols)


def run_of(idx: Arr) -> slice | None:
    """``idx`` as a slice when its columns are a run (consecutive, at least one), else None: the
    columns of an array as a view rather than a copy."""
    if len(idx) and bool((np.diff(idx) == 1).all()):
        return slice(int(idx[0]), int(idx[0]) + len(idx))
    return None


def read(w: Arr, g: Gather) -> Arr:
    kind, x = g
    if kind == "col":
        return w[:, x : x + 1]
    if kind == "slice":
        return w[:, x[0] : x[1]]
    if kind == "take":
        return w[:, x]
    return w[:, :0]


# np.where itself, without the dispatch of __array_function__ (which costs about a third of a where
# on the small arrays of a batch): the same function, so the same bits
WHERE = getattr(np.where, "_implementation", np.where)


def full(x: Any, b: int, n: int) -> Arr:
    """``x`` (an array or a number or truth value) as a (b, n) array (itself when it is one)."""
    if x.__class__ is np.ndarray:
        if x.shape == (b, n):
            return x  # an array, as just checked
        out = np.empty((b, n), dtype=x.dtype)
    else:
        out = np.empty((b, n), dtype=bool if isinstance(x, (bool, np.bool_)) else float)
    out[...] = x  # much faster than np.broadcast_to for the small arrays of a simulation
    return out


def scatter(b: int, width: int, cols: Arr, values: Arr, flat: Arr | None = None) -> Arr:
    """(b, width) sums of ``values`` (b, n) into columns ``cols`` (n,), in match order (``flat``:
    the indices into the flattened result, when already made for this ``b``)."""
    if b == 1:
        return np.bincount(cols, weights=values[0], minlength=width)[None, :]
    if flat is None:
        flat = (np.arange(b, dtype=np.int64)[:, None] * width + cols[None, :]).ravel()
    return np.bincount(flat, weights=values.ravel(), minlength=b * width).reshape(b, width)


@dataclass
class GroupRun:
    """Rules of one shape on a grounding: their join, conditions, kernel and its inputs."""

    rules: list[ir.Rule]
    join: Join
    members: list[Member]
    make_kernel: Callable[[], Kernel]  # the group's kernel, made when first needed (``kernel``)
    kmembers: list[KernelMember]
    gathers: dict[tuple[object, ...], Gather] = field(default_factory=dict)  # numeric places
    statics: dict[tuple[object, ...], Arr] = field(default_factory=dict)  # places of names and ids
    mismatch: Gather | None = None  # skills: their target's veracity per match
    integral: Gather | None = None  # PID skills: their intention's integral per match (colmemory)
    rate: Gather | None = None  # PID skills: their intention's rate per match
    _statics: list[Any] | None = None
    _kernel: Kernel | None = None

    @property
    def kernel(self) -> Kernel:
        """The group's kernel (a simulation's generated step writes its code in itself and needs
        none: made only for a single cycle, and where a simulated step goes the general way)."""
        got = self._kernel
        if got is None:
            got = self._kernel = self.make_kernel()
        return got

    @property
    def n(self) -> int:
        return self.join.n

    def memory(self, place: tuple[object, ...]) -> Gather:
        """Where a PID skill's matches read ``("integral",)`` or ``("rate",)``."""
        got = self.integral if place == ("integral",) else self.rate
        assert got is not None
        return got

    def masks(self, w: Arr, threshold: float) -> list[Any]:
        out: list[Any] = []
        statics = self._statics
        if statics is None:
            statics = self._statics = [m.static if not m.static.all() else True for m in self.members]
        for m, mask in zip(self.members, statics, strict=True):
            if not m.equal and not m.held:
                out.append(mask)
                continue
            for a, b in m.equal:
                mask = np.logical_and(mask, w[:, a] == w[:, b])
            for e, v in m.held:
                mask = np.logical_and(mask, np.logical_and(w[:, e] > 0.5, w[:, v] >= threshold))
            out.append(mask)
        return out

    def inputs(self, w: Arr, masks: list[Any], codes: Mapping[str, int]) -> list[Any]:
        out: list[Any] = []
        for key in self.kernel.inputs:
            kind = key[0]
            if kind == "in":
                place: Any = key[1]
                if place == ("mismatch",):
                    assert self.mismatch is not None
                    out.append(1.0 - read(w, self.mismatch))
                elif place in MEMORY:
                    out.append(read(w, self.memory(place)))
                elif place in self.gathers:
                    out.append(read(w, self.gathers[place]))
                else:
                    out.append(self.statics[place])
            elif kind == "mask":
                out.append(masks[key[1]])  # type: ignore[call-overload]  # an int: the member's place
            else:
                out.append(codes[key[1]])  # type: ignore[index]  # a name
        return out

    def run(self, w: Arr, threshold: float, codes: dict[str, int]) -> list[tuple[list[Arr], Arr, Arr | None]]:
        """Per member: its values (b, n) each, the matches that hold (b, n), and where a match
        failed (b, n) (None: none did)."""
        b, n = w.shape[0], self.n
        masks = self.masks(w, threshold)
        try:  # floating-point errors raise here: see Grounding.step
            outs = self.kernel.fn(*self.inputs(w, masks, codes))
        except (FloatingPointError, ArithmeticError, ValueError):  # numbers of Python's own raise too
            return self.careful(w, masks, codes)
        result: list[tuple[list[Arr], Arr, Arr | None]] = []
        for values, mask in outs:
            result.append(([full(v, b, n) for v in values], full(mask, b, n), None))
        return result

    def careful(
        self, w: Arr, masks: list[Any], codes: dict[str, int]
    ) -> list[tuple[list[Arr], Arr, Arr | None]]:
        """The members evaluated step by step, each failure where the reference would fail."""
        b, n = w.shape[0], self.n
        out = []
        for mem, km, mask in zip(self.members, self.kmembers, masks, strict=True):
            env: dict[int, Any] = {}
            for slot, place in km.places.items():
                if place == ("mismatch",):
                    assert self.mismatch is not None
                    env[slot] = 1.0 - read(w, self.mismatch)
                elif place in MEMORY:
                    env[slot] = read(w, self.memory(place))
                elif place in self.gathers:
                    env[slot] = read(w, self.gathers[place])
                else:
                    env[slot] = self.statics[place]
            ev = Careful(env, km.kinds, lambda name: codes[name])
            reach = full(mask, b, n).copy()
            bad = np.zeros((b, n), dtype=bool)
            for s in (st for part in (mem.rule.join.before, *mem.rule.join.after) for st in part):
                value, failed = ev(s.expr, reach)
                bad |= full(failed, b, n)
                reach &= ~full(failed, b, n)
                if isinstance(s, ir.Bind):
                    env[s.slot] = value
                else:
                    reach &= full(value, b, n).astype(bool)
            values = []
            for what, e in km.outputs:
                value, failed = ev(e, reach)
                bad |= full(failed, b, n)
                reach &= ~full(failed, b, n)
                v = full(value, b, n)
                if what == "value" and mem.rule.kind is ir.Kind.CONCEPT:
                    with np.errstate(all="ignore"):
                        v = np.minimum(np.maximum(v, 0.0), 1.0)
                values.append(v)
            values = [np.where(reach, v, 0.0) for v in values]
            out.append((values, reach, bad if bad.any() else None))
        return out
