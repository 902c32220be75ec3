"""``pug watch``, ``pug status`` and ``pug reload``: what a running agent thinks, how every process is
doing, and making the agent reload its knowledge.

    pug watch  [--robot R1] [--level beliefs ...] [--no-events] [--count N] [--duration S] [zenoh flags]
    pug status [--robot R1] [--json] [--check PROCESS] [zenoh flags]
    pug reload [--robot R1] [--timeout S] [zenoh flags]

``watch`` prints one line per trace message (``pug/<robot>/trace/<level>``) and per event, as they
arrive; ``status`` asks every process's ``pug/<robot>/status/<process>`` queryable once and prints the
replies (loop rates, overruns, jitter; messages accepted and rejected per topic; the health of each
supervised loop).  Both only listen: they never publish on the robot's topics.  ``status --check
PROCESS`` is a health check (see ``health``).  ``reload`` queries
``pug/<robot>/reload/agent`` and prints the agent's answer, the events of the reload: exit 0 when the
knowledge was loaded (or was unchanged), 2 when it was refused (every error printed as
``FILE:LINE:COL: error: ...``; the old knowledge runs on), 1 when no agent answered.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
import time
from collections.abc import Sequence
from typing import Any, TextIO

from pug_agent.cli import dump_json
from pug_agent.transport.codec import EventMsg, StatusMsg, TraceItem, TraceMsg, to_wire


def _num(v: object) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def _item(i: TraceItem) -> str:
    head = f"({' '.join((i.name, *i.args))})"
    vals = " ".join(f"{k} {_num(v)}" for k, v in i.values.items())
    return f"{head} {vals}" if vals else head


def format_trace(msg: TraceMsg) -> str:
    """One line for a trace message: its level, cycle and items grouped by kind."""
    groups: dict[str, list[str]] = {}
    for i in msg.items:
        groups.setdefault(i.kind, []).append(_item(i))
    body = "; ".join(f"{kind}: {', '.join(items)}" for kind, items in groups.items()) or "(empty)"
    return f"[{msg.level} {msg.cycle}] {body}"


def format_event(msg: EventMsg) -> str:
    text = msg.text or " ".join(f"{k} {_num(v)}" for k, v in msg.data.items())
    return f"<{msg.source}> {msg.kind}: {text}"


def format_status(msg: StatusMsg) -> list[str]:
    lines = [f"{msg.process}: up {msg.uptime:.1f} s"]
    for name, figures in sorted(msg.loops.items()):
        shown = ", ".join(
            f"{k} {_num(figures[k])}"
            for k in ("rate_hz", "runs", "overruns", "jitter_median_ms", "jitter_p99_ms", "step_p99_ms")
            if k in figures
        )
        lines.append(f"  loop {name}: {shown}")
    for topic, c in sorted(msg.counters.items()):
        why = f" (last: {c.last_reject})" if c.rejected else ""
        lines.append(f"  {topic}: {c.accepted} accepted, {c.rejected} rejected{why}")
    if msg.health:
        healthy = sorted(n for n, h in msg.health.items() if h.state == "ok" and not h.errors)
        if healthy:
            lines.append(f"  healthy: {' '.join(healthy)}")
        for name, h in sorted(msg.health.items()):
            if name in healthy:
                continue
            last = f" (last: {h.last_error})" if h.last_error else ""
            lines.append(f"  {name}: {h.state}, {h.errors} errors{last}")
    if msg.values:
        lines.append("  " + ", ".join(f"{k} {_num(v)}" for k, v in sorted(msg.values.items())))
    return lines


class Watcher:
    """Prints the robot's traces and events until stopped, ``count`` lines or ``duration`` seconds."""

    def __init__(
        self,
        session: Any,
        robot: str,
        out: TextIO,
        levels: Sequence[str] = (),
        events: bool = True,
        count: int = 0,
    ) -> None:
        from pug_agent.transport.counters import Counters
        from pug_agent.transport.topics import Topics

        self.topics = Topics(robot)
        self.out = out
        self.levels = set(levels)
        self.count = count
        self.lines = 0
        self.done = threading.Event()
        self.counters = Counters()
        self._lock = threading.Lock()
        keys = [self.topics.trace(lvl) for lvl in levels] if levels else [self.topics.trace_all]
        if events:
            keys.append(self.topics.events)
        self.subs = [session.declare_subscriber(k, self._on) for k in keys]

    def _on(self, sample: Any) -> None:
        key = str(sample.key_expr)
        kind = self.topics.kind_of(key)
        if kind not in ("trace", "events"):
            return
        msg = self.counters.decode(kind, key, sample.payload.to_bytes())
        if isinstance(msg, TraceMsg):
            line = format_trace(msg)
        elif isinstance(msg, EventMsg):
            line = format_event(msg)
        else:
            return  # counted and logged by the counters
        with self._lock:
            if self.done.is_set():
                return
            print(line, file=self.out, flush=True)
            self.lines += 1
            if self.count and self.lines >= self.count:
                self.done.set()

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()


def replies(session: Any, key: str, kind: str, timeout: float, **get: Any) -> list[Any]:
    """The replies to a get on ``key``, decoded as ``kind``; a bad one is shown on stderr and skipped."""
    from pug_agent.transport.codec import decode

    out = []
    for reply in session.get(key, timeout=timeout, **get):
        if reply.ok is None:
            continue
        try:
            out.append(decode(kind, reply.ok.payload.to_bytes(), str(reply.ok.key_expr)))
        except Exception as exc:  # a bad reply is shown, not fatal
            print(f"bad {kind} reply on {key}: {exc}", file=sys.stderr)
    return out


