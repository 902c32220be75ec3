"""Supervision without a network: guards, the decision that a process cannot go on, signal handlers."""

from __future__ import annotations

import logging
import os
import signal
import threading

import pytest

from pug_agent.runtime.loops import FakeClock, PeriodicLoop
from pug_agent.runtime.signal_relay import SignalRelay
from pug_agent.runtime.supervise import (
    MIN_FAILURES,
    STOP_SIGNALS,
    Guard,
    Signals,
    Supervisor,
    describe,
)
from pug_agent.transport.codec import MAX_TEXT, StatusMsg, decode, encode
from tests.transport.test_codec import PUB


def make(fatal_after: float = 1.0) -> tuple[Supervisor, FakeClock, list[str]]:
    clock = FakeClock(0.0)
    reasons: list[str] = []
    sup = Supervisor("test", fatal_after=fatal_after, on_fatal=reasons.append, clock=clock.now)
    return sup, clock, reasons


def boom() -> None:
    raise ValueError("bad cycle")


def test_a_failed_run_is_counted_kept_and_logged_and_the_next_runs_as_usual(
    caplog: pytest.LogCaptureFixture,
) -> None:
    sup, _, reasons = make()
    g = sup.guard("state")
    with caplog.at_level(logging.ERROR, logger="pug.supervise"):
        assert g.call(boom) is None
    assert g.snapshot().state == "failing" and g.errors == 1
    assert g.last_error == "ValueError: bad cycle" and g.last_error_stamp > 0
    assert "state: ValueError: bad cycle" in caplog.text and "Traceback" in caplog.text
    assert g.call(lambda: 42) == 42
    assert g.snapshot().state == "ok" and g.snapshot().errors == 1  # the count stays
    assert reasons == [] and sup.failure is None


def test_error_lines_are_rate_limited_and_say_how_many_were_not_logged(
    caplog: pytest.LogCaptureFixture,
) -> None:
    sup, clock, _ = make(fatal_after=1000.0)
    g = sup.guard("state")
    with caplog.at_level(logging.ERROR, logger="pug.supervise"):
        for _ in range(50):  # 50 failures within one second: one line
            g.call(boom)
            clock.advance(0.01)
        clock.advance(1.0)
        g.call(boom)
    lines = [r for r in caplog.records if r.name == "pug.supervise"]
    assert len(lines) == 2
    assert "(49 more not logged)" in lines[1].getMessage()
    assert g.errors == 51


def test_a_loop_failing_on_every_run_for_fatal_after_makes_the_process_fail_once() -> None:
    sup, clock, reasons = make(fatal_after=1.0)
    g = sup.guard("state")
    for _ in range(8):  # failures from 0 to 0.875 s: not yet
        g.call(boom)
        clock.advance(0.125)
    assert reasons == []
    g.call(boom)  # 1.0 s since the first failure of the series
    assert len(reasons) == 1 and "state has failed on every run for 1.0 s" in reasons[0]
    assert "ValueError: bad cycle" in reasons[0]
    assert sup.failed.is_set() and sup.failure == reasons[0]
    g.call(boom)
    assert len(reasons) == 1  # said once


def test_a_success_resets_the_series() -> None:
    sup, clock, reasons = make(fatal_after=1.0)
    g = sup.guard("state")
    for i in range(40):  # fails nine runs in ten, for 4 s: never every run for 1 s
        g.call(boom if i % 10 else (lambda: None))
        clock.advance(0.1)
    assert reasons == [] and g.errors == 36


def test_a_series_needs_a_few_runs_not_only_time() -> None:
    sup, clock, reasons = make(fatal_after=1.0)
    g = sup.guard("motion")
    g.call(boom)
    clock.advance(5.0)  # a slow loop: its second failure comes 5 s later
    g.call(boom)
    assert reasons == [] and MIN_FAILURES > 2
    clock.advance(5.0)
    g.call(boom)
    assert len(reasons) == 1


def test_handlers_are_never_fatal() -> None:
    sup, clock, reasons = make(fatal_after=0.1)
    handler = sup.handler("on-percepts", lambda sample: 1 / sample)
    for _ in range(1000):
        handler(0)
        clock.advance(0.01)
    assert reasons == []
    assert sup.health()["on-percepts"].errors == 1000
    assert sup.health()["on-percepts"].last_error == "ZeroDivisionError: division by zero"


def test_a_stalled_run_of_a_fatal_loop_fails_the_process() -> None:
    sup, clock, reasons = make()
    g = sup.guard("state", stall_after=5.0)
    slow = sup.guard("reload", fatal=False, stall_after=1.0)
    g.begin()
    slow.begin()
    clock.advance(4.0)
    assert sup.check() is None and g.snapshot().state == "ok"
    assert slow.snapshot().state == "stalled"  # reported, not fatal
    clock.advance(1.5)
    assert g.snapshot().state == "stalled"
    reason = sup.check()
    assert reason is not None and "state has not returned for 5.5 s (limit 5 s)" in reason
    assert reasons == [reason]


def test_a_supervised_thread_that_ends_or_dies_while_running_fails_the_process() -> None:
    sup, _, reasons = make()
    stop = threading.Event()
    t = sup.thread("belief", lambda: None, stop)
    t.start()
    t.join(5.0)
    assert reasons == ["thread belief ended while the process was running"]
    assert sup.health()["belief"].state == "failed"

    sup, _, reasons = make()

    def interrupted() -> None:
        raise KeyboardInterrupt  # a BaseException: no loop catches it

    t = sup.thread("state", interrupted, stop)
    t.start()
    t.join(5.0)
    assert reasons == ["thread state died: KeyboardInterrupt"]
    assert sup.health()["state"].errors == 1


