"""When the live agent counts an achievement as paid: confirmed on several readings, not one.

In a cycle, an achievement motive pays an instance on the first cycle its utility is non-zero (the
paper's rule, which mental simulation and planning keep: their percepts are predictions, without
noise).  Live percepts are measurements: one noisy reading can satisfy the motive's condition while the
world does not, and an achievement paid then is never paid again, so the agent would drop a goal it
has not reached.  So the live agent pays an achievement once its motive has paid on ``cycles``
consecutive state cycles, each on a *new* percept sample (a cycle that runs again on the same sample
neither counts nor breaks the streak); a cycle on which it would not pay starts the count again, and
so do stale percepts and a restart.  Until then the goal stays pending and the plan keeps pursuing it.
``cycles`` 1 is the paper's rule (``pug agent --confirm``; docs/semantics.md, "Achievements, live").
"""

from __future__ import annotations

from collections.abc import Hashable

from pug_agent.inference import InstanceKey
from pug_agent.motives import Ledger

DEFAULT_CYCLES = 3


class Confirmation:
    """Streaks of achievements that would pay; :meth:`settle` commits those confirmed."""

    def __init__(self, cycles: int = DEFAULT_CYCLES) -> None:
        if cycles < 1:
            raise ValueError(f"an achievement is confirmed on at least 1 cycle, got {cycles}")
        self.cycles = cycles
        self.streaks: dict[tuple[int, InstanceKey], int] = {}  # paid key -> new samples in a row
        self.sample: Hashable = None  # the last sample counted
        self.confirmed = 0

    def reset(self) -> None:
        """Stale percepts or a restart: no streak goes on across them."""
        self.streaks.clear()
        self.sample = None

    def settle(
        self, committed: Ledger, proposed: Ledger, sample: Hashable
    ) -> tuple[Ledger, tuple[InstanceKey, ...], tuple[InstanceKey, ...]]:
        """The ledger to keep after a cycle that started from ``committed`` and would leave
        ``proposed`` (on percept ``sample``), the instances confirmed now, and those still being
        confirmed."""
        new = proposed.paid - committed.paid
        if self.cycles == 1:
            return proposed, _keys(new), ()
        if sample != self.sample:
            self.sample = sample
            self.streaks = {k: self.streaks.get(k, 0) + 1 for k in new}
        else:  # the same reading again: it proves nothing more, and breaks nothing
            self.streaks = {k: n for k, n in self.streaks.items() if k in new}
        done = {k for k, n in self.streaks.items() if n >= self.cycles}
        for k in done:
            del self.streaks[k]
        self.confirmed += len(done)
        ledger = Ledger(committed.paid | done) if done else committed
        return ledger, _keys(done), _keys(set(self.streaks))


def _keys(paid: set[tuple[int, InstanceKey]]) -> tuple[InstanceKey, ...]:
    return tuple(sorted({k for _, k in paid}, key=str))
