"""Waiting for the route a test needs before it asserts: the one helper every Zenoh test uses.

Zenoh links, subscriptions and queryables become reachable some time after they are declared, and
that time grows with the machine's load.  A test that puts, queries or counts before the route exists
fails on a busy machine and passes on a quiet one.  So, before asserting:

* a publisher waits until a subscriber matches it (:func:`matched`);
* a test that needs another process waits for its liveliness token (:func:`token`);
* a query is retried until a reply comes (:func:`reply`, :func:`status`), since a ``get`` sent before
  the queryable is reachable is answered by nobody.

Every wait is bounded by a deadline that only turns a hang into a failure; nothing here measures time.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import zenoh

from pug_agent.transport.codec import StatusMsg, decode
from pug_agent.transport.session import wait_matched
from pug_agent.transport.topics import Topics

DEADLINE = 20.0  # seconds: generous, since it bounds a failure, not a measurement


def matched(publisher: zenoh.Publisher, deadline: float = DEADLINE) -> zenoh.Publisher:
    """The publisher, once some subscriber matches it (samples put before that are lost)."""
    assert wait_matched(publisher, deadline), f"no subscriber matched {publisher.key_expr}"
    return publisher


def token(session: zenoh.Session, key: str, deadline: float = DEADLINE) -> None:
    """Wait until a liveliness token matching ``key`` is alive."""
    seen = threading.Event()

    def on_token(sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            seen.set()

    sub = session.liveliness().declare_subscriber(key, on_token, history=True)
    try:
        assert seen.wait(deadline), f"no liveliness token {key}"
    finally:
        sub.undeclare()


def reply(
    session: zenoh.Session,
    key: str,
    accept: Callable[[bytes], bool] = lambda _: True,
    deadline: float = DEADLINE,
    per_try: float = 2.0,
) -> bytes:
    """The first reply payload to ``get(key)`` that ``accept`` takes, the get retried until a deadline."""
    stop = threading.Event()
    timer = threading.Timer(deadline, stop.set)
    timer.start()
    try:
        while not stop.is_set():
            for r in session.get(key, timeout=per_try):
                if r.ok is not None:
                    payload = r.ok.payload.to_bytes()
                    if accept(payload):
                        return payload
            stop.wait(0.05)  # a retry's pacing; the deadline bounds the whole
    finally:
        timer.cancel()
    raise AssertionError(f"no reply to get({key})")


def status(
    session: zenoh.Session,
    robot: str,
    process: str,
    until: Callable[[StatusMsg], bool] = lambda _: True,
    deadline: float = DEADLINE,
) -> StatusMsg:
    """The first ``status`` reply of ``process`` for which ``until`` holds, retried until a deadline."""
    got: list[StatusMsg] = []

    def accept(payload: bytes) -> bool:
        msg = decode("status", payload)
        assert isinstance(msg, StatusMsg)
        if until(msg):
            got.append(msg)
            return True
        return False

    reply(session, Topics(robot).status(process), accept, deadline)
    return got[0]


def wire_status(session: zenoh.Session, robot: str, process: str, **kw: Any) -> dict[str, Any]:
    """:func:`status` as the plain data of the wire (what ``schemas/status.json`` describes)."""
    from pug_agent.transport.codec import to_wire

    return to_wire(status(session, robot, process, **kw))
