"""Counts of messages accepted and rejected per topic, and a rate-limited log line per reject.

``Counters.decode(kind, topic, payload)`` is the boundary every subscriber goes through: it returns the
typed message, or counts the reject (by topic and by code, :data:`pug_agent.transport.codec.REJECTS`),
logs ``reject on TOPIC: REASON`` (at most one line per topic per ``interval`` seconds, saying how many
were not logged) and returns None.  ``check`` (a rule of the receiver's, such as "controls for this
robot") and ``order`` (:class:`pug_agent.transport.order.Order`: seq and stamp) may refuse a valid
message too.  Nothing raises out of it, whatever the payload: a failure of any type is a counted reject.
``Counters.admit`` is the same but returns the :class:`Reject` instead of None (the logger records why).

Memory is bounded whatever arrives, and so is the status message that carries the counts (it must fit
in one payload): at most :data:`MAX_TOPICS` topics are counted one by one (a subscriber of
``pug/R1/**`` may hear any key; a robot has about ten), the others together under
:data:`OTHER_TOPICS`, with a key too long for a status message; ``last_reject`` keeps the first
:data:`MAX_REASON` characters of the reason (the log line has it whole).  Thread-safe: Zenoh
callbacks run on their own threads.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from pug_agent.transport.codec import (
    MAX_NAME,
    MAX_TEXT,
    REJECTS,
    DecodeError,
    Message,
    Reject,
    TopicCount,
    brief,
    decode,
)

if TYPE_CHECKING:
    from pug_agent.transport.order import Order

log = logging.getLogger("pug.transport")

MAX_TOPICS = 32
OTHER_TOPICS = "(other)"  # the counts of every topic beyond MAX_TOPICS
MAX_REASON = 256  # characters of the last reason kept per topic
_MAX_KEY = 4 * MAX_NAME  # the longest key a status message carries

Check = Callable[[Message], str | None]  # a reason to refuse a valid message, or None


class _Tally:
    __slots__ = ("accepted", "last", "reasons", "rejected", "restarts")

    def __init__(self) -> None:
        self.accepted = 0
        self.rejected = 0
        self.restarts = 0
        self.last = ""
        self.reasons: dict[str, int] = {}

    def count(self) -> TopicCount:
        return TopicCount(self.accepted, self.rejected, self.last, dict(self.reasons), self.restarts)


class Counters:
    def __init__(
        self,
        interval: float = 1.0,
        logger: logging.Logger | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._lock = threading.Condition()
        self._tallies: dict[str, _Tally] = {}
        self._logged_at: dict[str, float] = {}
        self._unlogged: dict[str, int] = {}
        self.interval = interval
        self.log = logger or log
        self.clock = clock
        self._traced = False  # the first internal failure is logged with its traceback

    def _tally(self, topic: str) -> tuple[str, _Tally]:
        """The key ``topic`` is counted under, and its tally (called with the lock held)."""
        t = self._tallies.get(topic)
        if t is None:
            if len(self._tallies) >= MAX_TOPICS or not 0 < len(topic) <= _MAX_KEY or not topic.isprintable():
                topic = OTHER_TOPICS
                t = self._tallies.get(topic)
            if t is None:
                t = self._tallies[topic] = _Tally()
        return topic, t

    def accept(self, topic: str) -> None:
        with self._lock:
            self._tally(topic)[1].accepted += 1
            self._lock.notify_all()

    def restart(self, topic: str) -> None:
        """A new publisher took over ``topic`` (see :class:`pug_agent.transport.order.Restart`)."""
        with self._lock:
            self._tally(topic)[1].restarts += 1
            self._lock.notify_all()

    def reject(self, topic: str, reason: str, code: str = "refused") -> None:
        reason = reason[:MAX_TEXT]
        if code not in REJECTS:
            code = "internal"
        with self._lock:
            key, t = self._tally(topic)
            t.rejected += 1
            t.reasons[code] = t.reasons.get(code, 0) + 1
            t.last = reason[:MAX_REASON]
            self._lock.notify_all()
            now = self.clock()
            last = self._logged_at.get(key)
            if last is not None and now - last < self.interval:
                self._unlogged[key] = self._unlogged.get(key, 0) + 1
                return
            self._logged_at[key] = now
            skipped = self._unlogged.pop(key, 0)
        more = f" ({skipped} more rejects not logged)" if skipped else ""
        shown = topic if key == topic else brief(topic)
        self.log.warning("reject on %s: %s%s", shown, reason, more)

    def admit(
        self,
        kind: str,
        topic: str,
        payload: bytes,
        *,
        check: Check | None = None,
        order: Order | None = None,
    ) -> Message | Reject:
        """The message, accepted and counted; or why it was dropped, counted and logged."""
        try:
            msg = decode(kind, payload, topic)
            why = check(msg) if check is not None else None
            verdict = order.admit(topic, msg) if why is None and order is not None else None
        except DecodeError as exc:
            got = Reject(exc.code, exc.reason)
        except Exception as exc:  # a bug in a check: still a counted reject, never a dead receiver
            if not self._traced:
                self._traced = True
                self.log.exception("checking a message on %s", brief(topic))
            got = Reject("internal", f"internal: {type(exc).__name__}")
        else:
            if why is not None:
                got = Reject("refused", why)
            elif isinstance(verdict, Reject):
                got = verdict
            else:
                if verdict is not None:  # a Restart: accepted, from a new publisher
                    self.restart(topic)
                self.accept(topic)
                return msg
        self.reject(topic, got.reason, got.code)
        return got

    def decode(
        self,
        kind: str,
        topic: str,
        payload: bytes,
        *,
        check: Check | None = None,
        order: Order | None = None,
    ) -> Message | None:
        """The message, or None after counting and logging why it was rejected."""
        got = self.admit(kind, topic, payload, check=check, order=order)
        return None if isinstance(got, Reject) else got

    def get(self, topic: str) -> TopicCount:
        with self._lock:
            t = self._tallies.get(topic)
            return t.count() if t is not None else TopicCount()

    def wait(self, topic: str, accepted: int = 0, rejected: int = 0, timeout: float = 10.0) -> bool:
        """Wait until ``topic`` has at least ``accepted`` and ``rejected`` messages (bounded)."""

        def done() -> bool:
            t = self._tallies.get(topic)
            a, r = (t.accepted, t.rejected) if t is not None else (0, 0)
            return a >= accepted and r >= rejected

        with self._lock:
            return self._lock.wait_for(done, timeout)

    def snapshot(self) -> dict[str, TopicCount]:
        """Counts per topic, for a :class:`StatusMsg`."""
        with self._lock:
            return {topic: t.count() for topic, t in self._tallies.items()}
