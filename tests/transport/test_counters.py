from __future__ import annotations

import logging

import pytest

from pug_agent.transport.codec import ControlMsg, encode
from pug_agent.transport.counters import Counters


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_counts_and_last_reason(caplog: pytest.LogCaptureFixture) -> None:
    clock = Clock()
    c = Counters(interval=1.0, clock=clock)
    good = encode(ControlMsg(0, 1.0, "R1", {"move-rate": 0.1}, publisher="test-1"))
    with caplog.at_level(logging.WARNING, logger="pug.transport"):
        assert c.decode("control", "pug/R1/control", good) is not None
        for _ in range(5):
            assert c.decode("control", "pug/R1/control", good[:-2]) is None
        clock.now = 2.0
        assert c.decode("control", "pug/R1/control", b"\xc1") is None
    count = c.get("pug/R1/control")
    assert (count.accepted, count.rejected) == (1, 6)
    assert "not msgpack" in count.last_reject
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 2  # rate-limited: the first, then one after the interval
    assert lines[0].startswith("reject on pug/R1/control: not msgpack")
    assert "(4 more rejects not logged)" in lines[1]
    assert set(c.snapshot()) == {"pug/R1/control"}


def test_wait_is_bounded() -> None:
    c = Counters()
    c.accept("t")
    assert c.wait("t", accepted=1)
    assert not c.wait("t", accepted=2, timeout=0.01)