def query_status(session: Any, robot: str, timeout: float = 3.0) -> list[StatusMsg]:
    """Every process's status reply for ``robot``, by process name."""
    from pug_agent.transport.topics import Topics

    out = replies(session, Topics(robot).status_all, "status", timeout)
    return sorted((m for m in out if isinstance(m, StatusMsg)), key=lambda m: m.process)


# --------------------------------------------------------------------------- command line


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    from pug_agent.transport.session import add_zenoh_args

    p = sub.add_parser("watch", help="print a running agent's traces and events as they arrive")
    p.add_argument("--robot", default="R1", metavar="ID", help="the robot (R1)")
    p.add_argument(
        "--level",
        action="append",
        default=[],
        metavar="LEVEL",
        help="only this trace level (repeatable): beliefs, intentions, plans, monitor, tasks",
    )
    p.add_argument("--no-events", action="store_true", help="traces only")
    p.add_argument("--count", type=int, default=0, metavar="N", help="stop after N lines (0: never)")
    p.add_argument("--duration", type=float, default=0.0, metavar="S", help="stop after S seconds (0: never)")
    add_zenoh_args(p)
    p.set_defaults(func=cmd_watch)

    p = sub.add_parser(
        "reload",
        help="make a running agent reload its knowledge (as SIGHUP does) and print the outcome",
        description="Query pug/<robot>/reload/agent.  Exit 0: loaded or unchanged; 2: the knowledge was "
        "refused (its errors are printed, the old knowledge runs on); 1: no agent answered.",
    )
    p.add_argument("--robot", default="R1", metavar="ID", help="the robot (R1)")
    p.add_argument(
        "--timeout", type=float, default=10.0, metavar="S", help="wait for the agent to appear (10)"
    )
    add_zenoh_args(p)
    p.set_defaults(func=cmd_reload)

    p = sub.add_parser("status", help="ask every process of a robot how it is doing")
    p.add_argument("--robot", default="R1", metavar="ID", help="the robot (R1)")
    p.add_argument("--timeout", type=float, default=3.0, metavar="S", help="wait for replies (3)")
    p.add_argument("--json", action="store_true", help="print a JSON array of the replies")
    p.add_argument(
        "--check",
        metavar="PROCESS",
        help="health check: exit 0 only if PROCESS (agent, sim, log) answers and its loops are healthy",
    )
    add_zenoh_args(p)
    p.set_defaults(func=cmd_status)


def _open(args: argparse.Namespace) -> Any:
    import zenoh

    from pug_agent.errors import PugError
    from pug_agent.transport.session import config_from_args
    from pug_agent.transport.topics import check_chunk

    try:
        check_chunk(args.robot, "--robot")
        for level in getattr(args, "level", []):
            check_chunk(level, "--level")
        if getattr(args, "check", None) is not None:
            check_chunk(args.check, "--check")
        conf = config_from_args(args)
    except ValueError as exc:
        raise PugError(str(exc)) from None
    return zenoh.open(conf)


def cmd_watch(args: argparse.Namespace) -> int:
    stop = threading.Event()
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
    with _open(args) as session:
        w = Watcher(session, args.robot, sys.stdout, args.level, not args.no_events, args.count)
        end = time.monotonic() + args.duration if args.duration > 0 else math.inf
        while not stop.is_set() and not w.done.is_set() and time.monotonic() < end:
            w.done.wait(min(0.2, max(0.0, end - time.monotonic())))
        w.close()
    return 0


def cmd_status(args: argparse.Namespace) -> int:
    if args.check is not None:
        from pug_agent.runtime.health import check

        with _open(args) as session:
            return check(session, args)
    with _open(args) as session:
        replies = query_status(session, args.robot, args.timeout)
    if args.json:
        dump_json([to_wire(m) for m in replies])
    elif not replies:
        print(f"no process of {args.robot} answered", file=sys.stderr)
    else:
        for m in replies:
            for line in format_status(m):
                print(line)
    return 0 if replies else 1


RELOADED = ("knowledge-loaded", "knowledge-unchanged")


def reload_agent(session: Any, robot: str, timeout: float = 10.0) -> list[EventMsg]:
    """Ask ``robot``'s agent to reload its knowledge; the events it answers with ([] if none answered).

    The agent is first found by its status queryable (a get retried until ``timeout``), so that the
    reload query itself is sent once: a reload is not repeated because routes were still forming.
    """
    import zenoh

    from pug_agent.runtime.agent_node import PROCESS, RELOAD_REPLY_TIMEOUT
    from pug_agent.transport.topics import Topics

    topics = Topics(robot)
    deadline = time.monotonic() + timeout
    pause = threading.Event()
    while not any(r.ok is not None for r in session.get(topics.status(PROCESS), timeout=1.0)):
        if time.monotonic() >= deadline:
            return []
        pause.wait(0.05)  # no route yet: the get returned at once; look again shortly
    answers = replies(
        session,
        topics.reload(PROCESS),
        "events",
        RELOAD_REPLY_TIMEOUT,
        consolidation=zenoh.ConsolidationMode.NONE,  # every event the agent answers with, in order
    )
    return [m for m in answers if isinstance(m, EventMsg)]


def cmd_reload(args: argparse.Namespace) -> int:
    with _open(args) as session:
        events = reload_agent(session, args.robot, args.timeout)
    if not events:
        print(f"no agent of {args.robot} answered", file=sys.stderr)
        return 1
    for m in events:
        print(m.text, file=sys.stdout if m.kind in RELOADED else sys.stderr)
    return 0 if events[-1].kind in RELOADED else 2
