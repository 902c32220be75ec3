"""``pug log recover``: a log cut short by a crash, rewritten as a complete MCAP file.

A logger killed with ``kill -9`` (or a machine that lost power) leaves a file with no summary and no
footer: MCAP's streaming reader reads it up to the cut, but the indexed reader
(``mcap.reader.make_reader``) and Foxglove refuse it.  :func:`recover` reads the file with the
streaming reader, checking every chunk's CRC, and writes each record it can read, in file order
(header, schemas, channels, messages with their times and sequence numbers, metadata, attachments),
through MCAP's writer, which adds the chunk indexes, the summary (statistics included) and the footer.
It adds one metadata record, ``pug.recovered``, saying what was recovered from what.

What is lost is only what the crash lost: the tail after the last record that reached the disk whole
(for pug's logger, at most its last ``--flush`` interval; a chunk torn in the middle of its write fails
its CRC or its length and is left out).  The new file is written beside the old one under a temporary
name, flushed to disk, and only then renamed over it (or written to ``out``, a new file that never
replaces an existing one), so a crash during recovery loses nothing either.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from mcap.exceptions import InvalidMagic
from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from pug_agent.errors import PugError
from pug_agent.logs import paths


@dataclass(frozen=True, slots=True)
class Recovery:
    messages: int  # messages in the complete log
    channels: int
    problem: str  # how the file ended early ("" when it was complete)
    written: Path | None  # the complete log, or None when the file was complete already


def recover(path: str | Path, out: str | Path | None = None) -> Recovery:
    """Make the log at ``path`` complete: in place (atomically), or as the new file ``out``."""
    path = Path(path)
    if path.stat().st_size == 0:
        raise PugError(f"{path} is empty: nothing to recover")
    complete = _summary(path)
    if complete is not None:
        return Recovery(complete[0], complete[1], "", None)
    target = Path(out) if out is not None else path
    temp, f = paths.create(path.with_name(f".{path.name}.recovering"))
    try:
        with f:
            result = _rewrite(path, f)
            f.flush()
            os.fsync(f.fileno())
        if out is None:
            os.replace(temp, path)
            written = path
        else:
            written = paths.next_free(target)
            os.link(temp, written)  # fails rather than replace a file that appeared meanwhile
            temp.unlink()
    except BaseException:
        temp.unlink(missing_ok=True)
        raise
    return Recovery(result[0], result[1], result[2], written)


def _rewrite(path: Path, f: BinaryIO) -> tuple[int, int, str]:
    writer = Writer(f, compression=CompressionType.ZSTD)
    schemas: dict[int, int] = {0: 0}  # id in the old file -> id in the new one (0: no schema)
    channels: dict[int, int] = {}
    messages = 0
    problem = ""
    started = False
    with open(path, "rb") as src:
        reader = StreamReader(  # no record is longer than the file: a corrupt length allocates nothing
            src,
            skip_magic=False,
            emit_chunks=False,
            validate_crcs=True,
            record_size_limit=os.fstat(src.fileno()).st_size,
        )
        try:
            for rec in reader.records:
                if isinstance(rec, Header):
                    writer.start(profile=rec.profile, library=rec.library)
                    started = True
                    continue
                if not started:  # a file cut inside its header: nothing else can follow
                    writer.start(profile="", library="pug")
                    started = True
                if isinstance(rec, Schema) and rec.id not in schemas:
                    schemas[rec.id] = writer.register_schema(rec.name, rec.encoding, rec.data)
                elif isinstance(rec, Channel) and rec.id not in channels:
                    schema = schemas.get(rec.schema_id, 0)
                    channels[rec.id] = writer.register_channel(
                        rec.topic, rec.message_encoding, schema, dict(rec.metadata)
                    )
                elif isinstance(rec, Message) and rec.channel_id in channels:
                    writer.add_message(
                        channels[rec.channel_id],
                        log_time=rec.log_time,
                        data=rec.data,
                        publish_time=rec.publish_time,
                        sequence=rec.sequence,
                    )
                    messages += 1
                elif isinstance(rec, Metadata):
                    writer.add_metadata(rec.name, dict(rec.metadata))
                elif isinstance(rec, Attachment):
                    writer.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type, rec.data)
        except InvalidMagic:
            raise PugError(f"{path}: not an MCAP file") from None
        except Exception as exc:  # a file cut short fails in many ways (EndOfFile, struct, zstd, CRC)
            problem = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    if not started:  # the magic, then nothing whole: an empty log
        writer.start(profile="", library="pug")
    writer.add_metadata(
        "pug.recovered",
        {
            "from": path.name,
            "problem": problem or "none",
            "messages": str(messages),
            "recovered": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        },
    )
    writer.finish()
    return messages, len(channels), problem


def _summary(path: Path) -> tuple[int, int] | None:
    """Messages and channels of a file that has a summary and a footer the indexed reader accepts;
    None for any other file."""
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
    except Exception:  # no footer, or no MCAP at all: the reader fails in many ways (struct, EOF, ...)
        return None
    if summary is None or summary.statistics is None:
        return None
    return summary.statistics.message_count, len(summary.channels)
