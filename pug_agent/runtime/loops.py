"""Timed loops on ``time.monotonic()`` deadlines.

A :class:`PeriodicLoop` calls its step at ``start, start + T, start + 2T, ...``:
each deadline is the previous deadline plus the period, never "now plus the
period", so the loop does not drift however long its steps take.  A step that
ends after the next deadline is an *overrun*; the deadlines it missed are
*skipped* (not run late in a burst) and counted.  A loop can also be *woken*
early (motion planning when monitoring sees the plan fail); an early run
re-phases the deadlines from its own start.

A :class:`ReactiveLoop` runs its step when new input comes (state processing on each new belief
state), with its period as both a ceiling (no two runs on new input closer than a period) and a
floor (a run a period after the previous one when no input comes).

Loops take a :class:`Clock`, so tests drive them with :class:`FakeClock` and
never sleep.  :class:`LoopStats` keeps the last periods and step durations for
the jitter figures (median and p99) that ``status`` and the benchmark report.
Each step runs under a :class:`~pug_agent.runtime.supervise.Guard`: an exception is
counted and logged there (``status`` -> ``health``) and the loop goes on.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from pug_agent.runtime.supervise import Guard

STATS_WINDOW = 2000  # periods kept for the jitter figures


class Clock(Protocol):
    def now(self) -> float:
        """Seconds on a monotonic clock."""
        ...

    def wait(self, event: threading.Event, timeout: float) -> bool:
        """Wait until ``event`` is set or ``timeout`` seconds pass; True when it was set."""
        ...


class MonotonicClock:
    """The real clock: ``time.monotonic`` and ``Event.wait``."""

    def now(self) -> float:
        return time.monotonic()

    def wait(self, event: threading.Event, timeout: float) -> bool:
        return event.wait(max(0.0, timeout))


class FakeClock:
    """A clock for tests: waiting advances time at once; steps advance it with :meth:`advance`."""

    def __init__(self, start: float = 1000.0) -> None:
        self.t = start

    def now(self) -> float:
        return self.t

    def advance(self, dt: float) -> None:
        if dt < 0:
            raise ValueError(f"time only goes forward, got {dt}")
        self.t += dt

    def wait(self, event: threading.Event, timeout: float) -> bool:
        if event.is_set():
            return True
        self.t += max(0.0, timeout)
        return event.is_set()


def percentile(values: list[float], q: float) -> float:
    """The q-th percentile (0..100) by nearest rank; NaN for no values."""
    if not values:
        return math.nan
    s = sorted(values)
    rank = max(1, math.ceil(q / 100.0 * len(s)))
    return s[min(rank, len(s)) - 1]


@dataclass
class LoopStats:
    """What a loop has done: runs, overruns, skipped deadlines, recent periods and durations."""

    name: str
    period: float
    runs: int = 0
    overruns: int = 0
    skipped: int = 0
    woken: int = 0

    def __post_init__(self) -> None:
        self.periods: deque[float] = deque(maxlen=STATS_WINDOW)
        self.durations: deque[float] = deque(maxlen=STATS_WINDOW)
        self._last_start: float | None = None
        self._lock = threading.Lock()

    def record(self, start: float, end: float) -> None:
        with self._lock:
            if self._last_start is not None:
                self.periods.append(start - self._last_start)
            self._last_start = start
            self.durations.append(end - start)
            self.runs += 1

    def reset_window(self) -> None:
        """Forget the recent periods and durations (to measure a new phase)."""
        with self._lock:
            self.periods.clear()
            self.durations.clear()
            self._last_start = None

    def summary(self) -> dict[str, Any]:
        """Plain data: rates, jitter (|period - nominal|) median, p99 and the largest, in milliseconds."""
        with self._lock:
            periods = list(self.periods)
            durations = list(self.durations)
        jitter = [abs(p - self.period) for p in periods] if self.period > 0 else []
        mean_period = sum(periods) / len(periods) if periods else math.nan

        def ms(x: float) -> float | None:
            return None if math.isnan(x) else round(x * 1000.0, 4)

        return {
            "name": self.name,
            "period_ms": ms(self.period) if self.period > 0 else None,
            "rate_hz": round(1.0 / mean_period, 3) if periods and mean_period > 0 else None,
            "runs": self.runs,
            "overruns": self.overruns,
            "skipped": self.skipped,
            "woken": self.woken,
            "period_median_ms": ms(percentile(periods, 50)),
            "period_p99_ms": ms(percentile(periods, 99)),
            "jitter_median_ms": ms(percentile(jitter, 50)),
            "jitter_p99_ms": ms(percentile(jitter, 99)),
            "jitter_max_ms": ms(max(jitter)) if jitter else None,
            "step_median_ms": ms(percentile(durations, 50)),
            "step_p99_ms": ms(percentile(durations, 99)),
        }


Step = Callable[[], object]


class PeriodicLoop:
    """Run ``step`` every ``period`` seconds on deadlines, until ``stop`` is set.

    ``wake`` (optional) runs the step before its deadline; ``min_interval``
    bounds how soon after the previous start a wake may run it.  Each step runs
    under ``guard`` (one of its own when none is given): an exception is counted
    and logged there and the loop goes on, so a bad cycle never ends it.
    """

    def __init__(
        self,
        name: str,
        period: float,
        step: Step,
        stop: threading.Event,
        *,
        clock: Clock | None = None,
        wake: threading.Event | None = None,
        min_interval: float = 0.0,
        guard: Guard | None = None,
    ) -> None:
        if not period > 0 or not math.isfinite(period):
            raise ValueError(f"loop {name}: period must be a positive number of seconds, got {period}")
        self.name = name
        self.period = period
        self.step = step
        self.stop = stop
        self.clock: Clock = clock or MonotonicClock()
        self.wake = wake
        self.min_interval = min_interval
        self.guard = guard or Guard(name, clock=self.clock.now)
        self.stats = LoopStats(name, period)

    def _wait_until(self, deadline: float, last_start: float | None) -> bool:
        """Wait for the deadline (or a wake); False when the loop must stop."""
        clock = self.clock
        while not self.stop.is_set():
            now = clock.now()
            if now >= deadline:
                return True
            wake = self.wake
            if wake is not None and wake.is_set():
                if last_start is None or now - last_start >= self.min_interval:
                    wake.clear()
                    self.stats.woken += 1
                    return True
                # too soon after the previous run: wait out the minimum interval
                clock.wait(self.stop, min(deadline, last_start + self.min_interval) - now)
                continue
            if wake is None:
                clock.wait(self.stop, deadline - now)
            else:
                # a wake must interrupt the wait, and so must stop: poll both
                if clock.wait(wake, min(deadline - now, 0.05)):
                    continue
        return False

    def run(self, iterations: int | None = None) -> LoopStats:
        """Run until stopped (or for ``iterations`` steps, for tests); return the stats."""
        clock = self.clock
        deadline = clock.now()
        last_start: float | None = None
        n = 0
        while iterations is None or n < iterations:
            if not self._wait_until(deadline, last_start):
                break
            start = clock.now()
            if start < deadline:  # woken early: re-phase from this run
                deadline = start
            self.guard.call(self.step)
            end = clock.now()
            self.stats.record(start, end)
            n += 1
            deadline += self.period
            if end > deadline:
                self.stats.overruns += 1
                missed = math.floor((end - deadline) / self.period) + 1
                self.stats.skipped += missed
                deadline += missed * self.period
            last_start = start
        return self.stats


POLL = 0.05  # seconds: how often a loop waiting for its input looks whether it must stop
JITTER_TOLERANCE = 0.25  # of a period: how early input may come and still be answered at once
BURST = 2.0  # periods' worth of runs a reactive loop may save up (it never runs faster on average)

class Pacer:
    """When a step that reacts to input may run: the rule of :class:`ReactiveLoop`, on any clock.

    Ceiling: runs on new input at most once per ``period`` on average, by a token bucket (one token
    per period, at most :data:`BURST` saved up, one spent per run), and never two closer than three
    quarters of a period.  Input that comes at the rate is then answered at once, early or late by
    jitter, and a late one does not delay the next (nothing here keeps a phase that a hiccup could
    push back for good, as a theoretical arrival time would).  Floor: a run ``period`` after the
    previous one of any kind when no input comes.  The lockstep driver applies it on simulated time.
    """

    def __init__(self, period: float) -> None:
        self.period = period
        self.min_gap = (1.0 - JITTER_TOLERANCE) * period
        self.tokens = BURST
        self.at: float | None = None  # when ``tokens`` was counted
        self.last_input = -math.inf  # the start of the previous run on new input
        self.last_run: float | None = None

    def _tokens(self, now: float) -> float:
        if self.at is None:
            return self.tokens
        return min(BURST, self.tokens + (now - self.at) / self.period)

    def due(self, now: float, pending: bool) -> float:
        """When the next run may start: on the ``pending`` new input, or (none) at the floor."""
        if pending:
            short = max(0.0, 1.0 - self._tokens(now)) * self.period  # until a token is there
            return max(self.last_input + self.min_gap, now + short)
        return now if self.last_run is None else self.last_run + self.period

    def ran(self, start: float, on_input: bool) -> None:
        if on_input:
            self.tokens, self.at = self._tokens(start) - 1.0, start
            self.last_input = start
        self.last_run = start


Source = Callable[[float], bool]
"""``source(timeout)``: wait at most ``timeout`` seconds for new input and take it (the agent: decode
the newest percepts and infer beliefs); True when new input was taken."""


class ReactiveLoop:
    """Run ``step`` as soon as new input comes from ``source``, bounded by ``period``, until ``stop``.

    * **ceiling**: runs on new input come at most once per ``period`` on average (a token bucket of
      :data:`BURST` periods), never two closer than three quarters of a period (:class:`Pacer`).
      Input that comes at the loop's rate, early or late by jitter, is answered at once, and a late
      one does not delay the next; input that comes sooner waits (newer input is taken meanwhile, so
      the step sees the newest);
    * **floor**: when no input comes, a run starts ``period`` after the previous run of any kind (a
      deadline: the step sees that its input has grown old).

    The step runs on the thread that takes the input, right after it (no hand-over between
    threads).  The first run is at once.  Each step runs under ``guard``, as in
    :class:`PeriodicLoop`; a step longer than the period is an overrun.  ``stats.woken`` counts the
    runs on new input.
    """

    def __init__(
        self,
        name: str,
        period: float,
        step: Step,
        stop: threading.Event,
        source: Source,
        *,
        clock: Clock | None = None,
        guard: Guard | None = None,
    ) -> None:
        if not period > 0 or not math.isfinite(period):
            raise ValueError(f"loop {name}: period must be a positive number of seconds, got {period}")
        self.name = name
        self.period = period
        self.step = step
        self.stop = stop
        self.source = source
        self.clock: Clock = clock or MonotonicClock()
        self.guard = guard or Guard(name, clock=self.clock.now)
        self.stats = LoopStats(name, period)

    def run(self, iterations: int | None = None) -> LoopStats:
        """Run until stopped (or for ``iterations`` steps, for tests); return the stats."""
        clock, pacer = self.clock, Pacer(self.period)
        pending = False  # new input not run on yet
        n = 0
        while (iterations is None or n < iterations) and not self.stop.is_set():
            now = clock.now()
            due = pacer.due(now, pending)
            if now < due:
                if self.source(min(due - now, POLL)):
                    pending = True
                continue
            pacer.ran(now, pending)
            if pending:
                self.stats.woken += 1
                pending = False
            self.guard.call(self.step)
            end = clock.now()
            self.stats.record(now, end)
            if end - now > self.period:
                self.stats.overruns += 1
            n += 1
        return self.stats
