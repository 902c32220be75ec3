"""``pug log``: record everything of a robot to MCAP, and read, count or recover a log.

    pug log record [--robot R1] [--out FILE] [--overwrite] [--flush S] [zenoh flags]   until SIGINT/SIGTERM
    pug log show FILE [--topic TEXT] [--limit N]            print a log as a person reads it
    pug log stats FILE [--json]                             messages per topic
    pug log recover FILE [--out FILE]                       make a log cut short by a crash complete

Recording: a subscriber on ``pug/<robot>/**`` hands each sample (with its arrival time) to a writer
thread, which decodes and validates it with the codec and writes it as JSON on an MCAP channel named by
its key expression, with the JSON Schema of its type from ``schemas/`` (so Foxglove can open the file:
it does not decode msgpack) in the plain form Foxglove's schema reader takes (:func:`viewer_schema`).
A sample that fails validation is written on ``pug/<robot>/_rejected`` (its key, the reason, its size
and first bytes) and counted; liveliness changes of
``pug/<robot>/alive/*`` go on ``pug/<robot>/_alive``.  MCAP's writer holds a chunk in memory until it
is full and never flushes on its own, so the writer thread closes the chunk and flushes the file every
``--flush`` seconds (default 0.1): a logger killed with ``kill -9`` loses at most that, plus what is
still queued.  A clean stop writes MCAP's summary and footer; ``pug log recover`` writes them for a
file that a crash cut short (:mod:`pug_agent.logs.recover`).

A log never replaces another: each start creates a new file, ``--out``'s name when it is free, else
the first free ``STEM-1.mcap``, ``STEM-2.mcap``, ... (:mod:`pug_agent.logs.paths`), unless
``--overwrite`` is given.

The writer thread is supervised: an unexpected exception while writing one sample is logged, counted
(``errors`` in the ``write`` loop of ``status``, its type in ``write_last_error``) and the writer goes
on.  When it cannot go on (the disk is full, the file is gone, or :data:`MAX_CONSECUTIVE_ERRORS`
samples in a row failed) the process withdraws its liveliness token and exits 1.

Stable interface: ``register(sub)`` (the ``pug log`` subcommands), ``LogNode(session, robot, path)``
with ``run(stop)``, ``read_log(path) -> LogFile``, ``stats(path) -> dict`` (from :mod:`pug_agent.logs`).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import queue
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import zenoh
from mcap.exceptions import McapError
from mcap.writer import CompressionType, Writer

from pug_agent.cli import dump_json
from pug_agent.errors import PugError
from pug_agent.logs import paths
from pug_agent.logs.read import LogFile, LogRecord, iter_log, read_log, show, stats, summary
from pug_agent.logs.recover import recover
from pug_agent.runtime.signal_relay import SignalRelay
from pug_agent.transport.codec import (
    MAX_TEXT,
    SCHEMAS,
    LoopHealth,
    Reject,
    StatusMsg,
    encode,
    to_wire,
)
from pug_agent.transport.counters import Counters
from pug_agent.transport.order import new_publisher_id
from pug_agent.transport.session import add_zenoh_args, config_from_args, open_session
from pug_agent.transport.shown import WIDTH
from pug_agent.transport.topics import Topics, check_chunk
from pug_agent.view.recording import McapView

__all__ = ["LogFile", "LogNode", "LogRecord", "McapLog", "iter_log", "read_log", "recover", "register",
           "show", "stats", "summary", "viewer_schema"]  # fmt: skip

log = logging.getLogger("pug.log")
PROCESS = "log"
SCHEMA_FILES = {"percepts": "percepts", "control": "control", "world": "world", "events": "event",
                "trace": "trace", "status": "status", "plan-request": "plan-request",
         "plan-reply": "plan-reply"}  # fmt: skip
REJECTED_SCHEMA = {
    "title": "rejected sample",
    "type": "object",
    "properties": {
        "key": {"type": "string"},
        "reason": {"type": "string"},
        "size": {"type": "integer"},
        "head": {"type": "string", "description": "the first 64 bytes, hex"},
    },
}
ALIVE_SCHEMA = {
    "title": "liveliness change",
    "type": "object",
    "properties": {"key": {"type": "string"}, "alive": {"type": "boolean"}},
}


def viewer_schema(strict: dict[str, Any]) -> dict[str, Any]:
    """The shape of a strict schema in the subset Foxglove's JSON Schema reader takes: ``$ref`` resolved,
    ``oneOf`` reduced to its first typed alternative, ``const`` to its type, every object with
    ``properties`` and every array with ``items``; the validation rules (patterns, limits) are left to
    the strict schema in ``schemas/``.  (Where ``oneOf`` allowed two types, such as an id that is a name
    or an array of names, the view shows the first.)"""
    defs = strict.get("$defs", {})

    def simplify(node: dict[str, Any], depth: int = 0) -> dict[str, Any]:
        if depth > 32:
            raise ValueError("schema nests too deeply")
        while "$ref" in node:
            node = {**defs[node["$ref"].rsplit("/", 1)[-1]], **{k: v for k, v in node.items() if k != "$ref"}}
        if "oneOf" in node:
            alternatives = [simplify(a, depth + 1) for a in node["oneOf"]]
            typed = [a for a in alternatives if a["type"] != "null"]
            node = {**(typed or alternatives)[0], **{k: v for k, v in node.items() if k == "description"}}
        t = node.get("type")
        if t is None and "const" in node:
            t = {str: "string", bool: "boolean", int: "integer", float: "number"}.get(
                type(node["const"]), "string"
            )
        out: dict[str, Any] = {"type": t or "object"}
        for key in ("title", "description"):
            if key in node:
                out[key] = node[key]
        if out["type"] == "object":
            props = node.get("properties", {})
            out["properties"] = {k: simplify(v, depth + 1) for k, v in props.items()}
        elif out["type"] == "array":
            out["items"] = simplify(node.get("items", {"type": "string"}), depth + 1)
        return out

    return simplify(strict)


def schema_dir() -> Path | None:
    """Where the JSON Schemas are: ``$PUG_SCHEMAS``, else the copy packaged in ``pug_agent/data/``."""
    env = os.environ.get("PUG_SCHEMAS")
    packaged = Path(__file__).resolve().parent / "data" / "schemas"  # a link to schemas/ in a checkout
    for d in ([Path(env)] if env else []) + [packaged]:
        if (d / "percepts.json").is_file():
            return d
    return None


# --------------------------------------------------------------------------- writing


class McapLog:
    """An MCAP file of JSON channels, one per key expression.  Not thread-safe: one writer thread."""

    def __init__(self, path: str | Path, robot: str, overwrite: bool = False) -> None:
        self.topics = Topics(robot)
        # a new file: ``path`` if it is free (or ``overwrite``), else STEM-1.mcap, ...; closed in close()
        self.path, self._file = paths.create(path, overwrite)
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="pug")
        from importlib.metadata import version

        from pug_agent import __version__

        started = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        meta = {"robot": robot, "keys": self.topics.all, "started": started}
        self._writer.add_metadata("pug", {**meta, "pug": __version__, "zenoh": version("eclipse-zenoh")})
        self._file.flush()  # the header is on disk even if no message ever comes
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        self.messages = 0  # added to the writer
        self.durable = 0  # of them, handed to the operating system (they survive a crash of this process)
        d = schema_dir()
        if d is None:
            log.warning("no schemas/ directory found (set PUG_SCHEMAS): channels are written without schemas")
        for kind, name in SCHEMAS.items():
            data = (d / f"{SCHEMA_FILES[kind]}.json").read_bytes() if d else b""
            self._schemas[kind] = self._writer.register_schema(name, "jsonschema" if d else "", data)
        for kind, name, schema in (
            ("_rejected", "pug.rejected", REJECTED_SCHEMA),
            ("_alive", "pug.alive", ALIVE_SCHEMA),
        ):
            self._schemas[kind] = self._writer.register_schema(
                name, "jsonschema", json.dumps(schema).encode()
            )
        self.view = McapView(self._writer, robot)  # Foxglove's scene and tables, as `pug view` serves them

    def _channel(self, topic: str, kind: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            cid = self._writer.register_channel(topic, "json", self._schemas[kind])
            self._channels[topic] = cid
        return cid

    def _add(self, topic: str, kind: str, data: dict[str, Any], log_ns: int, pub_ns: int) -> None:
        cid = self._channel(topic, kind)
        seq = self._seq.get(cid, 0)
        self._seq[cid] = seq + 1
        body = json.dumps(data, separators=(",", ":"), allow_nan=False).encode()
        self._writer.add_message(cid, log_time=log_ns, data=body, publish_time=pub_ns, sequence=seq)
        self.messages += 1

    def sample(self, key: str, payload: bytes, log_ns: int, counters: Counters) -> None:
        kind = self.topics.kind_of(key)
        if kind is None or kind == "alive":
            reason = f"not a pug key expression of robot {self.topics.robot}"
            counters.reject(key, reason, "refused")
            self.rejected(key, reason, payload, log_ns)
            return
        msg = counters.admit(kind, key, payload)
        if isinstance(msg, Reject):
            self.rejected(key, msg.reason, payload, log_ns)
            return
        self._add(key, kind, to_wire(msg), log_ns, int(msg.stamp * 1e9))
        self.messages += self.view.write(kind, msg, log_ns)

    def rejected(self, key: str, reason: str, payload: bytes, log_ns: int) -> None:
        data = {"key": key, "reason": reason, "size": len(payload), "head": payload[:64].hex()}
        self._add(f"{self.topics.prefix}/_rejected", "_rejected", data, log_ns, log_ns)

    def alive(self, key: str, alive: bool, log_ns: int) -> None:
        self._add(f"{self.topics.prefix}/_alive", "_alive", {"key": key, "alive": alive}, log_ns, log_ns)

    def flush(self) -> None:
        self._writer.flush()
        self.durable = self.messages

    def close(self) -> None:
        self._writer.finish()
        self._file.close()


_STOP = object()
QUEUE_MAX = 100_000  # samples waiting for the writer; beyond, new ones are dropped and counted
MAX_CONSECUTIVE_ERRORS = 100  # unexpected failures in a row after which the writer cannot go on


class LogNode:
    """The recording process: a Zenoh subscriber feeding a writer thread."""

    def __init__(
        self,
        session: zenoh.Session,
        robot: str,
        path: str | Path,
        flush_interval: float = 0.1,
        overwrite: bool = False,
    ) -> None:
        if not flush_interval > 0:
            raise ValueError(f"the flush interval must be positive, got {flush_interval}")
        self.session = session
        self.topics = Topics(robot)
        self.path = Path(path)  # the file asked for; once running, the file written (see paths.create)
        self.overwrite = overwrite
        self.flush_interval = flush_interval
        self.counters = Counters()
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=QUEUE_MAX)
        self._started = time.monotonic()
        self.dropped = 0  # samples dropped because the writer fell QUEUE_MAX behind
        self.failure = ""  # why writing stopped (disk full, ...), if it did
        self.flushes = 0
        self.written = 0
        self.durable = 0  # messages handed to the operating system: a SIGKILL no longer loses them
        self.errors = 0  # unexpected exceptions in the writer, each logged; the writer went on
        self.last_error = ""  # the type of the last of them
        self.last_error_stamp = 0.0  # when it happened (UNIX seconds)
        self._failing = 0  # of them, in a row
        self._status_seq = 0
        self.publisher = new_publisher_id(PROCESS)  # this run's id in its status replies

    def _enqueue(self, item: tuple[str, str, Any, int]) -> None:
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            self.dropped += 1
            if self.dropped == 1 or self.dropped % 10_000 == 0:
                log.warning("the writer is %d samples behind: %d dropped so far", QUEUE_MAX, self.dropped)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self._enqueue(("sample", str(sample.key_expr), sample.payload.to_bytes(), time.time_ns()))

    def _on_alive(self, sample: zenoh.Sample) -> None:
        alive = sample.kind == zenoh.SampleKind.PUT
        self._enqueue(("alive", str(sample.key_expr), alive, time.time_ns()))

    def _on_query(self, query: zenoh.Query) -> None:
        self._status_seq += 1
        values: dict[str, str] = {}
        if _is_name(self.path.name):
            values["file"] = self.path.name
        if self.last_error:
            values["write_last_error"] = self.last_error
        status = StatusMsg(
            self._status_seq,
            time.time(),
            PROCESS,
            time.monotonic() - self._started,
            loops={
                "write": {
                    "flush_s": self.flush_interval,
                    "flushes": self.flushes,
                    "written": self.written,
                    "durable": self.durable,
                    "dropped": self.dropped,
                    "queued": self._queue.qsize(),
                    "errors": self.errors,
                }
            },
            counters=self.counters.snapshot(),
            values=values,
            health={"write": self._health()},
            publisher=self.publisher,
        )
        query.reply(self.topics.status(PROCESS), encode(status))

    def _health(self) -> LoopHealth:
        """The writer's health in the shape every daemon reports (``pug status --check log`` reads it)."""
        if self.failure:
            state = "failed"
        elif self._failing:
            state = "failing"
        else:
            state = "ok"
        return LoopHealth(state, self.errors, self.last_error[:MAX_TEXT], self.last_error_stamp)

    def _write(self, out: McapLog, stop: threading.Event) -> None:
        """The writer thread: only a failure it cannot go on from ends it, and that stops the process."""
        try:
            self._write_loop(out)
        except OSError as exc:  # disk full, file gone: nothing more can be logged
            self.failure = f"cannot write {self.path}: {exc.strerror or exc}"
            log.error("%s", self.failure)
        except Exception as exc:  # outside the guard of one sample: the loop itself is broken
            self.failure = f"the writer failed: {type(exc).__name__}: {exc}"
            log.exception("the writer failed")
        finally:
            if self.failure:
                stop.set()

    def _guarded(self, step: Callable[[], None]) -> None:
        """Run one step of the writer (a sample, a flush).  An unexpected exception is logged and counted
        and the writer goes on; an :class:`OSError` (nothing more can be written) ends it, and so does a
        run of :data:`MAX_CONSECUTIVE_ERRORS` failures in a row."""
        try:
            step()
        except OSError:
            raise
        except Exception as exc:
            self.errors += 1
            self._failing += 1
            self.last_error = type(exc).__name__ if _is_name(type(exc).__name__) else "Exception"
            self.last_error_stamp = time.time()
            if self.errors <= 10 or self.errors % 1000 == 0:  # every one is counted; the first ones logged
                log.exception("the writer failed on one item (%d so far); it goes on", self.errors)
            if self._failing >= MAX_CONSECUTIVE_ERRORS:
                raise RuntimeError(f"{self._failing} items in a row failed, the last with {exc!r}") from exc
        else:
            self._failing = 0

    def _write_loop(self, out: McapLog) -> None:
        next_flush = time.monotonic() + self.flush_interval
        dirty = False

        def write(item: tuple[str, str, Any, int]) -> Callable[[], None]:
            what, key, value, log_ns = item
            if what == "sample":
                return lambda: out.sample(key, value, log_ns, self.counters)
            return lambda: out.alive(key, value, log_ns)

        def flush() -> None:
            out.flush()
            self.flushes += 1
            self.durable = out.durable

        while True:
            timeout = max(0.0, next_flush - time.monotonic())
            try:
                item = self._queue.get(timeout=timeout)
            except queue.Empty:
                item = None
            if item is _STOP:
                return
            if item is not None:
                self._guarded(write(item))
                self.written = out.messages
                dirty = True
            if time.monotonic() >= next_flush:
                if dirty:
                    self._guarded(flush)
                    dirty = False
                next_flush = time.monotonic() + self.flush_interval

    def run(self, stop: threading.Event) -> int:
        """Record until ``stop`` is set; 0, or 1 when the writer could not go on (its token is withdrawn
        at once, so a supervisor sees the process go)."""
        out = McapLog(self.path, self.topics.robot, self.overwrite)
        self.path = out.path
        writer = threading.Thread(target=self._write, args=(out, stop), name="pug-log-writer", daemon=True)
        writer.start()
        s, t = self.session, self.topics
        sub = s.declare_subscriber(t.all, self._on_sample)
        alive = s.liveliness().declare_subscriber(t.alive_all, self._on_alive, history=True)
        queryable = s.declare_queryable(t.status(PROCESS), self._on_query)
        token = s.liveliness().declare_token(t.alive(PROCESS))
        log.info("log %s: recording %s to %s", t.robot, t.all, self.path)
        try:
            stop.wait()
        finally:
            token.undeclare()
            queryable.undeclare()
            alive.undeclare()
            sub.undeclare()
            if writer.is_alive():
                self._queue.put(_STOP)  # blocks at worst until the writer has made room
                writer.join()
            self._close(out)
            log.info("log %s: %d messages in %s", t.robot, out.messages, self.path)
        return 1 if self.failure else 0

    def _close(self, out: McapLog) -> None:
        try:
            out.close()
        except Exception as exc:  # after a failure the file may not take its summary: say so
            if not self.failure:
                self.failure = f"cannot finish {self.path}: {exc}"
            log.error("cannot finish %s (%s): `pug log recover` makes it complete", self.path, exc)


