"""``pug view``: a robot's world and the agent's mind, served live on Foxglove's WebSocket protocol.

    pug view [--robot R1] [--host 127.0.0.1] [--port 8765] [--duration S] [zenoh flags]
    pug view --robot R1 --write-layout FILE                     write the Foxglove layout and exit

:class:`ViewNode` subscribes to ``pug/<robot>/world``, ``pug/<robot>/events`` and
``pug/<robot>/trace/*``, decodes each sample at the boundary (a bad one is counted and logged, never
drawn), turns it into Foxglove's messages with :class:`~pug_agent.view.scene.SceneView` and logs them
on the channels of :func:`~pug_agent.view.scene.channels`, which the Foxglove SDK's server
(``foxglove-sdk``) advertises to every client.  Like the other daemons it declares
``pug/<robot>/alive/view`` and answers ``pug/<robot>/status/view``.  ``pug run --view`` runs one in
``pug run``'s own session.
"""

from __future__ import annotations

import argparse
import logging
import math
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import foxglove
import zenoh
from foxglove.websocket import ChannelView, Client, ServerListener

from pug_agent.errors import PugError
from pug_agent.view.scene import SceneView, channels, topic

log = logging.getLogger("pug.view")
PROCESS = "view"
DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765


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


# --------------------------------------------------------------------------- command line


def add_view_args(p: argparse.ArgumentParser, prefix: str = "") -> None:
    """``--host`` and ``--port`` (``--view-host``, ``--view-port`` with ``prefix="view-"``)."""
    p.add_argument(
        f"--{prefix}host", default=DEFAULT_HOST, metavar="HOST",
        help=f"serve Foxglove's WebSocket protocol on this address ({DEFAULT_HOST}; 0.0.0.0 for every one)",
    )  # fmt: skip
    p.add_argument(
        f"--{prefix}port", type=int, default=DEFAULT_PORT, metavar="PORT",
        help=f"... and this port ({DEFAULT_PORT}; 0 for any free one)",
    )  # fmt: skip


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    from pug_agent.transport.session import add_zenoh_args

    p = sub.add_parser(
        "view",
        help="show a robot's world and the agent's mind live in Foxglove",
        description="Serve Foxglove's WebSocket protocol: the scene of pug/<robot>/world (robot, objects, "
        "target, observed and predicted paths) and tables of the agent's beliefs, goals, intentions and "
        "controls, until SIGINT or SIGTERM.  In Foxglove: Open connection, Foxglove WebSocket, "
        "ws://HOST:PORT; docs/foxglove.md says more.",
    )
    p.add_argument("--robot", default="R1", metavar="ID", help="the robot to show (R1)")
    add_view_args(p)
    p.add_argument("--duration", type=float, default=0.0, metavar="S", help="stop after S seconds (0: never)")
    p.add_argument(
        "--write-layout", metavar="FILE", help="write the Foxglove layout for --robot to FILE and exit"
    )
    add_zenoh_args(p)
    p.set_defaults(func=cmd_view)


def cmd_view(args: argparse.Namespace) -> int:
    from pug_agent.transport.session import config_from_args
    from pug_agent.transport.topics import check_chunk
    from pug_agent.view.layout import layout_json

    try:
        robot = check_chunk(args.robot, "--robot")
        if args.write_layout:
            Path(args.write_layout).write_text(layout_json(robot))
            print(f"wrote {args.write_layout}: the Foxglove layout for robot {robot}")
            return 0
        if not (math.isfinite(args.duration) and args.duration >= 0):
            raise ValueError(f"--duration must be 0 or more seconds, got {args.duration}")
        conf = config_from_args(args)
    except ValueError as exc:
        raise PugError(str(exc)) from None
    except OSError as exc:
        raise PugError(f"cannot write {args.write_layout}: {exc.strerror or exc}") from None
    logging.basicConfig(
        level=logging.INFO, format="%(asctime)s view %(levelname)s %(message)s", stream=sys.stderr
    )
    stop = threading.Event()
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda *_: stop.set())
    try:
        with zenoh.open(conf) as session:
            node = ViewNode(session, robot, args.host, args.port)
            node.start()
            print(f"pug view: robot {robot} on {node.address} (in Foxglove: Open connection, Foxglove "
                  "WebSocket)", flush=True)  # fmt: skip
            try:
                end = time.monotonic() + args.duration if args.duration > 0 else math.inf
                while not stop.wait(min(0.5, max(0.0, end - time.monotonic()))) and time.monotonic() < end:
                    pass
            finally:
                node.stop()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0
