"""Random draws of the expression language: ``(normal MEAN SD)`` and ``(uniform LO HI)``.

A draw is a function of where and when it is made, never of the order things are computed in:
of the run's **seed**, the **sample** (the repetition of a mental simulation, from 0), the
**step** (the cycle of that simulation, from 0), the call's **site** (its place in the knowledge,
numbered when the knowledge is lowered) and the **instance** it is made for (a skill's intention
or a process instance: the values of the rule's arguments).  The bits come from a counter-based
generator (SplitMix64's mixing function over those five numbers), so every backend, thread and
machine draws the same numbers for the same run, and a candidate's draws do not change when
another candidate is added to a batch.

Without a :class:`Draws` (:data:`CURRENT` unset, as in the live agent's cycles and ``pug step``
without ``--seed``) a draw is **nominal**: ``normal`` gives its mean and ``uniform`` the middle
of its interval.  The live agent acts and predicts on nominal values; mental simulation samples
(docs/semantics.md, "Stochastic processes and skills").
"""

from __future__ import annotations

import contextvars
import functools
import hashlib
import math
import threading
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pug_agent.errors import InternalError

MASK = (1 << 64) - 1
_GOLDEN = 0x9E3779B97F4A7C15
_M1 = 0xBF58476D1CE4E5B9
_M2 = 0x94D049BB133111EB
_UNIT = 2.0**-53
_SECOND = 0x5851F42D4C957F2D  # the second uniform of a normal draw: the first's bits, mixed again


def mix(x: int) -> int:
    """SplitMix64's step: a 64-bit number to a well-mixed 64-bit number."""
    z = (x + _GOLDEN) & MASK
    z = ((z ^ (z >> 30)) * _M1) & MASK
    z = ((z ^ (z >> 27)) * _M2) & MASK
    return z ^ (z >> 31)


@functools.lru_cache(maxsize=65536)
def value_key(value: object) -> int:
    """A 64-bit number for a name or a number, the same on every run (Python's own ``hash`` of a
    string changes from process to process)."""
    text = value if isinstance(value, str) else f"#{float(value)!r}"  # type: ignore[arg-type]  # a number
    return int.from_bytes(hashlib.blake2b(text.encode("utf-8"), digest_size=8).digest(), "little")


@functools.lru_cache(maxsize=65536)
def instance_key(values: tuple[object, ...]) -> int:
    """A 64-bit number for the values of a rule's arguments: each value's key mixed in, in order
    (so that the columnar backend, which holds names as codes, makes it from a table of codes)."""
    acc = 0
    for v in values:
        acc = mix(acc ^ value_key(v))
    return acc