def _is_name(text: str) -> bool:
    return 0 < len(text) <= 64 and not any(c.isspace() or c in "()[]^\"';\\" for c in text)


# --------------------------------------------------------------------------- command line

COMMANDS = ("record", "show", "stats", "recover")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "log",
        help="record a robot's topics to MCAP; show, count or recover a log",
        description="Record a robot's topics to an MCAP file (pug log record), or read one back.",
    )
    p.set_defaults(func=lambda args: _no_command(p))
    inner = p.add_subparsers(dest="log_command", title="commands", metavar="{" + ",".join(COMMANDS) + "}")
    r = inner.add_parser(
        "record",
        help="record pug/ROBOT/** until SIGINT or SIGTERM",
        description="Record every topic of a robot to a new MCAP file, until SIGINT or SIGTERM. A log "
        "never replaces another: when FILE exists, the log goes to the first free FILE-1.mcap, "
        "FILE-2.mcap, ... unless --overwrite is given.",
    )
    add_args(r)
    r.set_defaults(func=cmd_record, default_log_level="INFO")
    s = inner.add_parser(
        "show",
        help="print a log as a person reads it",
        description="Print a log, a short line per message: time, topic, seq and what it says (a kind of "
        f"many items as its count, a line of about {WIDTH} characters; --full for all).  The live view's "
        "channels (/pug/ROBOT/view/*, for Foxglove) only with --all.  A file cut short is shown up to the "
        "cut, and says so.",
    )
    s.add_argument("file", metavar="FILE")
    s.add_argument("--topic", default="", metavar="TEXT", help="only topics containing TEXT")
    s.add_argument("--limit", type=int, metavar="N", help="at most N messages")
    s.add_argument("--all", action="store_true", help="the live view's channels too")
    s.add_argument("--full", action="store_true", help="every item of a message, however long the line")
    s.set_defaults(func=cmd_show)
    s = inner.add_parser(
        "stats",
        help="count the messages of a log per topic",
        description="Count a log's messages per topic, with their rates, the time it spans and the "
        "messages the logger rejected; whether the file is complete.",
    )
    s.add_argument("file", metavar="FILE")
    s.add_argument("--json", action="store_true", help="print one JSON object (schemas/cli/log-stats.json)")
    s.set_defaults(func=cmd_stats)
    s = inner.add_parser(
        "recover",
        help="make a log cut short by a crash a complete MCAP file",
        description="Rewrite a log that a crash cut short (no summary, no footer) into a complete MCAP "
        "file that every MCAP reader and Foxglove open, with every message that reached the file. The "
        "new file replaces FILE only once it is complete (or goes to --out).",
    )
    s.add_argument("file", metavar="FILE")
    s.add_argument("--out", metavar="FILE", help="write the complete log there, leaving FILE as it is")
    s.set_defaults(func=cmd_recover)


