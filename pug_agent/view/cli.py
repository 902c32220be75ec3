"""``pug view``: a robot's world and the agent's mind, served live on Foxglove's WebSocket protocol.

    pug view [--robot R1] [--host 127.0.0.1] [--port 8765] [--duration S] [zenoh flags]
    pug view --robot R1 --write-layout FILE                     write the Foxglove layout and exit

The process is :class:`pug_agent.view.node.ViewNode`; this module only parses its flags, so that every
other ``pug`` command starts without loading the Foxglove SDK.
"""

from __future__ import annotations

import argparse
import math
import signal
import threading
import time
from pathlib import Path

from pug_agent.errors import PugError
from pug_agent.runtime.signal_relay import SignalRelay

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765


def add_view_args(p: argparse.ArgumentParser, prefix: str = "") -> None:
    """``--host`` and ``--port`` (``--view-host``, ``--view-port`` with ``prefix="view-"``)."""
    p.add_argument(
        f"--{prefix}host", default=DEFAULT_HOST, metavar="HOST",
        help=f"serve Foxglove's WebSocket protocol on this host ({DEFAULT_HOST}; 0.0.0.0: all interfaces)",
    )  # fmt: skip
    p.add_argument(
        f"--{prefix}port", type=int, default=DEFAULT_PORT, metavar="PORT",
        help=f"... and this port ({DEFAULT_PORT}; 0 for any free one)",
    )  # fmt: skip


def register(sub: argparse._SubParsersAction) -> None:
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
    p.set_defaults(func=cmd_view, default_log_level="INFO")


def cmd_view(args: argparse.Namespace) -> int:
    from pug_agent.transport.session import config_from_args, open_session
    from pug_agent.transport.topics import check_chunk
    from pug_agent.view.layout import layout_json
    from pug_agent.view.node import ViewNode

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
    stop = threading.Event()
    with SignalRelay.setting((signal.SIGINT, signal.SIGTERM), stop), open_session(conf) as session:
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
    return 0
