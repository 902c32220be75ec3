"""``pug log``: record everything of a robot to MCAP, and read it back.

    pug log [--robot R1] [--out FILE] [--flush S] [zenoh flags]      record until SIGINT/SIGTERM
    pug log show FILE [--topic TEXT] [--limit N]                     print a log as a person reads it
    pug log stats FILE [--json]                                      messages per topic

Recording: a subscriber on ``pug/<robot>/**`` hands each sample (with its arrival time) to a writer
thread, which decodes and validates it with the codec and writes it as JSON on an MCAP channel named by
its key expression, with the JSON Schema of its type from ``schemas/`` (so Foxglove can open the file:
it does not decode msgpack) in the plain form Foxglove's schema reader takes (:func:`viewer_schema`).
A sample that fails validation is written on ``pug/<robot>/_rejected`` (its key, the reason, its size
and first bytes) and counted; liveliness changes of
``pug/<robot>/alive/*`` go on ``pug/<robot>/_alive``.  MCAP's writer holds a chunk in memory until it
is full and never flushes on its own, so the writer thread closes the chunk and flushes the file every
``--flush`` seconds (default 0.1): a logger killed with ``kill -9`` loses at most that, plus what is
still queued.  A clean stop writes MCAP's summary and footer.

Reading uses MCAP's streaming reader, which also reads a file cut short (a killed logger's):
``read_log`` yields what is there and records that the file ends early.

Stable interface: ``register(sub)`` (the ``pug log`` subcommands), ``LogNode(session, robot, path)``
with ``run(stop)``, ``read_log(path) -> LogFile``, ``stats(path) -> dict``.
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
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import zenoh
from mcap.exceptions import InvalidMagic, McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from pug_agent.cli import dump_json
from pug_agent.errors import PugError
from pug_agent.transport.codec import (
    SCHEMAS,
    Reject,
    StatusMsg,
    encode,
    to_wire,
)
from pug_agent.transport.counters import Counters
from pug_agent.transport.order import new_publisher_id
from pug_agent.transport.session import add_zenoh_args, config_from_args
from pug_agent.transport.topics import Topics, check_chunk

log = logging.getLogger("pug.log")
PROCESS = "log"
SCHEMA_FILES = {"percepts": "percepts", "control": "control", "world": "world", "events": "event",
                "trace": "trace", "status": "status"}  # fmt: skip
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

    def __init__(self, path: str | Path, robot: str) -> None:
        self.path = Path(path)
        self.topics = Topics(robot)
        self._file = open(self.path, "wb")  # noqa: SIM115  # closed in close()
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="pug")
        from importlib.metadata import version

        started = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        meta = {"robot": robot, "keys": self.topics.all, "started": started}
        self._writer.add_metadata("pug", {**meta, "pug": version("pug"), "zenoh": version("eclipse-zenoh")})
        self._file.flush()  # the header is on disk even if no message ever comes
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        self.messages = 0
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

    def rejected(self, key: str, reason: str, payload: bytes, log_ns: int) -> None:
        data = {"key": key, "reason": reason, "size": len(payload), "head": payload[:64].hex()}
        self._add(f"{self.topics.prefix}/_rejected", "_rejected", data, log_ns, log_ns)

    def alive(self, key: str, alive: bool, log_ns: int) -> None:
        self._add(f"{self.topics.prefix}/_alive", "_alive", {"key": key, "alive": alive}, log_ns, log_ns)

    def flush(self) -> None:
        self._writer.flush()

    def close(self) -> None:
        self._writer.finish()
        self._file.close()


_STOP = object()
QUEUE_MAX = 100_000  # samples waiting for the writer; beyond, new ones are dropped and counted


class LogNode:
    """The recording process: a Zenoh subscriber feeding a writer thread."""

    def __init__(
        self, session: zenoh.Session, robot: str, path: str | Path, flush_interval: float = 0.1
    ) -> None:
        if not flush_interval > 0:
            raise ValueError(f"the flush interval must be positive, got {flush_interval}")
        self.session = session
        self.topics = Topics(robot)
        self.path = Path(path)
        self.flush_interval = flush_interval
        self.counters = Counters()
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=QUEUE_MAX)
        self._started = time.monotonic()
        self.dropped = 0  # samples dropped because the writer fell QUEUE_MAX behind
        self.failure = ""  # why writing stopped (disk full, ...), if it did
        self.flushes = 0
        self.written = 0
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
                    "dropped": self.dropped,
                    "queued": self._queue.qsize(),
                }
            },
            counters=self.counters.snapshot(),
            values={"file": self.path.name} if _is_name(self.path.name) else {},
            publisher=self.publisher,
        )
        query.reply(self.topics.status(PROCESS), encode(status))

    def _write(self, out: McapLog, stop: threading.Event) -> None:
        try:
            self._write_loop(out)
        except OSError as exc:  # disk full, file gone: nothing more can be logged
            self.failure = f"cannot write {self.path}: {exc.strerror or exc}"
            log.error("%s", self.failure)
            stop.set()
        except Exception:  # a bug: say so and stop, rather than let the queue fill in silence
            self.failure = "the writer failed"
            log.exception("the writer failed")
            stop.set()

    def _write_loop(self, out: McapLog) -> None:
        next_flush = time.monotonic() + self.flush_interval
        dirty = False
        while True:
            timeout = max(0.0, next_flush - time.monotonic())
            try:
                item = self._queue.get(timeout=timeout)
            except queue.Empty:
                item = None
            if item is _STOP:
                return
            if item is not None:
                what, key, value, log_ns = item
                if what == "sample":
                    out.sample(key, value, log_ns, self.counters)
                else:
                    out.alive(key, value, log_ns)
                self.written = out.messages
                dirty = True
            if time.monotonic() >= next_flush:
                if dirty:
                    out.flush()
                    self.flushes += 1
                    dirty = False
                next_flush = time.monotonic() + self.flush_interval

    def run(self, stop: threading.Event) -> int:
        out = McapLog(self.path, self.topics.robot)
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
            if not self.failure:
                out.close()
            log.info("log %s: %d messages in %s", t.robot, out.messages, self.path)
        return 1 if self.failure else 0


def _is_name(text: str) -> bool:
    return 0 < len(text) <= 64 and not any(c.isspace() or c in "()[]^\"';\\" for c in text)


# --------------------------------------------------------------------------- reading


@dataclass
class LogRecord:
    topic: str
    schema: str
    log_time: float  # seconds, UNIX
    publish_time: float
    sequence: int
    data: Any  # the decoded JSON (None if it is not JSON)


@dataclass
class LogFile:
    path: Path
    records: list[LogRecord] = field(default_factory=list)
    complete: bool = False  # the file ends with MCAP's footer (a clean stop)
    problem: str = ""  # why reading stopped early


def iter_log(path: str | Path, into: LogFile) -> Iterator[LogRecord]:
    """The messages of an MCAP file in file order; a file cut short ends the iteration (``into`` says
    so) instead of raising."""
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    with open(path, "rb") as f:
        reader = StreamReader(f, skip_magic=False, emit_chunks=False, validate_crcs=True)
        try:
            for rec in reader.records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec.name
                elif isinstance(rec, Channel):
                    channels[rec.id] = (rec.topic, schemas.get(rec.schema_id, ""))
                elif isinstance(rec, Message):
                    topic, schema = channels.get(rec.channel_id, (f"<channel {rec.channel_id}>", ""))
                    try:
                        data = json.loads(rec.data)
                    except ValueError:
                        data = None
                    yield LogRecord(
                        topic, schema, rec.log_time / 1e9, rec.publish_time / 1e9, rec.sequence, data
                    )
            into.complete = True
        except InvalidMagic:
            raise  # not MCAP at all
        except Exception as exc:  # a file cut short fails in many ways (EndOfFile, struct, zstd, CRC)
            into.problem = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


def read_log(path: str | Path) -> LogFile:
    out = LogFile(Path(path))
    out.records = list(iter_log(path, out))
    return out


def stats(path: str | Path) -> dict[str, Any]:
    """Messages per topic (and rejected samples per key), first and last log times."""
    lf = LogFile(Path(path))
    topics: dict[str, dict[str, Any]] = {}
    rejected: dict[str, int] = {}
    first = last = None
    for r in iter_log(path, lf):
        t = topics.setdefault(
            r.topic, {"messages": 0, "first": r.log_time, "last": r.log_time, "schema": r.schema}
        )
        t["messages"] += 1
        t["last"] = r.log_time
        first = r.log_time if first is None else min(first, r.log_time)
        last = r.log_time if last is None else max(last, r.log_time)
        if r.schema == "pug.rejected" and isinstance(r.data, dict):
            key = str(r.data.get("key", "?"))
            rejected[key] = rejected.get(key, 0) + 1
    span = (last - first) if first is not None and last is not None else 0.0
    for t in topics.values():
        dur = t["last"] - t["first"]
        t["rate_hz"] = (t["messages"] - 1) / dur if dur > 0 else 0.0
    return {
        "file": str(path),
        "complete": lf.complete,
        "problem": lf.problem,
        "messages": sum(t["messages"] for t in topics.values()),
        "duration": span,
        "topics": dict(sorted(topics.items())),
        "rejected": dict(sorted(rejected.items())),
    }


# --------------------------------------------------------------------------- printing


def _num(x: Any) -> str:
    return f"{x:.3f}".rstrip("0").rstrip(".") if isinstance(x, float) else str(x)


def _attrs(a: dict[str, Any]) -> str:
    return " ".join(f"{k}={_num(v)}" for k, v in a.items())


def _id(x: Any) -> str:
    return " ".join(x) if isinstance(x, list) else str(x)


def _item(i: dict[str, Any]) -> str:
    head = " ".join([i["name"], *i.get("args", [])])
    return f"{i['kind']} ({head}) {_attrs(i.get('values', {}))}".rstrip()


def summary(rec: LogRecord) -> str:
    d = rec.data
    if not isinstance(d, dict):
        return "(not JSON)"
    s = rec.schema
    if s in ("pug.percepts", "pug.world"):
        head = f"t={_num(d['time'])}  " if s == "pug.world" else ""
        return head + " | ".join(f"{_id(e['id'])} {_attrs(e['attributes'])}" for e in d.get("entities", []))
    if s == "pug.control":
        extra = f"  (from percepts #{d['percept_seq']})" if d.get("percept_seq") is not None else ""
        note = f"  [{d['note']}]" if d.get("note") else ""
        return f"{d['robot']} {_attrs(d['controls'])}{extra}{note}"
    if s == "pug.event":
        return f"{d['kind']} from {d['source']}: {d.get('text', '')}  {_attrs(d.get('data', {}))}".rstrip()
    if s == "pug.trace":
        items = "; ".join(_item(i) for i in d.get("items", []))
        return f"{d['level']} cycle {d['cycle']}: {items or '(nothing)'}"
    if s == "pug.status":
        loops = "; ".join(f"{k} {_attrs(v)}" for k, v in d.get("loops", {}).items())
        return f"{d['process']} up {_num(d['uptime'])} s  {loops}"
    if s == "pug.rejected":
        return f"REJECTED {d.get('key')}: {d.get('reason')} ({d.get('size')} bytes)"
    if s == "pug.alive":
        return f"{d.get('key')} {'appears' if d.get('alive') else 'is gone'}"
    return json.dumps(d)[:200]


def show(path: str | Path, out: TextIO, topic: str = "", limit: int | None = None) -> LogFile:
    lf = LogFile(Path(path))
    t0: float | None = None
    shown = 0
    for r in iter_log(path, lf):
        if t0 is None:
            t0 = r.log_time
            print(f"# {path}: starts {time.strftime('%Y-%m-%d %H:%M:%S', time.gmtime(t0))} UTC", file=out)
        if topic and topic not in r.topic:
            continue
        if limit is not None and shown >= limit:
            break
        seq = r.data.get("seq", r.sequence) if isinstance(r.data, dict) else r.sequence
        print(f"{r.log_time - t0:9.3f}  {r.topic:<22} #{seq:<6} {summary(r)}", file=out)
        shown += 1
    if lf.problem:
        print(f"# the file ends early ({lf.problem}): a logger stopped without finishing it", file=out)
    return lf


# --------------------------------------------------------------------------- command line


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("log", help="record a robot's topics to MCAP; show or count a log")
    add_args(p)
    p.set_defaults(func=cmd_record)
    inner = p.add_subparsers(dest="log_command", metavar="{show,stats}")
    s = inner.add_parser("show", help="print a log as a person reads it")
    s.add_argument("file", metavar="FILE")
    s.add_argument("--topic", default="", metavar="TEXT", help="only topics containing TEXT")
    s.add_argument("--limit", type=int, metavar="N", help="at most N messages")
    s.set_defaults(func=cmd_show)
    s = inner.add_parser("stats", help="count the messages of a log per topic")
    s.add_argument("file", metavar="FILE")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=cmd_stats)


def add_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", default="R1", metavar="ID", help="the robot whose topics to record (R1)")
    p.add_argument("--out", metavar="FILE", help="the MCAP file (default: pug-ROBOT-YYYYmmdd-HHMMSS.mcap)")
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
    path = Path(args.out or f"pug-{robot}-{time.strftime('%Y%m%d-%H%M%S')}.mcap")
    logging.basicConfig(
        level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s", stream=sys.stderr
    )
    stop = threading.Event()
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
    try:
        with zenoh.open(conf) as session:
            node = LogNode(session, robot, path, args.flush)
            return node.run(stop)
    except OSError as exc:
        raise PugError(f"cannot write {path}: {exc.strerror}") from None
    except ValueError as exc:
        raise PugError(str(exc)) from None


def _readable(path: str) -> None:
    if not Path(path).is_file():
        raise PugError(f"no such file: {path}")


def cmd_show(args: argparse.Namespace) -> int:
    _readable(args.file)
    try:
        lf = show(args.file, sys.stdout, args.topic, args.limit)
    except McapError as exc:  # not MCAP at all (bad magic)
        raise PugError(f"{args.file}: {exc}") from None
    return 0 if lf.complete or lf.problem else 1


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


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="pug")
    register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["log", *(argv or [])])
    try:
        return int(args.func(args))
    except PugError as exc:
        print(exc.render(), file=sys.stderr)
        return 2
