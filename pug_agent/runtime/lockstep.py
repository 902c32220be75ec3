"""Lockstep with a simulator: the agent runs on simulated time, one percept sample after the other.

With ``pug agent --lockstep`` (and ``pug sim --lockstep``) the simulator advances a tick only when the
agent's control for its last percepts has come, so the agent's clock is the simulated time that the
percepts carry (``time``), and every level runs on the belief thread, in a fixed order, on each sample:

1. belief processing (the sample's simulated time is also its arrival time, so percepts are never
   stale, and a restart is judged on simulated time);
2. task planning, when asked for (at start, when there is no plan) or at ``--task-rate``;
3. motion planning, when asked for (at start, after a restart, when monitoring sees the plan fail) or
   at ``--motion-rate``, no sooner than a fifth of its period after the previous run, as its loop does;
4. state processing, paced as in live runs (:class:`~pug_agent.runtime.loops.Pacer`, on simulated
   time): on a sample between two state cycles, the previous cycle's controls are sent again (note
   ``held``), so that every sample has its answer and the simulator can go on;
5. monitoring, at ``--monitor-rate``; a plan it asks for is made on the next sample.

Planning takes no simulated time: the simulator waits for the answer, however long the planner
thinks, and the planners' time budgets count simulated time, so they never cut a search short; their
step and node budgets and their own stopping rules end it, and those do not depend on the machine.
Whatever the load, a run with the same seed, world and knowledge is then the same run, sample for
sample.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

from pug_agent.runtime.board import PerceptSample
from pug_agent.runtime.cascade import Cascade
from pug_agent.runtime.loops import LoopStats, Pacer
from pug_agent.runtime.supervise import Guard
from pug_agent.skills import Controls

EPS = 1e-6  # seconds: simulated times closer than this are the same time (sums of float steps)
MIN_WOKEN = 0.2  # of a period: how soon after the previous run a woken planning level may run again


class Deadlines:
    """When a periodic level runs on a clock that moves only from sample to sample: at the first
    sample, then at the first sample at or past each deadline one ``period`` after the previous (the
    missed ones skipped), or earlier when woken, no sooner than ``min_interval`` after the previous
    run (an early run starts the deadlines again from itself).  ``period`` infinite: when woken only.
    """

    def __init__(self, period: float, min_interval: float = 0.0) -> None:
        self.period = period
        self.min_interval = min_interval
        self.deadline = -math.inf if math.isfinite(period) else math.inf
        self.last: float | None = None

    def due(self, t: float, woken: bool) -> bool:
        if t >= self.deadline - EPS:
            return True
        return woken and (self.last is None or t - self.last >= self.min_interval - EPS)

    def ran(self, t: float) -> None:
        self.last = t
        if not math.isfinite(self.period):
            return
        if t < self.deadline - EPS or not math.isfinite(self.deadline):  # woken early, or the first
            self.deadline = t
        while self.deadline <= t + EPS:
            self.deadline += self.period


class Lockstep:
    """Runs the levels of ``cascade`` after each sample's belief step, on simulated time."""

    def __init__(
        self,
        cascade: Cascade,
        rates: tuple[float, float, float, float],  # state, monitor, motion, task (0: on demand)
        guards: dict[str, Guard],
        stats: dict[str, LoopStats],
        wakes: tuple[threading.Event, threading.Event],  # (motion, task): the daemon's requests
        send: Callable[[Controls, PerceptSample | None, str], None],
    ) -> None:
        state, monitor, motion, task = rates
        self.cascade = cascade
        self.guards = guards
        self.stats = stats
        self.motion_wake, self.task_wake = wakes
        self.send = send
        self.pacer = Pacer(1.0 / state)
        self.monitor = Deadlines(1.0 / monitor)
        self.motion = Deadlines(1.0 / motion, MIN_WOKEN / motion)
        self.task = Deadlines(1.0 / task if task > 0 else math.inf)
        self.held = 0  # samples answered with the previous cycle's controls

    def _run(self, name: str, step: Callable[[], object]) -> None:
        start = time.monotonic()
        self.guards[name].call(step)
        self.stats[name].record(start, time.monotonic())

    def after(self, sample: PerceptSample) -> None:
        """The levels after the belief step of ``sample`` (its ``received`` is its simulated time)."""
        t, c = sample.received, self.cascade
        if self.task.due(t, self.task_wake.is_set()):
            self.task_wake.clear()
            self.task.ran(t)
            self._run("task", lambda: c.agenda(t))
        if self.motion.due(t, self.motion_wake.is_set()):
            self.motion_wake.clear()
            self.motion.ran(t)
            self._run("motion", lambda: self._plan(t))
        if t >= self.pacer.due(t, True) - EPS:
            self.pacer.ran(t, True)
            self._run("state", lambda: c.control(t))
        else:
            self.held += 1
            outcome = c.board.outcome
            controls = outcome.controls if outcome is not None else c.state.zero_controls()
            self.send(controls, sample, "held")
        if self.monitor.due(t, False):
            self.monitor.ran(t)
            self._run("monitor", lambda: c.check(t))

    def _plan(self, t: float) -> None:
        motion = self.cascade.motion
        before = (motion.discarded, motion.refused)
        self.cascade.plan(t, time.monotonic)  # wall-clock for the plan's own duration, reported
        if (motion.discarded, motion.refused) != before:  # made from what changed meanwhile: again
            self.motion_wake.set()