def _no_command(p: argparse.ArgumentParser) -> int:
    p.print_usage(sys.stderr)
    print(f"pug log: error: choose a command: {', '.join(COMMANDS)} (pug log --help)", file=sys.stderr)
    return 2


def add_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", default="R1", metavar="ID", help="the robot whose topics to record (R1)")
    p.add_argument(
        "--out",
        metavar="FILE",
        help="the MCAP file (default: pug-ROBOT-YYYYmmdd-HHMMSS.mcap); if it exists, FILE-1.mcap, ...",
    )
    p.add_argument("--overwrite", action="store_true", help="replace FILE if it exists")
    p.add_argument(
        "--flush", type=float, default=0.1, metavar="S", help="flush the file every S seconds (0.1)"
    )
    add_zenoh_args(p)


def cmd_record(args: argparse.Namespace) -> int:
    import signal

    try:
        robot = check_chunk(args.robot, "--robot")
        conf = config_from_args(args)
    except ValueError as exc:
        raise PugError(str(exc)) from None
    path = Path(args.out) if args.out else paths.default_name(robot)
    stop = threading.Event()
    try:
        with SignalRelay.setting((signal.SIGINT, signal.SIGTERM), stop), open_session(conf) as session:
            node = LogNode(session, robot, path, args.flush, args.overwrite)
            return node.run(stop)
    except OSError as exc:
        raise PugError(f"cannot write {path}: {exc.strerror or exc}") from None
    except ValueError as exc:
        raise PugError(str(exc)) from None


