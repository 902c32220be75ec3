"""When do percepts *restart*: the rule that makes the agent drop its plan and plan afresh.

A plan is made from one state of the world.  When the percepts resume after an outage (a simulator
restarted, a sensor reconnected) or the world jumped, the robot may be anywhere: the old plan can drive
it into an obstacle.  :func:`discontinuity` compares two consecutive accepted percept samples and says
why the second one starts a new *epoch*, or None:

* **an outage**: the second arrived more than ``gap`` seconds after the first (``gap`` is the agent's
  ``--stale-after``: the state level has declared the percepts stale by then);
* **a new publisher**: the samples' publisher ids differ (when the transport tells them);
* **a restarted sequence**: the second's ``seq`` is not above the first's (a publisher that starts
  again counts from 0; a replay from the same publisher never gets this far, since the transport drops
  it as stale);
* **a jump in the sender's time**: the stamps differ by more than ``gap`` either way (the sender
  paused, or its clock was reset).

The first sample of all is not a restart: the agent plans from it anyway.  A world that changes without
any of these signs (a robot carried by hand while its sensor keeps publishing) is left to execution
monitoring, which sees the plan fail.
"""

from __future__ import annotations

from typing import Protocol


class Sample(Protocol):
    @property
    def seq(self) -> int: ...

    @property
    def stamp(self) -> float: ...

    @property
    def received(self) -> float: ...

    @property
    def source(self) -> str: ...


def discontinuity(previous: Sample | None, sample: Sample, gap: float) -> str | None:
    """Why ``sample`` starts a new epoch after ``previous`` (see the module's rules), or None."""
    if previous is None:
        return None
    waited = sample.received - previous.received
    if waited > gap:
        return f"percepts resumed after {waited:.2f} s without any"
    if sample.source != previous.source:
        return f"percepts from a new publisher ({sample.source or 'unknown'})"
    if sample.seq <= previous.seq:
        return f"percepts restarted (seq {sample.seq} after {previous.seq})"
    jump = sample.stamp - previous.stamp
    if abs(jump) > gap:
        return f"percept stamps jumped by {jump:+.2f} s"
    return None
