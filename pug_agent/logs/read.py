"""Reading a pug MCAP log as it is on disk, whole or cut short.

Reading uses MCAP's streaming reader, which also reads a file cut short (a killed logger's):
:func:`iter_log` yields what is there and records that the file ends early, and :func:`show` and
:func:`stats` print and count it.  The indexed reader (``mcap.reader.make_reader``, Foxglove) needs
the summary and footer of a clean stop: ``pug log recover`` (:mod:`.recover`) rewrites a cut file
into one that has them.
"""

from __future__ import annotations

import json
import os
import re
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from mcap.exceptions import InvalidMagic
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader

from pug_agent.transport import shown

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
    stopped: bool = False  # stopped on purpose before the end (show's limit): complete says nothing


def iter_log(path: str | Path, into: LogFile) -> Iterator[LogRecord]:
    """The messages of an MCAP file in file order; a file cut short ends the iteration (``into`` says
    so) instead of raising."""
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    with open(path, "rb") as f:
        reader = StreamReader(  # no record is longer than the file: a corrupt length allocates nothing
            f,
            skip_magic=False,
            emit_chunks=False,
            validate_crcs=True,
            record_size_limit=os.fstat(f.fileno()).st_size,
        )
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


def is_view(topic: str) -> bool:
    """A channel of the live view (``/pug/<robot>/view/<name>``, written for Foxglove), not a topic."""
    return VIEW.match(topic) is not None


VIEW = re.compile(r"/pug/[^/]+/view/")  # what pug_agent.view.scene.topic() names


def summary(rec: LogRecord, width: int | None = shown.WIDTH) -> str:
    """One line for a record (:mod:`pug_agent.transport.shown`: short unless ``width`` is None)."""
    d = rec.data
    if not isinstance(d, dict):
        return "(not JSON)"
    s = rec.schema
    try:
        if s == "pug.percepts":
            return shown.entities(d.get("entities", []), width)
        if s == "pug.world":
            return f"t={shown.number(d['time'])}  {shown.entities(d.get('entities', []), width)}"
        if s == "pug.control":
            extra = f"  (from percepts #{d['percept_seq']})" if d.get("percept_seq") is not None else ""
            note = f"  [{d['note']}]" if d.get("note") else ""
            return f"{d['robot']} {shown.values(d['controls'])}{extra}{note}"
        if s == "pug.event":
            return shown.event(d, width)
        if s == "pug.trace":
            return shown.trace(d, width)
        if s == "pug.status":
            loops = "; ".join(f"{k} {shown.values(v)}" for k, v in d.get("loops", {}).items())
            return shown.joined([f"{d['process']} up {shown.number(d['uptime'])} s  {loops}"], "", width)
        if s == "pug.rejected":
            return f"REJECTED {d.get('key')}: {d.get('reason')} ({d.get('size')} bytes)"
        if s == "pug.alive":
            return f"{d.get('key')} {'appears' if d.get('alive') else 'is gone'}"
    except (KeyError, TypeError, AttributeError):  # a record of another shape than its schema says
        pass
    text = json.dumps(d)
    return text if width is None or len(text) <= width else text[: width - 3] + "..."


def show(
    path: str | Path,
    out: TextIO,
    topic: str = "",
    limit: int | None = None,
    *,
    views: bool = False,
    width: int | None = shown.WIDTH,
) -> LogFile:
    """Print a log, a line per message; the view's channels only with ``views`` (or a ``topic`` that
    names one of them)."""
    lf = LogFile(Path(path))
    t0: float | None = None
    count = 0
    for r in iter_log(path, lf):
        if t0 is None:
            t0 = r.log_time
            print(f"# {path}: starts {time.strftime('%Y-%m-%d %H:%M:%S', time.gmtime(t0))} UTC", file=out)
        if topic and topic not in r.topic:
            continue
        if is_view(r.topic) and not (views or (topic and "view" in topic)):
            continue
        if limit is not None and count >= limit:
            lf.stopped = True
            break
        seq = r.data.get("seq", r.sequence) if isinstance(r.data, dict) else r.sequence
        print(f"{r.log_time - t0:9.3f}  {r.topic:<22} #{seq:<6} {summary(r, width)}", file=out)
        count += 1
    if lf.problem:
        print(f"# the file ends early ({lf.problem}): a logger stopped without finishing it", file=out)
    return lf
