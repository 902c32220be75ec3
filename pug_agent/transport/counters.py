"""Counts of messages accepted and rejected per topic, and a rate-limited log line per reject.

``Counters.decode(kind, topic, payload)`` is the boundary every subscriber goes through: it returns the
typed message, or counts the reject, logs ``reject on TOPIC: REASON`` (at most one line per topic per
``interval`` seconds, saying how many were not logged) and returns None.  Bad input never raises out of
it.  Thread-safe: Zenoh callbacks run on their own threads.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

from pug_agent.transport.codec import DecodeError, Message, TopicCount, decode

log = logging.getLogger("pug.transport")


class Counters:
    def __init__(
        self,
        interval: float = 1.0,
        logger: logging.Logger | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._lock = threading.Condition()
        self._counts: dict[str, list[int]] = {}  # topic -> [accepted, rejected]
        self._last: dict[str, str] = {}
        self._logged_at: dict[str, float] = {}
        self._unlogged: dict[str, int] = {}
        self.interval = interval
        self.log = logger or log
        self.clock = clock

    def accept(self, topic: str) -> None:
        with self._lock:
            self._counts.setdefault(topic, [0, 0])[0] += 1
            self._lock.notify_all()

    def reject(self, topic: str, reason: str) -> None:
        with self._lock:
            self._counts.setdefault(topic, [0, 0])[1] += 1
            self._last[topic] = reason
            self._lock.notify_all()
            now = self.clock()
            last = self._logged_at.get(topic)
            if last is not None and now - last < self.interval:
                self._unlogged[topic] = self._unlogged.get(topic, 0) + 1
                return
            self._logged_at[topic] = now
            skipped = self._unlogged.pop(topic, 0)
        more = f" ({skipped} more rejects not logged)" if skipped else ""
        self.log.warning("reject on %s: %s%s", topic, reason, more)

    def decode(self, kind: str, topic: str, payload: bytes) -> Message | None:
        """The message, or None after counting and logging why it was rejected."""
        try:
            msg = decode(kind, payload, topic)
        except DecodeError as exc:
            self.reject(topic, exc.reason)
            return None
        self.accept(topic)
        return msg

    def get(self, topic: str) -> TopicCount:
        with self._lock:
            a, r = self._counts.get(topic, (0, 0))
            return TopicCount(a, r, self._last.get(topic, ""))

    def wait(self, topic: str, accepted: int = 0, rejected: int = 0, timeout: float = 10.0) -> bool:
        """Wait until ``topic`` has at least ``accepted`` and ``rejected`` messages (bounded)."""

        def done() -> bool:
            a, r = self._counts.get(topic, (0, 0))
            return a >= accepted and r >= rejected

        with self._lock:
            return self._lock.wait_for(done, timeout)

    def snapshot(self) -> dict[str, TopicCount]:
        """Counts per topic, for a :class:`StatusMsg`."""
        with self._lock:
            return {t: TopicCount(a, r, self._last.get(t, "")) for t, (a, r) in self._counts.items()}
