"""Helpers for tests over Zenoh on loopback: collect decoded samples and wait for a condition."""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable
from typing import Any

import zenoh

from pug_agent.transport.codec import DecodeError, Message, decode
from pug_agent.transport.topics import Topics


class Collector:
    """Decodes every sample of a subscription and wakes waiters; ``wait_for`` is bounded."""

    def __init__(self, session: zenoh.Session, key: str, robot: str = "R1") -> None:
        self.topics = Topics(robot)
        self.items: list[tuple[str, Message]] = []
        self.raw: list[tuple[str, bytes]] = []
        self._cond = threading.Condition()
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        payload = sample.payload.to_bytes()
        kind = self.topics.kind_of(key)
        with self._cond:
            self.raw.append((key, payload))
            if kind and kind != "alive":
                # a test may publish garbage on purpose; it stays in `raw`
                with contextlib.suppress(DecodeError):
                    self.items.append((key, decode(kind, payload, key)))
            self._cond.notify_all()

    def messages(self, cls: type[Any]) -> list[Any]:
        with self._cond:
            return [m for _, m in self.items if isinstance(m, cls)]

    def wait_for(self, pred: Callable[[Collector], bool], timeout: float = 10.0) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: pred(self), timeout)
