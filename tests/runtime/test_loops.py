"""Deadline loops, driven by a fake clock: no sleeps, no threads."""

from __future__ import annotations

import itertools
import threading
from typing import Any

import pytest

from pug_agent.runtime.loops import FakeClock, LoopStats, PeriodicLoop, percentile
from pug_agent.runtime.supervise import Guard


def make(period: float, durations: list[float], **kw: object) -> tuple[PeriodicLoop, list[float], FakeClock]:
    clock = FakeClock(0.0)
    starts: list[float] = []
    it = iter(durations)

    def step() -> None:
        starts.append(clock.now())
        clock.advance(next(it, 0.0))

    loop = PeriodicLoop("t", period, step, threading.Event(), clock=clock, **kw)  # type: ignore[arg-type]
    return loop, starts, clock


def test_deadlines_do_not_drift_with_step_time() -> None:
    loop, starts, _ = make(0.05, [0.01] * 100)
    stats = loop.run(iterations=100)
    assert starts == pytest.approx([i * 0.05 for i in range(100)])
    assert stats.overruns == 0 and stats.skipped == 0 and stats.runs == 100
    s = stats.summary()
    assert s["jitter_p99_ms"] == pytest.approx(0.0, abs=1e-6)
    assert s["rate_hz"] == pytest.approx(20.0)


def test_overrun_skips_missed_deadlines_and_keeps_the_phase() -> None:
    # the third step takes 0.12 s: deadlines 0.15 and 0.2 are missed, the next run is at 0.25
    loop, starts, _ = make(0.05, [0.0, 0.0, 0.12, 0.0, 0.0])
    stats = loop.run(iterations=5)
    assert starts == pytest.approx([0.0, 0.05, 0.10, 0.25, 0.30])
    assert stats.overruns == 1
    assert stats.skipped == 2


def test_step_ending_on_the_deadline_is_not_an_overrun() -> None:
    loop, starts, _ = make(0.5, [0.5, 0.5, 0.5])
    stats = loop.run(iterations=3)
    assert starts == pytest.approx([0.0, 0.5, 1.0])
    assert stats.overruns == 0


def test_stop_event_ends_the_loop() -> None:
    clock = FakeClock(0.0)
    stop = threading.Event()
    count = [0]

    def step() -> None:
        count[0] += 1
        if count[0] == 7:
            stop.set()

    stats = PeriodicLoop("s", 0.1, step, stop, clock=clock).run()
    assert count[0] == 7 and stats.runs == 7


def test_wake_runs_early_and_rephases() -> None:
    clock = FakeClock(0.0)
    wake = threading.Event()
    starts: list[float] = []

    def step() -> None:
        starts.append(clock.now())
        if len(starts) == 1:
            clock.advance(0.3)  # the step itself asks for a re-plan, 0.3 s into a 1 s period
            wake.set()

    loop = PeriodicLoop("p", 1.0, step, threading.Event(), clock=clock, wake=wake)
    loop.run(iterations=3)
    assert starts == pytest.approx([0.0, 0.3, 1.3])
    assert loop.stats.woken == 1


def test_wake_respects_min_interval() -> None:
    clock = FakeClock(0.0)
    wake = threading.Event()
    starts: list[float] = []

    def step() -> None:
        starts.append(clock.now())
        wake.set()  # always wants to run again at once

    loop = PeriodicLoop("p", 1.0, step, threading.Event(), clock=clock, wake=wake, min_interval=0.25)
    loop.run(iterations=4)
    assert starts == pytest.approx([0.0, 0.25, 0.5, 0.75])


def test_a_failing_step_is_counted_and_the_loop_goes_on() -> None:
    clock = FakeClock(0.0)
    n = [0]

    def step() -> None:
        n[0] += 1
        if n[0] == 2:
            raise ValueError("bad cycle")

    guard = Guard("e", clock=clock.now)
    loop = PeriodicLoop("e", 0.1, step, threading.Event(), clock=clock, guard=guard)
    stats = loop.run(iterations=4)
    assert stats.runs == 4 and n[0] == 4
    assert guard.errors == 1 and guard.last_error == "ValueError: bad cycle"
    assert guard.snapshot().state == "ok"  # the runs after it succeeded


def test_jitter_figures() -> None:
    stats = LoopStats("j", 0.1)
    for t, d in [(0.0, 0.01), (0.1, 0.01), (0.21, 0.01), (0.3, 0.01)]:
        stats.record(t, t + d)
    s = stats.summary()
    assert s["runs"] == 4
    assert s["jitter_median_ms"] == pytest.approx(10.0)
    assert s["period_p99_ms"] == pytest.approx(110.0)
    assert percentile([], 50) != percentile([], 50)  # NaN


