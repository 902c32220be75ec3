"""The cascade's outputs as messages on a robot's topics: controls, events, traces (``pug agent``)."""

from __future__ import annotations

import itertools
import logging
import math
import threading
import time
from collections.abc import Sequence
from typing import Any

from pug_agent.runtime.board import PerceptSample
from pug_agent.runtime.trace import Item, Value
from pug_agent.skills import Controls

log = logging.getLogger("pug.agent")


class ZenohOutputs:
    """The cascade's outputs as messages on the robot's topics."""

    def __init__(
        self,
        session: Any,
        topics: Any,
        robot: str,
        trace_levels: Sequence[str],
        process: str = "agent",
        *,
        reliable: bool = False,
    ) -> None:
        """``reliable`` (lockstep): the control publisher waits rather than drops a sample when its
        queue is full, since the simulator waits for each answer."""
        from pug_agent.transport import codec
        from pug_agent.transport.order import new_publisher_id

        self.codec = codec
        self.process = process
        self.publisher = new_publisher_id(process)  # this run's id in every message's envelope
        self.session = session
        self.topics = topics
        self.robot = robot
        self._seq: dict[str, itertools.count[int]] = {}
        self._lock = threading.Lock()
        import zenoh

        cc = zenoh.CongestionControl.BLOCK if reliable else zenoh.CongestionControl.DROP
        self.control_pub = session.declare_publisher(topics.control, congestion_control=cc)
        self.event_pub = session.declare_publisher(topics.events)
        self.trace_pubs = {lvl: session.declare_publisher(topics.trace(lvl)) for lvl in trace_levels}
        self.sent: dict[str, int] = {}
        self.dropped = 0
        self.last_control: dict[str, float] = {}

    def _next(self, key: str) -> int:
        with self._lock:
            counter = self._seq.setdefault(key, itertools.count())
            self.sent[key] = self.sent.get(key, 0) + 1
            return next(counter)

    def _put(self, pub: Any, msg: Any) -> None:
        pub.put(self.codec.encode(msg))

    def control(self, controls: Controls, sample: PerceptSample | None, note: str) -> None:
        values: dict[str, float] = {}
        for (_, ident), attrs in controls.items():
            if ident == self.robot:
                for k, v in attrs.items():
                    values[k] = values.get(k, 0.0) + v
        try:
            msg = self.codec.ControlMsg(
                self._next("control"),
                time.time(),
                self.robot,
                values,
                None if sample is None else sample.seq,
                note,
                publisher=self.publisher,
            )
            self._put(self.control_pub, msg)
        except self.codec.MessageError as exc:  # a bug upstream; never a crash
            self.dropped += 1
            log.error("control not sent: %s", exc)
            return
        self.last_control = values

    def event(self, kind: str, text: str, data: dict[str, Value]) -> None:
        self.event_msg(kind, text, data)

    def event_msg(self, kind: str, text: str, data: dict[str, Value]) -> Any:
        """Publish an event; the ``EventMsg`` sent (None when it could not be built)."""
        try:
            msg = self.codec.EventMsg(
                self._next("events"),
                time.time(),
                kind,
                self.process,
                text[: self.codec.MAX_TEXT],
                {k: v for k, v in data.items() if not isinstance(v, float) or math.isfinite(v)},
                publisher=self.publisher,
            )
            self._put(self.event_pub, msg)
        except self.codec.MessageError as exc:
            self.dropped += 1
            log.error("event %s not sent: %s", kind, exc)
            return None
        log.info("event %s: %s", kind, text)
        return msg

    def trace(self, level: str, cycle: int, items: list[Item]) -> None:
        pub = self.trace_pubs.get(level)
        if pub is None:
            with self._lock:
                pub = self.trace_pubs.get(level)
                if pub is None:
                    pub = self.trace_pubs[level] = self.session.declare_publisher(self.topics.trace(level))
        c = self.codec
        try:
            msg = c.TraceMsg(
                self._next(f"trace/{level}"),
                time.time(),
                level,
                cycle,
                tuple(c.TraceItem(k, n, a, v) for k, n, a, v in items[: c.MAX_ITEMS]),
                publisher=self.publisher,
            )
            self._put(pub, msg)
        except c.MessageError as exc:
            self.dropped += 1
            log.warning("trace/%s not sent: %s", level, exc)

    def close(self) -> None:
        for pub in [self.control_pub, self.event_pub, *self.trace_pubs.values()]:
            try:
                pub.undeclare()
            except Exception as exc:  # already closed with the session
                log.debug("undeclare: %s", exc)