def _readable(path: str) -> None:
    if not Path(path).is_file():
        raise PugError(f"no such file: {path}")


def cmd_show(args: argparse.Namespace) -> int:
    _readable(args.file)
    try:
        width = None if args.full else WIDTH
        show(args.file, sys.stdout, args.topic, args.limit, views=args.all, width=width)
    except McapError as exc:  # not MCAP at all (bad magic)
        raise PugError(f"{args.file}: {exc}") from None
    return 0  # a file cut short is shown up to the cut, and says so


def cmd_stats(args: argparse.Namespace) -> int:
    _readable(args.file)
    try:
        data = stats(args.file)
    except McapError as exc:
        raise PugError(f"{args.file}: {exc}") from None
    if args.json:
        dump_json(data)
        return 0
    print(f"{data['file']}: {data['messages']} messages over {data['duration']:.3f} s")
    if not data["complete"]:
        print(f"  the file ends early ({data['problem']}): read up to there")
    width = max([len(t) for t in data["topics"]] + [5])
    print(f"  {'topic':<{width}}  {'messages':>8}  {'rate Hz':>8}")
    for topic, t in data["topics"].items():
        print(f"  {topic:<{width}}  {t['messages']:>8}  {t['rate_hz']:>8.1f}")
    for key, n in data["rejected"].items():
        print(f"  rejected on {key}: {n}")
    return 0


def cmd_recover(args: argparse.Namespace) -> int:
    _readable(args.file)
    result = recover(args.file, args.out)
    if result.written is None:
        print(f"{args.file}: complete, {result.messages} messages: nothing to recover")
        return 0
    print(
        f"{args.file}: recovered {result.messages} messages on {result.channels} channels "
        f"(the file ended early: {result.problem}); complete log in {result.written}"
    )
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``pug log ARGV``."""
    from pug_agent import cli

    return cli.main(["log", *(sys.argv[1:] if argv is None else argv)])
