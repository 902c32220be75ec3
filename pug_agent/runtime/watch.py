"""``pug watch``, ``pug status`` and ``pug reload``: what a running agent thinks, how every process is
doing, and making the agent reload its knowledge.

    pug watch  [--robot R1] [--level beliefs ...] [--no-events] [--json] [--full] [--count N]
               [--duration S] [zenoh flags]
    pug status [--robot R1] [--json] [--check PROCESS] [--timeout S] [zenoh flags]
    pug reload [--robot R1] [--timeout S] [zenoh flags]

``watch`` prints one short line per trace message (``pug/<robot>/trace/<level>``) and per event, as they
arrive (:mod:`pug_agent.transport.shown`: a kind of many items as its count, a line cut at an item's end;
``--full`` shows all, ``--json`` one JSON object per line, ``schemas/cli/watch.json``), and says on stderr
which processes of the robot are there and when they come and go.  ``status`` finds who is there by their
liveliness tokens (``pug/<robot>/alive/*``) and asks every process's ``pug/<robot>/status/<process>``
queryable, the query retried until each of them has answered or ``--timeout`` passes; it prints per
process its health, loop rates, overruns and jitter, and messages accepted and rejected per topic.  These
are *tools*: a client of the process they connect to (``tcp/127.0.0.1:7447`` unless told), which routes for
them to every process linked to it (docs/configuration.md).  Both only listen: they never publish on the
robot's topics.  ``status --check PROCESS`` is a health check (see ``health``).  ``reload`` queries
``pug/<robot>/reload/agent`` and prints the agent's answer, the events of the reload: exit 0 when the
knowledge was loaded (or was unchanged), 2 when it was refused (every error printed as
``FILE:LINE:COL: error: ...``; the old knowledge runs on), 1 when no agent answered.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import signal
import sys
import textwrap
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, TextIO

from pug_agent.cli import dump_json
from pug_agent.runtime.signal_relay import SignalRelay
from pug_agent.transport import shown
from pug_agent.transport.codec import EventMsg, StatusMsg, TraceMsg, to_wire

log = logging.getLogger("pug.watch")

PER_TRY = 1.0  # seconds one status query waits for its replies before it is sent again
FIGURES = ("rate_hz", "runs", "overruns", "jitter_median_ms", "jitter_p99_ms", "step_p99_ms")


def format_trace(msg: TraceMsg, width: int | None = shown.WIDTH) -> str:
    """One line for a trace message: its level, cycle and items grouped by kind."""
    return shown.trace(msg.fields(), width)


def format_event(msg: EventMsg, width: int | None = shown.WIDTH) -> str:
    return shown.event(msg.fields(), width)


def _loop(name: str, figures: dict[str, Any] | Any) -> str:
    """``loop NAME: figure value, ...``: the usual figures of a deadline loop in their order, else every
    figure the loop reports (the logger's writer: written, durable, dropped, ...)."""
    keys = [k for k in FIGURES if k in figures] or sorted(figures)
    shown_figures = ", ".join(f"{k} {shown.number(figures[k])}" for k in keys) or "(no figures)"
    return f"  loop {name}: {shown_figures}"


def format_status(msg: StatusMsg) -> list[str]:
    """A process's status for people: a headline with its health, a line per loop, its health map (every
    supervised loop and handler with its state, and the errors of those that had any), the counts of
    messages per topic and its other values."""
    from pug_agent.runtime.health import problems

    bad = problems(msg)
    verdict = "healthy" if not bad else f"UNHEALTHY ({', '.join(bad)})"
    lines = [f"{msg.process}: up {msg.uptime:.1f} s, {verdict}"]
    lines += [_loop(name, figures) for name, figures in sorted(msg.loops.items())]
    if msg.health:
        states = ", ".join(f"{name} {h.state}" for name, h in sorted(msg.health.items()))
        lines.append(f"  health: {states}")
        for name, h in sorted(msg.health.items()):
            if h.errors or h.last_error:
                last = f", last: {h.last_error}" if h.last_error else ""
                lines.append(f"    {name}: {h.errors} error{'s' if h.errors != 1 else ''}{last}")
    for topic, c in sorted(msg.counters.items()):
        why_rejected = f" (last: {c.last_reject})" if c.rejected else ""
        lines.append(f"  {topic}: {c.accepted} accepted, {c.rejected} rejected{why_rejected}")
    if msg.values:
        text = ", ".join(f"{k} {shown.number(v)}" for k, v in sorted(msg.values.items()))
        lines += textwrap.wrap(
            text, shown.WIDTH, initial_indent="  ", subsequent_indent="  ", break_on_hyphens=False,
            break_long_words=False,
        )  # fmt: skip
    return lines


def wire_line(key: str, msg: TraceMsg | EventMsg) -> str:
    """``pug watch --json``: one line of JSON, the key and the message (``schemas/cli/watch.json``)."""
    return json.dumps({"key": key, "message": to_wire(msg)}, allow_nan=False)


class Watcher:
    """Prints the robot's traces and events until stopped, ``count`` lines or ``duration`` seconds; says
    on ``note`` (stderr) which of the robot's processes are there, and when one comes or goes."""

    def __init__(
        self,
        session: Any,
        robot: str,
        out: TextIO,
        levels: Sequence[str] = (),
        events: bool = True,
        count: int = 0,
        *,
        as_json: bool = False,
        width: int | None = shown.WIDTH,
        note: TextIO | None = None,
    ) -> None:
        from pug_agent.transport.counters import Counters
        from pug_agent.transport.topics import Topics

        self.topics = Topics(robot)
        self.robot = robot
        self.out = out
        self.note = note
        self.levels = set(levels)
        self.count = count
        self.as_json = as_json
        self.width = width
        self.lines = 0
        self.done = threading.Event()
        self.pipe_closed = False  # the reader of ``out`` went away (on Zenoh's thread: said to the caller)
        self.counters = Counters()
        self._lock = threading.Lock()
        self.present: set[str] = set()
        keys = [self.topics.trace(lvl) for lvl in levels] if levels else [self.topics.trace_all]
        if events:
            keys.append(self.topics.events)
        self.subs = [session.declare_subscriber(k, self._on) for k in keys]
        self.alive_sub = None
        if note is not None:
            here = sorted(_process(str(r.ok.key_expr)) for r in _tokens(session, self.topics.alive_all))
            with self._lock:
                self.present.update(here)
            self._say(
                f"{', '.join(here)} of {robot} here" if here else f"no process of {robot} here yet: waiting"
            )
            # with history, so that no token that comes between the get and the subscriber is missed
            # (those already said are not said again)
            self.alive_sub = session.liveliness().declare_subscriber(
                self.topics.alive_all, self._on_alive, history=True
            )

    def _say(self, text: str) -> None:
        if self.note is not None:
            print(f"pug watch: {text}", file=self.note, flush=True)

    def _on_alive(self, sample: Any) -> None:
        import zenoh

        process = _process(str(sample.key_expr))
        came = sample.kind == zenoh.SampleKind.PUT
        with self._lock:
            if came == (process in self.present):
                return  # already said
            (self.present.add if came else self.present.discard)(process)
        self._say(f"{process} of {self.robot} {'is here' if came else 'is gone'}")

    def _on(self, sample: Any) -> None:
        key = str(sample.key_expr)
        kind = self.topics.kind_of(key)
        if kind not in ("trace", "events"):
            return
        msg = self.counters.decode(kind, key, sample.payload.to_bytes())
        if isinstance(msg, (TraceMsg, EventMsg)) and self.as_json:
            line = wire_line(key, msg)
        elif isinstance(msg, TraceMsg):
            line = format_trace(msg, self.width)
        elif isinstance(msg, EventMsg):
            line = format_event(msg, self.width)
        else:
            return  # counted and logged by the counters
        with self._lock:
            if self.done.is_set():
                return
            try:
                print(line, file=self.out, flush=True)
            except BrokenPipeError:  # the reader went away (`pug watch | head`): stop, as Unix tools do
                self.pipe_closed = True
                self.done.set()
                return
            self.lines += 1
            if self.count and self.lines >= self.count:
                self.done.set()

    def close(self) -> None:
        for s in [*self.subs, *([self.alive_sub] if self.alive_sub is not None else [])]:
            s.undeclare()


def _process(key: str) -> str:
    return key.rsplit("/", 1)[-1]


def _tokens(session: Any, key: str, timeout: float = PER_TRY) -> list[Any]:
    """The replies of a liveliness get: one per token alive on ``key``."""
    return [r for r in session.liveliness().get(key, timeout=timeout) if r.ok is not None]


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


@dataclass(frozen=True)
class Census:
    """Who answered ``pug status`` (by process name), and who holds a liveliness token but did not."""

    statuses: tuple[StatusMsg, ...]
    silent: tuple[str, ...] = ()


def census(session: Any, robot: str, timeout: float = 3.0) -> Census:
    """Every process of ``robot``: the liveliness tokens say who is there, and the status query is sent
    again until each of them has answered (or ``timeout`` seconds pass), since a query sent before a
    queryable is reachable is answered by nobody."""
    from pug_agent.transport.topics import Topics

    topics = Topics(robot)
    deadline = time.monotonic() + timeout
    answered: dict[str, StatusMsg] = {}
    alive: set[str] = set()
    pause = threading.Event()
    log.info("asking %s, and %s who is there", topics.status_all, topics.alive_all)
    while True:
        per_try = max(0.05, min(PER_TRY, deadline - time.monotonic()))
        alive = {_process(str(r.ok.key_expr)) for r in _tokens(session, topics.alive_all, per_try)}
        for m in replies(session, topics.status_all, "status", per_try):
            if isinstance(m, StatusMsg):
                answered[m.process] = m
        if (answered and alive <= answered.keys()) or time.monotonic() >= deadline:
            break
        pause.wait(0.05)  # no route yet to some of them: the get returned early; ask again shortly
    statuses = tuple(sorted(answered.values(), key=lambda m: m.process))
    return Census(statuses, tuple(sorted(alive - answered.keys())))


def query_status(session: Any, robot: str, timeout: float = 3.0) -> list[StatusMsg]:
    """Every process's status reply for ``robot``, by process name (:func:`census`)."""
    return list(census(session, robot, timeout).statuses)


# --------------------------------------------------------------------------- command line


def register(sub: argparse._SubParsersAction) -> None:
    from pug_agent.transport.session import add_zenoh_args

    p = sub.add_parser(
        "watch",
        help="print a running agent's traces and events as they arrive",
        description="Print a line per trace message (pug/<robot>/trace/<level>: what the agent believes, "
        "intends, plans) and per event, as they arrive, until SIGINT or SIGTERM; on stderr, which of the "
        "robot's processes are here, and when one comes or goes.  Exit 0.",
    )
    p.add_argument("--robot", default="R1", metavar="ID", help="the robot (R1)")
    p.add_argument(
        "--level",
        action="append",
        metavar="LEVEL",
        help="only this trace level (repeatable): beliefs, intentions, plans, trajectory, monitor, tasks",
    )
    p.add_argument("--no-events", action="store_true", help="traces only")
    p.add_argument(
        "--json",
        action="store_true",
        help="one JSON object per line: key and message (schemas/cli/watch.json)",
    )
    p.add_argument(
        "--full",
        action="store_true",
        help=f"every item, however long the line (default: a line of about {shown.WIDTH} characters, a "
        f"kind of more than {shown.MANY} items as its count)",
    )
    p.add_argument("--count", type=int, default=0, metavar="N", help="stop after N lines (0: never)")
    p.add_argument("--duration", type=float, default=0.0, metavar="S", help="stop after S seconds (0: never)")
    add_zenoh_args(p, tool=True)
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
    add_zenoh_args(p, tool=True)
    p.set_defaults(func=cmd_reload)

    p = sub.add_parser(
        "status",
        help="ask every process of a robot how it is doing",
        description="Find the robot's processes by their liveliness tokens and ask each for its status "
        "(the query sent again until all have answered, or --timeout): health, loop rates, overruns, "
        "jitter, messages accepted and rejected per topic.  Exit 0 when some process answered, 1 when "
        "none did; with --check, 0 only when that process answers and is healthy.",
    )
    p.add_argument("--robot", default="R1", metavar="ID", help="the robot (R1)")
    p.add_argument(
        "--timeout", type=float, default=3.0, metavar="S", help="wait at most S seconds for the replies (3)"
    )
    p.add_argument(
        "--json", action="store_true", help="print a JSON array of the replies (schemas/status.json)"
    )
    p.add_argument(
        "--check",
        metavar="PROCESS",
        help="health check: exit 0 only if PROCESS (agent, sim, log, planner, router) answers and its "
        "loops are healthy",
    )
    add_zenoh_args(p, tool=True)
    p.set_defaults(func=cmd_status)


def _open(args: argparse.Namespace) -> Any:
    from pug_agent.errors import PugError
    from pug_agent.transport.session import config_from_args, open_session
    from pug_agent.transport.topics import check_chunk

    try:
        check_chunk(args.robot, "--robot")
        for level in getattr(args, "level", None) or []:
            check_chunk(level, "--level")
        if getattr(args, "check", None) is not None:
            check_chunk(args.check, "--check")
        conf = config_from_args(args)
    except ValueError as exc:
        raise PugError(str(exc)) from None
    return open_session(conf)


def cmd_watch(args: argparse.Namespace) -> int:
    stop = threading.Event()
    relay = SignalRelay.setting((signal.SIGINT, signal.SIGTERM), stop)
    relay.install()
    try:
        with _open(args) as session:
            w = Watcher(
                session,
                args.robot,
                sys.stdout,
                args.level or [],
                not args.no_events,
                args.count,
                as_json=args.json,
                width=None if args.full else shown.WIDTH,
                note=sys.stderr,
            )
            end = time.monotonic() + args.duration if args.duration > 0 else math.inf
            while not stop.is_set() and not w.done.is_set() and time.monotonic() < end:
                w.done.wait(min(0.2, max(0.0, end - time.monotonic())))
            w.close()
        if w.pipe_closed:
            raise BrokenPipeError  # on the main thread, where pug's main() ends it quietly (exit 141)
    finally:
        relay.restore()
    return 0


def cmd_status(args: argparse.Namespace) -> int:
    if args.check is not None:
        from pug_agent.runtime.health import check

        with _open(args) as session:
            return check(session, args)
    with _open(args) as session:
        found = census(session, args.robot, args.timeout)
    if args.json:
        dump_json([to_wire(m) for m in found.statuses])
    else:
        for m in found.statuses:
            for line in format_status(m):
                print(line)
    if not found.statuses:
        print(f"no process of {args.robot} answered", file=sys.stderr)
    if found.silent:
        print(
            f"alive but did not answer within {args.timeout:g} s: {', '.join(found.silent)}", file=sys.stderr
        )
    return 0 if found.statuses else 1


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
