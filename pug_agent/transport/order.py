"""Order and freshness of received messages: only newer messages of each publisher, stamped recently.

Every message's envelope names its ``publisher`` (an id the publisher picks at random when it starts,
:func:`new_publisher_id`), its ``seq`` (increasing, per publisher and topic) and its ``stamp`` (the
publisher's wall clock).  A receiver that cares about order (the agent for percepts, the simulator for
controls) passes each decoded message to :meth:`Order.admit`, which drops

* a stamp more than ``window.past`` seconds behind the receiver's clock (``stamp-old``) or more than
  ``window.future`` seconds ahead of it (``stamp-future``);
* a ``seq`` not newer than the last accepted from the same publisher on the topic (``stale``: a replay,
  a duplicate, or a message overtaken by a newer one).

A publisher id not seen before on the topic is accepted whatever its ``seq`` (a publisher that starts
again picks a new id and counts from 0): when it takes over from another, :meth:`Order.admit` returns a
:class:`Restart` and calls ``on_restart`` with it, on the receiving thread and before the message is
handed on, so the receiver can react to it first (the old plan was made from another world);
:class:`Counters` counts it in the topic's ``restarts``.  The last ``seq`` of the
:data:`MAX_PUBLISHERS` most recent publishers of a topic is kept; an older one that speaks again
counts as new.  Thread-safe.

The defaults (:data:`DEFAULT_PAST`, :data:`DEFAULT_FUTURE`: 1 s each) hold on one machine and between
machines whose clocks agree to within about half a second (NTP or chrony keep a network's clocks within
milliseconds); ``--stamp-past`` and ``--stamp-future`` (:func:`add_window_args`) change them, ``inf``
turns a side off.  ``docs/topics.md`` says the same for people.
"""

from __future__ import annotations

import argparse
import logging
import secrets
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass

from pug_agent.transport.codec import MAX_NAME, Message, Reject, brief
from pug_agent.transport.topics import check_chunk

log = logging.getLogger("pug.transport")

DEFAULT_PAST = 1.0  # seconds a stamp may be behind the receiver's clock (delivery time plus clock skew)
DEFAULT_FUTURE = 1.0  # seconds a stamp may be ahead of it (clock skew)
MAX_PUBLISHERS = 16  # publishers remembered per topic
MAX_STREAMS = 256  # topics remembered (a receiver has a few)


def new_publisher_id(process: str) -> str:
    """A fresh publisher id, ``PROCESS-`` and 16 random hex digits: pick one each time a publisher starts."""
    check_chunk(process, "a process name")
    return f"{process[: MAX_NAME - 17]}-{secrets.token_hex(8)}"


@dataclass(frozen=True, slots=True)
class Window:
    """How far a stamp may be from the receiver's clock, in seconds, behind (``past``) and ahead
    (``future``); ``math.inf`` turns that side off."""

    past: float = DEFAULT_PAST
    future: float = DEFAULT_FUTURE

    def __post_init__(self) -> None:
        for name in ("past", "future"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v > 0):  # NaN fails too
                raise ValueError(f"--stamp-{name} must be a positive number of seconds (or inf), got {v}")


@dataclass(frozen=True, slots=True)
class Restart:
    """A new publisher took over ``topic`` from ``previous`` (e.g. the simulator was restarted)."""

    topic: str
    previous: str
    publisher: str


class _Stream:
    __slots__ = ("current", "last")

    def __init__(self) -> None:
        self.current: str | None = None
        self.last: OrderedDict[str, int] = OrderedDict()  # publisher -> last seq accepted


class Order:
    """The order and freshness rules of one receiver, per topic."""

    def __init__(
        self,
        window: Window | None = None,
        *,
        clock: Callable[[], float] = time.time,
        on_restart: Callable[[Restart], None] | None = None,
        max_publishers: int = MAX_PUBLISHERS,
    ) -> None:
        self.window = window or Window()
        self.clock = clock
        self.on_restart = on_restart
        self.max_publishers = max_publishers
        self._streams: dict[str, _Stream] = {}
        self._lock = threading.Lock()

    def admit(self, topic: str, msg: Message) -> Reject | Restart | None:
        """None if ``msg`` is accepted, a :class:`Restart` if it is accepted from a publisher that takes
        over the topic, a :class:`Reject` if it must be dropped.  Only an accepted message changes the
        state."""
        ahead = msg.stamp - self.clock()
        w = self.window
        if -ahead > w.past:
            return Reject(
                "stamp-old",
                f"stamp-old: stamped {-ahead:.3f} s before this receiver's clock, more than the "
                f"{w.past:g} s allowed (check the clocks, or --stamp-past)",
            )
        if ahead > w.future:
            return Reject(
                "stamp-future",
                f"stamp-future: stamped {ahead:.3f} s after this receiver's clock, more than the "
                f"{w.future:g} s allowed (check the clocks, or --stamp-future)",
            )
        pub, seq = msg.publisher, msg.seq
        with self._lock:
            stream = self._streams.get(topic)
            if stream is None:
                if len(self._streams) >= MAX_STREAMS:
                    del self._streams[next(iter(self._streams))]
                stream = self._streams[topic] = _Stream()
            last = stream.last.get(pub)
            if last is not None:
                if seq <= last:
                    return Reject(
                        "stale",
                        f"stale: seq {seq} of publisher {brief(pub)} is not newer than {last}, the last "
                        "accepted from it",
                    )
                stream.last[pub] = seq
                stream.last.move_to_end(pub)
                stream.current = pub
                return None
            stream.last[pub] = seq
            if len(stream.last) > self.max_publishers:
                stream.last.popitem(last=False)
            previous, stream.current = stream.current, pub
        if previous is None:
            return None  # the topic's first publisher
        restart = Restart(topic, previous, pub)
        if self.on_restart is not None:
            try:
                self.on_restart(restart)
            except Exception:  # the receiver's reaction failed; the message is still accepted
                log.exception("on_restart of %s", topic)
        return restart

    def current(self, topic: str) -> tuple[str, int] | None:
        """The publisher last accepted on ``topic`` and its last ``seq``, if any."""
        with self._lock:
            stream = self._streams.get(topic)
            if stream is None or stream.current is None:
                return None
            return stream.current, stream.last[stream.current]


# --------------------------------------------------------------------------- command line


def add_window_args(p: argparse.ArgumentParser) -> None:
    """``--stamp-past S`` and ``--stamp-future S``: the window of :class:`Window`."""
    p.add_argument(
        "--stamp-past",
        type=float,
        default=DEFAULT_PAST,
        metavar="S",
        help=f"drop messages stamped more than S seconds before this clock ({DEFAULT_PAST:g}; inf: never)",
    )
    p.add_argument(
        "--stamp-future",
        type=float,
        default=DEFAULT_FUTURE,
        metavar="S",
        help=f"drop messages stamped more than S seconds after this clock ({DEFAULT_FUTURE:g}; inf: never)",
    )


def window_from_args(args: argparse.Namespace) -> Window:
    """The :class:`Window` of :func:`add_window_args`' flags; ``ValueError`` if one is not positive."""
    return Window(
        getattr(args, "stamp_past", DEFAULT_PAST),
        getattr(args, "stamp_future", DEFAULT_FUTURE),
    )
