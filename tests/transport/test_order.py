"""Order and freshness: only newer seq per publisher, stamps within the window, a new publisher restarts."""

from __future__ import annotations

import argparse
import math

import pytest

from pug_agent.transport.codec import ControlMsg, Reject, encode
from pug_agent.transport.counters import Counters
from pug_agent.transport.order import (
    DEFAULT_FUTURE,
    DEFAULT_PAST,
    MAX_PUBLISHERS,
    Order,
    Restart,
    Window,
    add_window_args,
    new_publisher_id,
    window_from_args,
)

NOW = 1_700_000_000.0
T = "pug/R1/control"


class Clock:
    def __init__(self) -> None:
        self.now = NOW

    def __call__(self) -> float:
        return self.now


def ctl(seq: int, publisher: str = "agent-a", stamp: float = NOW) -> ControlMsg:
    return ControlMsg(seq, stamp, "R1", {"move-rate": 0.01 * seq}, publisher=publisher)


def verdicts(order: Order, msgs: list[ControlMsg], topic: str = T) -> list[str]:
    out = []
    for m in msgs:
        v = order.admit(topic, m)
        out.append("ok" if v is None else "restart" if isinstance(v, Restart) else v.code)
    return out


def test_only_newer_messages_of_a_publisher_pass() -> None:
    order = Order(clock=Clock())
    msgs = [ctl(5), ctl(5), ctl(3), ctl(6), ctl(9), ctl(7), ctl(9), ctl(10)]
    assert verdicts(order, msgs) == ["ok", "stale", "stale", "ok", "ok", "stale", "stale", "ok"]
    assert order.current(T) == ("agent-a", 10)
    stale = order.admit(T, ctl(4))
    assert isinstance(stale, Reject) and "seq 4" in stale.reason and "not newer than 10" in stale.reason


def test_stamps_outside_the_window_are_dropped() -> None:
    clock = Clock()
    order = Order(Window(past=1.0, future=0.5), clock=clock)
    got = verdicts(
        order,
        [
            ctl(1, stamp=NOW - 3600.0),  # an hour old
            ctl(2, stamp=NOW + 86400.0),  # a day ahead
            ctl(3, stamp=NOW - 1.01),
            ctl(4, stamp=NOW + 0.51),
            ctl(5, stamp=NOW - 0.99),  # inside, each side
            ctl(6, stamp=NOW + 0.49),
        ],
    )
    assert got == ["stamp-old", "stamp-future", "stamp-old", "stamp-future", "ok", "ok"]
    old = order.admit(T, ctl(7, stamp=NOW - 5.0))
    assert isinstance(old, Reject) and "5.000 s before" in old.reason and "--stamp-past" in old.reason
    # a dropped message changes nothing: seq 1 to 4 were never accepted, so 5 was the first
    assert order.current(T) == ("agent-a", 6)


def test_a_new_publisher_is_a_restart_and_the_old_one_cannot_replay() -> None:
    seen: list[Restart] = []
    order = Order(clock=Clock(), on_restart=seen.append)
    assert verdicts(order, [ctl(0, "sim-1"), ctl(1000, "sim-1")]) == ["ok", "ok"]
    assert seen == []  # the first publisher of a topic is no restart
    assert verdicts(order, [ctl(0, "sim-2"), ctl(1, "sim-2")]) == ["restart", "ok"]
    assert seen == [Restart(T, "sim-1", "sim-2")]
    assert order.current(T) == ("sim-2", 1)
    # a replay of the old publisher's messages is still stale; a newer one of it passes (no restart)
    assert verdicts(order, [ctl(1000, "sim-1"), ctl(999, "sim-1"), ctl(1001, "sim-1")]) == [
        "stale",
        "stale",
        "ok",
    ]
    assert len(seen) == 1
    # topics are independent
    assert verdicts(order, [ctl(0, "sim-1")], topic="pug/R1/percepts") == ["ok"]


def test_publishers_remembered_are_bounded() -> None:
    order = Order(clock=Clock())
    for i in range(MAX_PUBLISHERS + 1):
        assert order.admit(T, ctl(100, f"p-{i}")) is not None or i == 0
    # the first was forgotten: its old seq passes again, as a new publisher; the second is remembered
    assert verdicts(order, [ctl(100, "p-0"), ctl(100, "p-2")]) == ["restart", "stale"]


def test_a_failing_restart_callback_does_not_lose_the_message(caplog: pytest.LogCaptureFixture) -> None:
    def broken(r: Restart) -> None:
        raise RuntimeError("the receiver's reaction failed")

    order = Order(clock=Clock(), on_restart=broken)
    assert verdicts(order, [ctl(0, "a"), ctl(0, "b")]) == ["ok", "restart"]
    assert order.current(T) == ("b", 0)
    assert any("on_restart" in r.getMessage() for r in caplog.records)


def test_counters_count_stale_far_and_restarts() -> None:
    clock = Clock()
    c = Counters(clock=clock)
    order = Order(clock=clock)
    sent = [ctl(3), ctl(3), ctl(1), ctl(4, stamp=NOW - 60.0), ctl(5, stamp=NOW + 60.0), ctl(0, "agent-b")]
    got = [c.decode("control", T, encode(m), order=order) for m in sent]
    assert [m is not None for m in got] == [True, False, False, False, False, True]
    count = c.get(T)
    assert (count.accepted, count.rejected, count.restarts) == (2, 4, 1)
    assert count.reasons == {"stale": 2, "stamp-old": 1, "stamp-future": 1}


def test_windows_and_flags() -> None:
    assert Window() == Window(DEFAULT_PAST, DEFAULT_FUTURE) == Window(1.0, 1.0)
    Window(math.inf, math.inf)  # each side may be turned off
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError, match="--stamp-past must be a positive number"):
            Window(past=bad)
    p = argparse.ArgumentParser()
    add_window_args(p)
    assert window_from_args(p.parse_args([])) == Window()
    assert window_from_args(p.parse_args(["--stamp-past", "30", "--stamp-future", "inf"])) == Window(
        30.0, math.inf
    )
    with pytest.raises(ValueError, match="--stamp-future"):
        window_from_args(p.parse_args(["--stamp-future", "0"]))


def test_the_daemons_refuse_a_bad_window(capsys: pytest.CaptureFixture[str]) -> None:
    from pug_agent.cli import main

    assert main(["sim", "--stamp-past", "-1", "--no-multicast-scouting"]) == 2
    assert "--stamp-past must be a positive number of seconds" in capsys.readouterr().err
    assert main(["agent", "--stamp-future", "nan", "--no-multicast-scouting"]) == 2
    assert "--stamp-future must be a positive number of seconds" in capsys.readouterr().err


def test_publisher_ids_are_fresh_names() -> None:
    ids = {new_publisher_id("sim") for _ in range(1000)}
    assert len(ids) == 1000
    assert all(i.startswith("sim-") and len(i) == 20 for i in ids)
    ctl(0, next(iter(ids)))  # a valid name in an envelope
    assert len(new_publisher_id("p" * 64)) <= 64
    with pytest.raises(ValueError):
        new_publisher_id("no spaces")
