"""The memory of PID skills: what an intention carries from one cycle to the next.

A skill whose ``:control`` uses ``$mismatch-integral`` or ``$mismatch-rate`` keeps, per
intention (skill and arguments), the integral of its mismatch and the mismatch of its last
cycle.  The unit of time is the state cycle, the unit processes predict in:

- ``I_t = min(I_{t-1} + e_t, L)``: the mismatch summed over the intention's cycles, this one
  included, held within the skill's ``:integral-limit`` ``L`` (a mismatch is never negative, so
  without the bound the integral would only grow: anti-windup);
- ``D_t = e_t - e_{t-1}``, and 0 on the intention's first cycle (no derivative kick).

The memory is an input and an output of a cycle (:meth:`pug_agent.cycle.Interpreter.cycle`):
the cycle stays a pure function, and whoever runs cycles one after another (the live state
level, a mental simulation, a planner's rollouts) carries it.  The memory out of a cycle holds
the intentions of that cycle only, so an intention that leaves the current set starts again
from 0 when it is taken up again (docs/semantics.md, "PID skills").
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from pug_agent.skills import Intention


@dataclass(frozen=True, slots=True)
class Track:
    """One intention's memory after a cycle: a PID skill's integral, mismatch and rate of that
    cycle; a composite skill's mismatch and the parts it has done (:mod:`pug_agent.hierarchy`)."""

    integral: float
    mismatch: float
    rate: float = 0.0
    done: tuple[int, ...] = ()  # a composite's parts done, by position


Memory = Mapping[Intention, Track]
NONE: Memory = {}


def advance(prior: Track | None, mismatch: float, limit: float) -> Track:
    """This cycle's track from the last one (None: the intention's first cycle)."""
    if prior is None:
        return Track(min(mismatch, limit), mismatch, 0.0)
    return Track(min(prior.integral + mismatch, limit), mismatch, mismatch - prior.mismatch)
