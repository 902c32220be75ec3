"""``pug router``: a Zenoh router, through which every process of a robot reaches every other.

    pug router [--robot R1] [--listen ENDPOINT]... [--connect ENDPOINT]... [zenoh flags]

Zenoh peers do not relay for one another; a router does, for every client and peer linked to it.  With a
router, each daemon and each tool connects to it alone (``--mode client --connect tcp/HOST:7447``): none
needs to listen or to know where the others are, which is the layout for processes on several machines
(docs/configuration.md, "Layouts").  It is zenoh-python's own router mode: nothing else to install.

It listens on ``tcp/127.0.0.1:7447`` unless told (protected mode holds: beyond loopback only with a
security configuration or ``--insecure``), holds the liveliness token ``pug/<robot>/alive/router`` and
answers ``pug/<robot>/status/router``, so ``pug status`` lists it and ``pug status --check router`` judges
it like any daemon: its one loop, ``links``, counts once a second the clients, peers and routers linked to
it, and logs when they change.  It runs until a stop signal (SIGINT, SIGTERM, ...): exit 0.
"""

from __future__ import annotations

import argparse
import logging
import threading
import time
from typing import Any

from pug_agent.errors import PugError
from pug_agent.runtime.signal_relay import SignalRelay

log = logging.getLogger("pug.router")

PROCESS = "router"
LISTEN = ["tcp/127.0.0.1:7447"]  # Zenoh's usual port, where the tools look by default
LINKS_PERIOD = 1.0  # seconds between two counts of the links


class RouterNode:
    """The router's session wired to its status and token; :meth:`run` until stopped."""

    def __init__(self, session: Any, robot: str) -> None:
        from pug_agent.runtime.loops import PeriodicLoop
        from pug_agent.runtime.supervise import Supervisor
        from pug_agent.transport.topics import Topics

        self.session = session
        self.topics = Topics(robot)
        self.started = time.monotonic()
        self.stop = threading.Event()
        self.supervisor = Supervisor(PROCESS, logger=log)
        self.links: dict[str, int] = {"clients": 0, "peers": 0, "routers": 0}
        self.loop = PeriodicLoop(
            "links", LINKS_PERIOD, self.count_links, self.stop, guard=self.supervisor.guard("links")
        )
        self._seq = 0
        self._publisher = f"router-{session.info.zid()}"[:64]

    def count_links(self) -> dict[str, int]:
        """How many clients, peers and routers are linked to this router now (logged when it changes)."""
        counts = {"clients": 0, "peers": 0, "routers": 0}
        for transport in self.session.info.transports():
            kind = str(transport.whatami).lower()
            for name in counts:
                if name.rstrip("s") in kind:
                    counts[name] += 1
        if counts != self.links:
            log.info("router: %s", ", ".join(f"{n} {k}" for k, n in counts.items()))
        self.links = counts
        return counts

    def status(self) -> Any:
        from pug_agent.transport.codec import StatusMsg

        self._seq += 1
        loops = {"links": {k: v for k, v in self.loop.stats.summary().items() if _is_number(v)}}
        values: dict[str, float | str] = {k: float(v) for k, v in self.links.items()}
        return StatusMsg(
            self._seq,
            time.time(),
            PROCESS,
            time.monotonic() - self.started,
            loops,
            values={**values, "mode": "router"},
            health=self.supervisor.health(),
            publisher=self._publisher,
        )

    def _on_status(self, query: Any) -> None:
        from pug_agent.transport.codec import encode

        query.reply(self.topics.status(PROCESS), encode(self.status()))

    def run(self, stop: threading.Event) -> int:
        """Serve until ``stop``; 0 (3 when its loop could not go on)."""
        from pug_agent.runtime.supervise import EXIT_FAILED

        s, sup = self.session, self.supervisor
        queryable = s.declare_queryable(
            self.topics.status(PROCESS), sup.handler("on-status", self._on_status)
        )
        token = s.liveliness().declare_token(self.topics.alive(PROCESS))
        thread = sup.thread("links", self.loop.run, self.stop)
        thread.start()
        log.info("router for %s: listening, %s", self.topics.robot, self.topics.alive(PROCESS))
        try:
            while not stop.wait(0.2) and not sup.failed.is_set():
                pass
        finally:
            self.stop.set()
            thread.join(5.0)
            token.undeclare()
            queryable.undeclare()
        return EXIT_FAILED if sup.failed.is_set() else 0


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


# --------------------------------------------------------------------------- command line


def register(sub: argparse._SubParsersAction) -> None:
    from pug_agent.transport.session import add_zenoh_args

    p = sub.add_parser(
        "router",
        help="run a Zenoh router that links every process of the robot (for processes on several machines)",
        description="Run a Zenoh router (zenoh-python's router mode): every daemon and tool connects to it "
        "with --mode client --connect ENDPOINT and reaches every other through it.  It listens on "
        f"{LISTEN[0]} unless --listen says otherwise, and answers pug status as process 'router'.  Until "
        "SIGINT or SIGTERM; exit 0.",
    )
    p.add_argument(
        "--robot", default="R1", metavar="ID", help="the robot whose status it answers as 'router' (R1)"
    )
    add_zenoh_args(p, mode=False)
    p.set_defaults(func=cmd_router, default_log_level="INFO", zenoh_mode="router", zenoh_listen=LISTEN)


def cmd_router(args: argparse.Namespace) -> int:
    import signal

    from pug_agent.transport.session import config_from_args, open_session
    from pug_agent.transport.topics import check_chunk

    try:
        robot = check_chunk(args.robot, "--robot")
        conf = config_from_args(args)
    except ValueError as exc:
        raise PugError(str(exc)) from None
    stop = threading.Event()
    with SignalRelay.setting((signal.SIGINT, signal.SIGTERM), stop), open_session(conf) as session:
        return RouterNode(session, robot).run(stop)
