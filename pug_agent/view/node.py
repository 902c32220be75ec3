"""The live view's process: a robot's world and the agent's mind on Foxglove's WebSocket protocol.

:class:`ViewNode` subscribes to ``pug/<robot>/world``, ``pug/<robot>/events`` and
``pug/<robot>/trace/*``, decodes each sample at the boundary (a bad one is counted and logged, never
drawn), turns it into Foxglove's messages with :class:`~pug_agent.view.scene.SceneView` and logs them
on the channels of :func:`~pug_agent.view.scene.channels`, which the Foxglove SDK's server
(``foxglove-sdk``) advertises to every client.  Like the other daemons it declares
``pug/<robot>/alive/view`` and answers ``pug/<robot>/status/view``.  ``pug run --view`` runs one in
``pug run``'s own session.  The command line is :mod:`pug_agent.view.cli`.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import foxglove
import zenoh
from foxglove.websocket import ChannelView, Client, ServerListener

from pug_agent.errors import PugError
from pug_agent.view.cli import DEFAULT_HOST, DEFAULT_PORT
from pug_agent.view.scene import SceneView, channels, topic

log = logging.getLogger("pug.view")
PROCESS = "view"


class _Listener(ServerListener):
    """Counts the clients' subscriptions (``pug run --view`` waits for the first) and hands each new one
    to ``replay``, on a thread of its own (never the server's)."""

    def __init__(self, replay: Any) -> None:
        self.subscribed = threading.Event()
        self.subscriptions = 0
        self.replay = replay

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        self.subscriptions += 1
        self.subscribed.set()
        threading.Thread(
            target=self.replay, args=(channel.topic,), name="pug-view-replay", daemon=True
        ).start()

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        self.subscriptions = max(0, self.subscriptions - 1)


class ViewNode:
    """The view of ``robot`` over ``session``, served on ``host:port`` (port 0: any free one)."""

    def __init__(
        self, session: zenoh.Session, robot: str, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT
    ) -> None:
        from pug_agent.transport.counters import Counters
        from pug_agent.transport.order import new_publisher_id
        from pug_agent.transport.topics import Topics

        if not 0 <= port <= 65535:
            raise PugError(f"--port must be within 0 to 65535, got {port}")
        self.session = session
        self.topics = Topics(robot)
        self.host = host
        self.port = port
        self.scene = SceneView(robot)
        self.counters = Counters()
        self.listener = _Listener(self.replay)
        self._last: dict[str, bytes] = {}  # of the channels whose messages are rare: the newest one
        self.context = foxglove.Context()
        self.channels = {
            c.topic: foxglove.Channel(
                c.topic,
                schema=foxglove.Schema(name=c.schema_name, encoding=c.schema_encoding, data=c.schema),
                message_encoding=c.encoding,
                context=self.context,
            )
            for c in channels(robot)
        }
        self._lock = threading.Lock()
        self._replayed = {topic(robot, "plan")}
        self._declared: list[Any] = []
        self.server: Any = None
        self.started = time.monotonic()
        self.errors = 0
        self._status_seq = 0
        self.publisher = new_publisher_id(PROCESS)  # this run's id in its status replies

    @property
    def address(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def start(self) -> None:
        """Serve, then subscribe; raises :class:`PugError` when the address cannot be served."""
        try:
            self.server = foxglove.start_server(
                name=f"pug {self.topics.robot}",
                host=self.host,
                port=self.port,
                context=self.context,
                server_listener=self.listener,
            )
        except Exception as exc:  # the SDK raises its own error types for a bad or busy address
            raise PugError(f"cannot serve Foxglove on {self.host}:{self.port}: {exc}") from None
        self.port = self.server.port
        s, t = self.session, self.topics
        for key, kind in ((t.world, "world"), (t.events, "events"), (t.trace_all, "trace")):
            self._declared.append(s.declare_subscriber(key, self._handler(kind)))
        self._declared.append(s.declare_queryable(t.status(PROCESS), self._on_status))
        self._declared.append(s.liveliness().declare_token(t.alive(PROCESS)))
        log.info("view %s: serving Foxglove on %s", t.robot, self.address)

    def _handler(self, kind: str) -> Any:
        def on_sample(sample: zenoh.Sample) -> None:
            if sample.kind != zenoh.SampleKind.PUT:
                return
            key = str(sample.key_expr)
            msg = self.counters.decode(kind, key, sample.payload.to_bytes())
            if msg is not None:
                self.show(kind, msg)

        return on_sample

    def show(self, kind: str, msg: object) -> int:
        """Draw one decoded message: log what it makes on the view's channels; how many messages."""
        with self._lock:  # Zenoh calls back on several threads; the scene's state is one
            try:
                outputs = self.scene.feed(kind, msg)
            except Exception:  # a bug of the view: counted and logged, the next message is drawn
                self.errors += 1
                if self.errors == 1 or self.errors % 1000 == 0:
                    log.exception("the view failed on a %s message (%d times so far)", kind, self.errors)
                return 0
            for o in outputs:
                self.channels[o.topic].log(o.data, log_time=time.time_ns())
                if o.topic in self._replayed:
                    self._last[o.topic] = o.data
        return len(outputs)

    def replay(self, topic: str) -> None:
        """Send a channel's newest message again when a client subscribes to it: the plan comes only with
        a new plan, and a client that comes later should see the current one (each plan message is the
        whole picture, so the others that see it twice lose nothing)."""
        with self._lock:
            data = self._last.get(topic)
            if data is not None:
                self.channels[topic].log(data, log_time=time.time_ns())

    def _on_status(self, query: zenoh.Query) -> None:
        from pug_agent.transport import codec

        self._status_seq += 1
        status = codec.StatusMsg(
            self._status_seq,
            time.time(),
            PROCESS,
            time.monotonic() - self.started,
            loops={
                "draw": {
                    "messages": self.scene.messages,
                    "errors": self.errors,
                    "unplaced": self.scene.unplaced,
                    "subscriptions": self.listener.subscriptions,
                }
            },
            counters=self.counters.snapshot(),
            values={"host": self.host, "port": float(self.port)},
            publisher=self.publisher,
        )
        try:
            query.reply(self.topics.status(PROCESS), codec.encode(status))
        except Exception as exc:  # a failed reply must not take the view down
            log.warning("status reply failed: %s", exc)

    def stop(self) -> None:
        for d in reversed(self._declared):
            try:
                d.undeclare()
            except Exception as exc:  # the session may be closing already
                log.debug("undeclare: %s", exc)
        self._declared.clear()
        if self.server is not None:
            self.server.stop()
            self.server = None