@dataclass(frozen=True, slots=True)
class Draws:
    """The draws of one cycle: of ``sample`` (from 0) at ``step`` (from 0) of a run of ``seed``."""

    seed: int
    sample: int = 0
    step: int = 0
    base: int = field(init=False, repr=False, compare=False)  # the three mixed once

    def __post_init__(self) -> None:
        for name in ("seed", "sample", "step"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= MASK:
                raise ValueError(f"{name} must be an integer from 0 to 2**64-1, got {v!r}")
        object.__setattr__(self, "base", mix(mix(mix(self.seed) ^ self.sample) ^ self.step))

    def bits(self, site: int, key: tuple[object, ...]) -> int:
        return mix(mix(self.base ^ site) ^ instance_key(key))

    def uniform(self, site: int, key: tuple[object, ...]) -> float:
        """A uniform number in [0, 1)."""
        return (self.bits(site, key) >> 11) * _UNIT

    def normal(self, site: int, key: tuple[object, ...]) -> float:
        """A standard normal number (Box and Muller's transform of two uniforms)."""
        x = self.bits(site, key)
        u1 = ((x >> 11) + 1) * _UNIT  # in (0, 1]: its log is finite
        u2 = (mix(x ^ _SECOND) >> 11) * _UNIT
        return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


CURRENT: contextvars.ContextVar[Draws | BatchDraws | None] = contextvars.ContextVar("pug_draws", default=None)


_S30, _S27, _S31 = np.uint64(30), np.uint64(27), np.uint64(31)
_G, _N1, _N2 = np.uint64(_GOLDEN), np.uint64(_M1), np.uint64(_M2)


def _vmix(x: Any) -> Any:
    """:func:`mix` over an array of uint64 (which wraps around as the masks do), in place on a
    new array (the argument is left as it is)."""
    z = x + _G
    z ^= z >> _S30
    z *= _N1
    z ^= z >> _S27
    z *= _N2
    z ^= z >> _S31
    return z


@dataclass(frozen=True)
class BatchDraws:
    """The draws of one step of a batch of rollouts: row ``b`` is sample ``samples[b]`` of ``seed``
    at ``step`` (what :class:`Draws` is for one cycle)."""

    seed: int
    samples: Any  # uint64, one per row
    step: int
    base: Any = field(init=False, repr=False, compare=False)  # (rows, 1): Draws.base per row

    def __post_init__(self) -> None:
        s = np.array([mix(self.seed)], dtype=np.uint64)
        base = _vmix(_vmix(s ^ self.samples.astype(np.uint64)) ^ np.uint64(self.step))[:, None]
        object.__setattr__(self, "base", base)


# The key of each code of the columnar backend's vocabulary (:func:`value_key`), while it runs a
# step: set with the draws (``Grounding.key_table``).
KEYS: contextvars.ContextVar[Any] = contextvars.ContextVar("pug_draw_keys", default=None)


def _vbits(site: float, codes: tuple[Any, ...]) -> Any:
    d = CURRENT.get()
    assert d is not None
    base = d.base if isinstance(d, BatchDraws) else np.array([d.base], dtype=np.uint64)
    table = KEYS.get()
    if table is None and codes:
        raise InternalError("a columnar draw without the vocabulary's keys")
    key = _instance_keys(table, codes) if codes else np.zeros((), dtype=np.uint64)
    z = _vmix(base ^ np.uint64(int(site)))
    return _vmix(z ^ key)


_KEYS_MADE: dict[tuple[int, tuple[bytes, ...]], tuple[Any, Any]] = {}  # the last few instances' keys
_KEYS_LOCK = threading.Lock()


def _instance_keys(table: Any, codes: tuple[Any, ...]) -> Any:
    """Each match's instance key from the codes of its names (as :func:`value_key` mixes them): the
    same at every step of a batch, so made once for each table and codes (the last 64 kept)."""
    arrays = [np.asarray(c).astype(np.int64) for c in codes]
    cache_key = (id(table), tuple(a.tobytes() + str(a.shape).encode() for a in arrays))
    with _KEYS_LOCK:  # planning threads may draw at once
        got = _KEYS_MADE.get(cache_key)
    if got is not None and got[0] is table:  # the table kept with it: its id cannot be another's
        return got[1]
    key: Any = np.zeros((), dtype=np.uint64)
    for a in arrays:
        key = _vmix(key ^ table[a])
    with _KEYS_LOCK:
        if len(_KEYS_MADE) >= 64:
            _KEYS_MADE.pop(next(iter(_KEYS_MADE)))
        _KEYS_MADE[cache_key] = (table, key)
    return key


def vnormal(mean: Any, sd: Any, site: float, *codes: Any) -> Any:
    """:func:`normal` over arrays: the instance's names as codes of the columnar vocabulary."""
    if CURRENT.get() is None:
        return mean + sd * 0.0
    x = _vbits(site, codes)
    u1 = ((x >> np.uint64(11)) + np.uint64(1)).astype(np.float64) * _UNIT
    u2 = (_vmix(x ^ np.uint64(_SECOND)) >> np.uint64(11)).astype(np.float64) * _UNIT
    return mean + sd * (np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * math.pi * u2))


def vuniform(lo: Any, hi: Any, site: float, *codes: Any) -> Any:
    """:func:`uniform` over arrays."""
    if CURRENT.get() is None:
        return lo + (hi - lo) * 0.5
    x = _vbits(site, codes)
    return lo + (hi - lo) * ((x >> np.uint64(11)).astype(np.float64) * _UNIT)


def normal(mean: float, sd: float, site: float, *key: object) -> float:
    """``(normal MEAN SD)`` at ``site`` for the instance ``key``: MEAN + SD * z."""
    d = CURRENT.get()
    if d is None:
        return mean + sd * 0.0  # (a name raises, as in arithmetic)
    assert isinstance(d, Draws)  # (a batch's draws are the columnar backend's)
    return mean + sd * d.normal(int(site), key)


def uniform(lo: float, hi: float, site: float, *key: object) -> float:
    """``(uniform LO HI)`` at ``site`` for the instance ``key``: LO + (HI - LO) * u, u in [0, 1)."""
    d = CURRENT.get()
    if d is None:
        return lo + (hi - lo) * 0.5
    assert isinstance(d, Draws)
    return lo + (hi - lo) * d.uniform(int(site), key)
