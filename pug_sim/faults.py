"""Faults to inject into the simulated world: the robot pushed, or teleported, by hand.

A fault is a ``pug.event`` message on ``pug/<robot>/fault`` (docs/topics.md): ``kind`` ``push`` with
``data`` ``dx``, ``dy`` (metres, world frame) and ``dheading`` (degrees), or ``teleport`` with ``x``,
``y`` (metres) and ``heading`` (degrees), each optional (a push by 0, a teleport leaving it as it is).
``pug sim`` applies it before its next step and says so with a ``pushed`` or ``teleported`` event on
``pug/<robot>/events``.  In the secured profile only the ``tools`` role may put it.

    pug fault push     [--robot R1] [--dx M] [--dy M] [--dheading DEG] [--timeout S] [zenoh flags]
    pug fault teleport [--robot R1] [--x M]  [--y M]  [--heading DEG]  [--timeout S] [zenoh flags]

sends one and waits for the simulator to say it happened: exit 0 then, 1 when no simulator took it
within ``--timeout`` seconds (5), 2 for bad arguments.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from pug_sim.world import WorldState, push, teleport

log = logging.getLogger("pug.fault")

KINDS = {"push": ("dx", "dy", "dheading"), "teleport": ("x", "y", "heading")}
DONE = {"push": "pushed", "teleport": "teleported"}  # the simulator's event once applied


@dataclass(frozen=True)
class Fault:
    """At simulated ``time`` (for in-process runs; ``pug sim`` applies one on its next step):
    ``push`` the robot by ``dx``, ``dy``, ``dheading`` or ``teleport`` it to ``x``, ``y``,
    ``heading`` (the keys of ``values``)."""

    kind: str
    values: Mapping[str, float]
    time: float = 0.0

    def __post_init__(self) -> None:
        names = KINDS.get(self.kind)
        if names is None:
            raise ValueError(f"a fault is a push or a teleport, got {self.kind!r}")
        for k, v in self.values.items():
            if k not in names:
                raise ValueError(f"a {self.kind} takes {', '.join(names)}; got {k!r}")
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{self.kind} {k} must be a finite number, got {v!r}")

    def apply(self, state: WorldState) -> WorldState:
        v = {k: float(x) for k, x in self.values.items()}
        if self.kind == "push":
            return push(state, v.get("dx", 0.0), v.get("dy", 0.0), v.get("dheading", 0.0))
        return teleport(state, v.get("x"), v.get("y"), v.get("heading"))

    def text(self) -> str:
        return f"{self.kind} " + " ".join(f"{k} {v:g}" for k, v in self.values.items())


def fault_of(kind: str, data: Mapping[str, Any]) -> Fault:
    """The fault an event message asks for; ValueError saying why it is not one."""
    return Fault(kind, {k: v for k, v in data.items()})


# --------------------------------------------------------------------------- pug fault


def register(sub: argparse._SubParsersAction) -> None:
    from pug_agent.transport.session import add_zenoh_args

    p = sub.add_parser(
        "fault",
        help="push or teleport the simulated robot (fault injection for pug sim)",
        description="Send a fault to pug sim on pug/<robot>/fault and wait until the simulator says it "
        "applied it.  Exit 0 then, 1 when no simulator took it in time.",
    )
    kinds = p.add_subparsers(dest="fault_kind", metavar="KIND", required=True)
    for kind, names in KINDS.items():
        what = "moves the robot by" if kind == "push" else "puts the robot at"
        q = kinds.add_parser(
            kind,
            help=f"{kind} the robot ({', '.join(names)})",
            description=f"{kind.capitalize()}: {what} the given {', '.join(names)} (any left out: "
            "unchanged), as the simulator's own fault injection; the agent sees it in its next percepts.",
        )
        for name in names:
            unit = "degrees" if "heading" in name else "metres"
            q.add_argument(f"--{name}", type=float, metavar="X", help=f"{name} in {unit} (world frame)")
        q.add_argument("--robot", default="R1", metavar="ID", help="the robot (R1)")
        q.add_argument("--timeout", type=float, default=5.0, metavar="S", help="wait this long at most (5)")
        add_zenoh_args(q)
        q.set_defaults(func=cmd_fault)


def cmd_fault(args: argparse.Namespace) -> int:
    import zenoh

    from pug_agent.errors import PugError
    from pug_agent.transport.session import config_from_args

    kind = args.fault_kind
    values = {n: getattr(args, n) for n in KINDS[kind] if getattr(args, n) is not None}
    try:
        fault = Fault(kind, values)
        if not (math.isfinite(args.timeout) and args.timeout > 0):
            raise ValueError(f"--timeout must be a positive number of seconds, got {args.timeout}")
        conf = config_from_args(args)
    except ValueError as exc:
        raise PugError(str(exc)) from None
    with zenoh.open(conf) as session:
        done = send(session, args.robot, fault, args.timeout)
    if done is None:
        print(f"pug fault: no simulator of {args.robot} applied the {kind} within {args.timeout:g} s",
              file=sys.stderr)  # fmt: skip
        return 1
    print(done)
    return 0


def send(session: Any, robot: str, fault: Fault, timeout: float = 5.0) -> str | None:
    """Put ``fault`` for ``robot``'s simulator once it listens, and wait for its event; the event's text,
    or None when none came within ``timeout`` seconds."""
    from pug_agent.transport.codec import EventMsg, decode, encode
    from pug_agent.transport.order import new_publisher_id
    from pug_agent.transport.session import wait_matched
    from pug_agent.transport.topics import Topics

    topics = Topics(robot)
    got: list[str] = []
    seen = threading.Event()
    publisher = new_publisher_id("fault")

    def on_event(sample: Any) -> None:
        try:
            msg = decode("events", sample.payload.to_bytes(), str(sample.key_expr))
        except Exception as exc:  # someone else's bad event: not the answer awaited
            log.debug("an event that does not decode: %s", exc)
            return
        if isinstance(msg, EventMsg) and msg.kind == DONE[fault.kind] and msg.data.get("by") == publisher:
            got.append(msg.text)
            seen.set()

    deadline = time.monotonic() + timeout
    sub = session.declare_subscriber(topics.events, on_event)
    pub = session.declare_publisher(topics.fault)
    try:
        if not wait_matched(pub, timeout):
            return None
        msg = EventMsg(
            0, time.time(), fault.kind, "fault", fault.text(), dict(fault.values), publisher=publisher
        )
        pub.put(encode(msg))
        seen.wait(max(0.0, deadline - time.monotonic()))
    finally:
        pub.undeclare()
        sub.undeclare()
    return got[0] if got else None