def test_a_thread_that_ends_on_stop_is_stopped() -> None:
    sup, _, reasons = make()
    stop = threading.Event()
    stop.set()
    t = sup.thread("motion", lambda: None, stop)
    t.start()
    t.join(5.0)
    assert reasons == [] and sup.health()["motion"].state == "stopped"


def test_a_periodic_loop_under_a_guard_goes_on_and_reports() -> None:
    sup, clock, _ = make(fatal_after=100.0)
    n = [0]

    def step() -> None:
        n[0] += 1
        if n[0] % 2:
            raise RuntimeError(f"odd run {n[0]}")

    loop = PeriodicLoop("monitor", 0.1, step, threading.Event(), clock=clock, guard=sup.guard("monitor"))
    loop.run(iterations=10)
    h = sup.health()["monitor"]
    assert (n[0], h.errors, h.last_error, h.state) == (10, 5, "RuntimeError: odd run 9", "ok")


def test_health_goes_into_status_and_round_trips() -> None:
    sup, _, _ = make()
    sup.guard("state").call(boom)
    sup.guard("motion")
    msg = StatusMsg(0, 1.0, "agent", 2.0, health=sup.health(), publisher=PUB)
    back = decode("status", encode(msg))
    assert isinstance(back, StatusMsg)
    assert back.health["state"].state == "failing" and back.health["state"].errors == 1
    assert back.health["motion"].state == "ok" and back.health["motion"].last_error == ""


def test_describe_bounds_the_text_and_survives_a_broken_str() -> None:
    assert len(describe(ValueError("x" * 100_000))) == MAX_TEXT

    class BrokenError(Exception):
        def __str__(self) -> str:
            raise RuntimeError("no")

    assert describe(BrokenError()) == "BrokenError: <unprintable: RuntimeError>"
    assert describe(KeyError()) == "KeyError"


def test_stop_signals_cover_those_that_end_a_process_by_default() -> None:
    names = {s.name for s in STOP_SIGNALS}
    assert {"SIGINT", "SIGTERM", "SIGQUIT", "SIGUSR1", "SIGUSR2", "SIGALRM"} <= names
    assert "SIGHUP" not in names and "SIGKILL" not in names and "SIGSEGV" not in names


def test_signals_stop_or_reload_and_are_restored() -> None:
    before = signal.getsignal(signal.SIGUSR1)
    signals = Signals(reload=True)
    assert signals.install()
    try:
        os.kill(os.getpid(), signal.SIGHUP)
        assert signals.wake.wait(5.0)
        assert signals.take_hup() and not signals.take_hup() and not signals.stop.is_set()
        os.kill(os.getpid(), signal.SIGUSR1)
        assert signals.stop.wait(5.0)
        assert signals.received == ["SIGHUP", "SIGUSR1"]
    finally:
        signals.restore()
    assert signal.getsignal(signal.SIGUSR1) == before


def test_a_signal_that_comes_while_its_thread_holds_the_events_lock_is_still_relayed() -> None:
    # a handler runs on the main thread between two bytecodes, maybe inside wake.wait() or
    # wake.clear(), which hold the event's own lock: a handler that set the event there would wait
    # for its own thread forever (a storm of SIGHUP once hung an agent so)
    signals = Signals(reload=True)
    assert signals.install()
    try:
        handler = signal.getsignal(signal.SIGHUP)
        assert callable(handler)
        returned = threading.Event()

        def interrupted_inside_clear() -> None:
            with signals.wake._cond:  # type: ignore[attr-defined]  # as Event.clear holds it
                handler(signal.SIGHUP, None)
            returned.set()

        t = threading.Thread(target=interrupted_inside_clear, daemon=True)
        t.start()
        assert returned.wait(10.0), "the handler waited for a lock its own thread holds"
        assert signals.hup.wait(10.0) and signals.received == ["SIGHUP"]
    finally:
        signals.restore()


def test_a_storm_of_signals_is_relayed_in_order_and_a_failing_action_is_counted() -> None:
    got: list[str] = []
    last = threading.Event()

    def action(sig: signal.Signals) -> None:
        got.append(sig.name)
        if sig == signal.SIGUSR1:
            raise RuntimeError("an action that breaks")
        if sig == signal.SIGUSR2:
            last.set()

    relay = SignalRelay(dict.fromkeys((signal.SIGHUP, signal.SIGUSR1, signal.SIGUSR2), action))
    before = signal.getsignal(signal.SIGHUP)
    assert relay.install()
    try:
        for _ in range(200):
            os.kill(os.getpid(), signal.SIGHUP)
        os.kill(os.getpid(), signal.SIGUSR1)
        os.kill(os.getpid(), signal.SIGUSR2)
        assert last.wait(10.0)
    finally:
        relay.restore()
    assert got[-2:] == ["SIGUSR1", "SIGUSR2"] and set(got[:-2]) == {"SIGHUP"}  # the kernel may merge some
    assert relay.failures == 1 and signal.getsignal(signal.SIGHUP) == before


def test_signals_are_not_installed_off_the_main_thread() -> None:
    result: list[bool] = []
    t = threading.Thread(target=lambda: result.append(Signals().install()))
    t.start()
    t.join(5.0)
    assert result == [False]


def test_a_guard_alone_needs_no_supervisor() -> None:
    g = Guard("alone")
    for _ in range(10):
        g.call(boom)
    assert g.snapshot().errors == 10 and g.snapshot().state == "failing"


def test_a_failed_daemon_that_exits_by_itself_disarms_its_hard_exit() -> None:
    sup = Supervisor("test", exit_after=60.0)
    assert not sup.hard_exit_armed
    sup.fail("broken")
    assert sup.hard_exit_armed  # would end the process 60 s from now
    sup.exited()
    assert not sup.hard_exit_armed