def test_bad_period_is_refused() -> None:
    with pytest.raises(ValueError, match="positive"):
        PeriodicLoop("x", 0.0, lambda: None, threading.Event())
    with pytest.raises(ValueError, match="positive"):
        PeriodicLoop("x", float("nan"), lambda: None, threading.Event())


# --------------------------------------------------------------------------- reacting to input


class Arrivals(FakeClock):
    """A fake clock on which input arrives at given times: a wait that reaches an arrival sets ``wake``
    then (and returns there, as a real wait would)."""

    def __init__(self, times: list[float], wake: threading.Event) -> None:
        super().__init__(0.0)
        self.pending = sorted(times)
        self.arrived: list[float] = []
        self.wake = wake

    def wait(self, event: threading.Event, timeout: float) -> bool:
        if event.is_set():
            return True
        until = self.t + max(0.0, timeout)
        while self.pending and self.pending[0] <= until:
            at = self.pending.pop(0)
            self.t = max(self.t, at)  # input that came during a step is seen when the step is done
            self.arrived.append(at)
            self.wake.set()
            if event.is_set():
                return True
        self.t = until
        return event.is_set()


def reactive(
    times: list[float], iterations: int, period: float = 0.05
) -> tuple[list[tuple[float, float]], Any]:
    """(start, newest input seen) of each run of a reactive loop fed input at ``times``; and its stats."""
    from pug_agent.runtime.loops import ReactiveLoop

    wake = threading.Event()
    clock = Arrivals(times, wake)
    runs: list[tuple[float, float]] = []

    def step() -> None:
        runs.append((clock.now(), clock.arrived[-1] if clock.arrived else -1.0))
        clock.advance(0.001)  # the step's own compute

    def source(timeout: float) -> bool:
        if clock.wait(wake, timeout):
            wake.clear()
            return True
        return False

    loop = ReactiveLoop("state", period, step, threading.Event(), source, clock=clock)
    return runs, loop.run(iterations=iterations)


def test_a_reactive_loop_runs_on_each_input_at_once_when_it_comes_at_the_rate() -> None:
    # input at 20 Hz with a little jitter either way: every input runs at once (or, when a hair early
    # for the ceiling, at the ceiling), never a period late
    times = [0.003 + 0.05 * k + (0.0004 if k % 2 else -0.0004) for k in range(10)]
    runs, stats = reactive(times, iterations=16)
    reacted: dict[float, float] = {}  # each input: the first run that saw it
    for start, seen in runs:
        if seen >= 0:
            reacted.setdefault(seen, start)
    assert sorted(reacted) == pytest.approx(times)
    assert max(start - seen for seen, start in reacted.items()) < 0.002
    assert stats.woken == 10


def test_faster_input_runs_at_most_once_a_period_on_average_on_the_newest() -> None:
    times = [0.001 + 0.02 * k for k in range(100)]  # 50 Hz input, a 20 Hz loop
    runs, stats = reactive(times, iterations=35)
    starts = [start for start, _ in runs]
    gaps = [b - a for a, b in itertools.pairwise(starts[1:])]
    assert min(gaps) >= 0.75 * 0.05 - 1e-9  # never closer than three quarters of a period
    assert gaps[-10:] == pytest.approx([0.05] * 10)  # once the saved-up run is spent: the rate itself
    for n, start in enumerate(starts[1:], 1):  # never more than the rate allows, with one run saved up
        assert n <= (start - starts[1]) / 0.05 + 2 + 1e-9
    for start, seen in runs[1:]:
        assert start - 0.02 < seen <= start  # the newest input, at most one input period old
    assert stats.woken == 34


def test_a_late_input_does_not_delay_the_ones_after_it() -> None:
    # 20 Hz input; the fifth comes 30 ms late (a hiccup of the sender or the network), the rest on time
    times = [0.003 + 0.05 * k + (0.03 if k == 4 else 0.0) for k in range(16)]
    runs, _ = reactive(times, iterations=40)
    reacted: dict[float, float] = {}
    for start, seen in runs:
        if seen >= 0:
            reacted.setdefault(seen, start)
    late = [reacted[t] - t for t in times[7:]]  # two inputs after the hiccup, and on
    assert max(late) < 0.002, late  # answered at once again (a shaper's phase would keep them 18 ms late)


def test_without_input_the_floor_runs_it_once_a_period() -> None:
    runs, stats = reactive([0.12], iterations=6)
    starts = [start for start, _ in runs]
    assert starts == pytest.approx([0.0, 0.05, 0.10, 0.12, 0.17, 0.22])  # floor, floor, input, floor...
    assert stats.woken == 1 and stats.overruns == 0
