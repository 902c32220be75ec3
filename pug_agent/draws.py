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
from dataclasses import dataclass, field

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
def instance_key(values: tuple[object, ...]) -> int:
    """A 64-bit number for the values of a rule's arguments (names or numbers), the same on every
    run (Python's own ``hash`` of a string changes from process to process)."""
    text = "\x1f".join(v if isinstance(v, str) else f"#{float(v)!r}" for v in values)  # type: ignore[arg-type]  # a name or a number
    return int.from_bytes(hashlib.blake2b(text.encode("utf-8"), digest_size=8).digest(), "little")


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


CURRENT: contextvars.ContextVar[Draws | None] = contextvars.ContextVar("pug_draws", default=None)


def normal(mean: float, sd: float, site: float, *key: object) -> float:
    """``(normal MEAN SD)`` at ``site`` for the instance ``key``: MEAN + SD * z."""
    d = CURRENT.get()
    if d is None:
        return mean + sd * 0.0  # (a name raises, as in arithmetic)
    return mean + sd * d.normal(int(site), key)


def uniform(lo: float, hi: float, site: float, *key: object) -> float:
    """``(uniform LO HI)`` at ``site`` for the instance ``key``: LO + (HI - LO) * u, u in [0, 1)."""
    d = CURRENT.get()
    if d is None:
        return lo + (hi - lo) * 0.5
    return lo + (hi - lo) * d.uniform(int(site), key)
