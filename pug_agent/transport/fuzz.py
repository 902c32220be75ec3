"""Hostile payloads for the boundary, seeded: what tests, benchmarks and fault injection send.

``payloads(kind, seed)`` yields ``(family, payload)`` pairs without end, the same ones for the same seed.
The families, each about as often:

===============  ===============================================================================
family           what
===============  ===============================================================================
``random``       random bytes (0 to 4 KiB), half of them after a msgpack map header
``bytes``        a valid message's payload with a few bytes flipped, replaced, inserted, removed,
                 repeated, or cut short
``value``        a valid message with one value replaced (by null, a bool, a string with spaces, a
                 long one, an array, a map, a bytes value, a negative or fractional number...), one
                 field removed, or an array item repeated
``deep``         arrays and maps nested 1 to 1,100 deep (msgpack itself stops at 1024), alone or
                 in place of a value of a valid message
``huge``         headers that claim 2**32-1 entries, arrays of up to 60,000 items, maps of
                 thousands of entries, strings of up to 60,000 characters, payloads over 64 KiB
``non-finite``   NaN, infinity or -infinity (as 64- or 32-bit floats) in place of a value
``integer``      integers at the edges of msgpack's range (2**64-1, 2**63, -2**63, ...) in place
                 of a value
``unknown-key``  unknown keys added to a map, some of them not names (too long, with spaces, empty,
                 integers, bytes)
===============  ===============================================================================

A few of them are still valid messages (a mutation may keep a message valid).  :func:`run` sends
``n`` payloads of a kind through the receivers' own path (:meth:`Counters.admit`, with the order check
for percepts and controls, as the agent and the simulator do) and reports what became of them:
accepted, rejected by code, and escaped (an exception out of the boundary: must be none); every
accepted message must encode and decode back to itself and be writable as JSON.
"""

from __future__ import annotations

import json
import logging
import math
import random
import struct
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from itertools import islice
from typing import Any

import msgpack

from pug_agent.transport.codec import (
    KINDS,
    ControlMsg,
    EntityMsg,
    EventMsg,
    GoalItem,
    IntentionItem,
    Message,
    PaidItem,
    PerceptsMsg,
    PlanReplyMsg,
    PlanRequestMsg,
    Reject,
    SegmentItem,
    StatusMsg,
    TopicCount,
    TraceItem,
    TraceMsg,
    WorldMsg,
    decode,
    encode,
    to_wire,
)
from pug_agent.transport.counters import Counters
from pug_agent.transport.order import Order

FAMILIES = ("random", "bytes", "value", "deep", "huge", "non-finite", "integer", "unknown-key")
STAMP = 1_700_000_000.0  # the valid messages' stamp (fixed, so a seed gives the same payloads)
PUBLISHER = "fuzz-0123456789abcdef"
ORDERED = ("percepts", "control")  # the kinds whose receivers check seq and stamp


def sample(kind: str, seq: int = 1, stamp: float = STAMP, publisher: str = PUBLISHER) -> Message:
    """A valid message of ``kind`` with something in every field."""
    p = publisher
    ents = (
        EntityMsg("robot", "R1", {"radius": 0.15, "move-rate": 0.0, "turn-rate": 0.0}),
        EntityMsg("object", "O1", {"type": "obstacle", "distance": 2.0, "angle": 10.0, "radius": 0.4}),
        EntityMsg("object", ("R1", "O3"), {"type": "target", "distance": 6.0, "angle": -5.0, "radius": 0.4}),
    )
    if kind == "percepts":
        return PerceptsMsg(seq, stamp, ents, 2.5, publisher=p)
    if kind == "control":
        return ControlMsg(seq, stamp, "R1", {"move-rate": 0.05, "turn-rate": -1.0}, 7, "ok", publisher=p)
    if kind == "world":
        return WorldMsg(seq, stamp, 3.25, ents, publisher=p)
    if kind == "events":
        data: dict[str, float | str] = {"object": "O1", "t": 1.5}
        return EventMsg(seq, stamp, "collision", "sim", "R1 touches O1", data, publisher=p)
    if kind == "trace":
        items = (
            TraceItem("belief", "robot-at", ("R1", "O3"), {"veracity": 0.45}),
            TraceItem("intention", "move-to", ("R1", "O3"), {"activation": 0.5, "skill": "move-to"}),
        )
        return TraceMsg(seq, stamp, "beliefs", 12, items, publisher=p)
    if kind == "status":
        counts = {"pug/R1/control": TopicCount(60, 2, "bad", {"not-msgpack": 2}, 1)}
        loops = {"step": {"rate_hz": 50.0, "runs": 175, "overruns": 0}}
        return StatusMsg(seq, stamp, "sim", 3.5, loops, counts, {"world": "figure1", "n": 2.0}, publisher=p)
    if kind == "plan-request":
        paid = (PaidItem(0, "robot-at", ("R1", "O3")),)
        goals = (GoalItem("robot-at", ("R1", "O3")),)
        return PlanRequestMsg(seq, stamp, "R1", "ab" * 32, 0.5, ents, paid, goals, 2.0, publisher=p)
    if kind == "plan-reply":
        move = (IntentionItem("move-to", ("R1", "O3")),)
        seg = (SegmentItem("robot-at", ("R1", "O3"), move, 12.5, 90),)
        return PlanReplyMsg(seq, stamp, "R1", "ab" * 32, 150.0, move, seg, "failed", "no", publisher=p)
    raise ValueError(f"unknown kind {kind!r}; expected one of {', '.join(KINDS)}")


# --------------------------------------------------------------------------- building blocks

_MARK = "\x00pug-fuzz-mark\x00"
_PACKED_MARK = msgpack.packb(_MARK)


def _paths(obj: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [prefix]
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out += _paths(v, (*prefix, i))
    return out


def _replace(obj: Any, path: tuple[Any, ...], value: Any, delete: bool = False) -> Any:
    """A copy of ``obj`` with the value at ``path`` replaced (or deleted), sharing the rest."""
    if not path:
        return value
    head, rest = path[0], path[1:]
    copy: Any = dict(obj) if isinstance(obj, dict) else list(obj)
    if not rest and delete:
        del copy[head]
    else:
        copy[head] = _replace(obj[head], rest, value, delete)
    return copy


def _at(obj: Any, path: tuple[Any, ...]) -> Any:
    for p in path:
        obj = obj[p]
    return obj


def _pack(obj: Any) -> bytes:
    return bytes(msgpack.packb(obj, use_bin_type=True))


def _splice(wire: Any, path: tuple[Any, ...], raw: bytes) -> bytes:
    """The payload of ``wire`` with the value at ``path`` replaced by the raw msgpack bytes ``raw`` (for
    values msgpack cannot pack itself: too deep, lying headers, 32-bit floats)."""
    return _pack(_replace(wire, path, _MARK)).replace(_PACKED_MARK, raw, 1)


def _deep(rng: random.Random, depth: int) -> bytes:
    """``depth`` containers, one in another, as raw msgpack (an array of one or a map of one key)."""
    kind = rng.choice(("array", "map", "mixed"))
    parts = []
    for _ in range(depth):
        if kind == "array" or (kind == "mixed" and rng.random() < 0.5):
            parts.append(b"\x91")
        else:
            parts.append(b"\x81\xa1k")
    return b"".join(parts) + rng.choice((b"\xc0", b"\x90", b"\x80", b"\x01"))


_EDGE_INTS = (2**64 - 1, 2**63, 2**63 - 1, -(2**63), -(2**31), -1, 2**32, 2**53 + 1)
_POOL: tuple[Any, ...] = (None, True, False, 0, -1, 1.5, -2.25, 1e308, "", "a b", "R(1)", "x" * 65,
                          "^id", "\u00e9\u00e8", "x" * 2000, [], ["A"], [1, 2], {}, {"k": 1.0}, {"k": "v"},
                          b"\x00\x01", "pug.control")  # fmt: skip


class _Kind:
    """What the families mutate, for one kind: its valid message as a map, its payload, its paths."""

    def __init__(self, kind: str) -> None:
        self.wire = to_wire(sample(kind))
        self.payload = encode(sample(kind))
        self.paths = _paths(self.wire)[1:]  # not the root itself
        self.leaves = [p for p in self.paths if not isinstance(_at(self.wire, p), (dict, list))]
        self.numbers = [p for p in self.leaves if isinstance(_at(self.wire, p), (int, float))]
        self.maps = [()] + [p for p in self.paths if isinstance(_at(self.wire, p), dict)]
        self.arrays = [p for p in self.paths if isinstance(v := _at(self.wire, p), list) and v]


def _random(rng: random.Random, k: _Kind) -> bytes:
    n = rng.choice((rng.randrange(0, 16), rng.randrange(0, 256), rng.randrange(0, 4096)))
    body = rng.randbytes(n)
    return (bytes([0x80 | rng.randrange(16)]) + body) if rng.random() < 0.5 else body


def _bytes(rng: random.Random, k: _Kind) -> bytes:
    data = bytearray(k.payload)
    for _ in range(rng.randint(1, 8)):
        if not data:
            break
        i = rng.randrange(len(data))
        op = rng.randrange(6)
        if op == 0:
            data[i] ^= 1 << rng.randrange(8)
        elif op == 1:
            data[i] = rng.randrange(256)
        elif op == 2:
            data.insert(i, rng.randrange(256))
        elif op == 3:
            del data[i]
        elif op == 4:
            j = min(len(data), i + rng.randint(1, 32))
            data[i:i] = data[i:j]
        else:
            del data[i:]
    return bytes(data)


def _value(rng: random.Random, k: _Kind) -> bytes:
    path = rng.choice(k.paths)
    roll = rng.random()
    if roll < 0.2:
        return _pack(_replace(k.wire, path, None, delete=True))
    if roll < 0.3 and k.arrays:  # an array with one of its items twice (the same entity twice, ...)
        path = rng.choice(k.arrays)
        items = list(_at(k.wire, path))
        items.insert(rng.randrange(len(items) + 1), rng.choice(items))
        return _pack(_replace(k.wire, path, items))
    return _pack(_replace(k.wire, path, rng.choice(_POOL)))


def _deep_family(rng: random.Random, k: _Kind) -> bytes:
    depth = rng.choice(
        (rng.randint(1, 12), rng.randint(12, 1000), rng.randint(1015, 1030), 1020, 1023, 1024, 1100)
    )
    raw = _deep(rng, depth)
    return raw if rng.random() < 0.3 else _splice(k.wire, rng.choice(k.paths), raw)


def _huge(rng: random.Random, k: _Kind) -> bytes:
    choice = rng.randrange(7)
    if choice == 0:  # a header that claims the most entries and has nothing behind it
        raw = rng.choice((b"\xdd", b"\xdf", b"\xdb", b"\xc6")) + b"\xff\xff\xff\xff"
    elif choice == 1:
        raw = _pack([rng.randrange(128) for _ in range(rng.choice((1025, 5000, 60_000)))])
    elif choice == 2:
        raw = _pack({f"k{i}": 1.0 for i in range(rng.choice((65, 1025, 3000)))})
    elif choice == 3:
        raw = _pack("x" * rng.choice((1025, 4097, 60_000)))
    elif choice == 4:
        raw = _pack(bytes(rng.choice((4097, 60_000))))
    elif choice == 5:
        raw = _pack([{"type": "object", "id": f"O{i}", "attributes": {}} for i in range(300)])
    else:  # over 64 KiB
        return k.payload + bytes(70_000)
    return raw if rng.random() < 0.2 else _splice(k.wire, rng.choice(k.paths), raw)


def _non_finite(rng: random.Random, k: _Kind) -> bytes:
    value = rng.choice((math.nan, math.inf, -math.inf))
    path = rng.choice(k.numbers if rng.random() < 0.8 else k.leaves)
    if rng.random() < 0.5:
        return _splice(k.wire, path, b"\xca" + struct.pack(">f", value))  # a 32-bit float
    return _pack(_replace(k.wire, path, value))


def _integer(rng: random.Random, k: _Kind) -> bytes:
    path = rng.choice(k.numbers if rng.random() < 0.8 else k.leaves)
    return _pack(_replace(k.wire, path, rng.choice(_EDGE_INTS)))


def _unknown_key(rng: random.Random, k: _Kind) -> bytes:
    path = rng.choice(k.maps)
    target = dict(_at(k.wire, path))
    for _ in range(rng.randint(1, 3)):
        key = rng.choice(("extra", "x" * 65, "a b", "", "speed", "entities2", 7, -1, b"key"))
        target[key] = rng.choice(_POOL)
    return _pack(_replace(k.wire, path, target))


_MAKERS = {
    "random": _random,
    "bytes": _bytes,
    "value": _value,
    "deep": _deep_family,
    "huge": _huge,
    "non-finite": _non_finite,
    "integer": _integer,
    "unknown-key": _unknown_key,
}


def payloads(kind: str, seed: int = 0) -> Iterator[tuple[str, bytes]]:
    """``(family, payload)`` for ``kind``, without end; the same sequence for the same seed."""
    rng = random.Random(f"pug-fuzz:{seed}:{kind}")
    k = _Kind(kind)
    while True:
        family = rng.choice(FAMILIES)
        yield family, _MAKERS[family](rng, k)


# --------------------------------------------------------------------------- the harness


@dataclass
class Result:
    """What became of ``payloads`` payloads of ``kind`` sent through the boundary."""

    kind: str
    payloads: int = 0
    accepted: int = 0
    rejected: dict[str, int] = field(default_factory=dict)  # by code
    escaped: int = 0  # exceptions out of the boundary: must be 0
    unfaithful: int = 0  # accepted messages that do not encode and decode back to themselves: must be 0
    counted: int = 0  # accepted + rejected as the counters have them: must equal payloads
    seconds: float = 0.0
    families: dict[str, int] = field(default_factory=dict)
    first_escape: str = ""


def _quiet() -> logging.Logger:
    log = logging.getLogger("pug.fuzz")
    log.propagate = False
    log.disabled = True  # a reject line a second is noise here; the counts say it all
    return log


def run(kind: str, n: int, seed: int = 0) -> Result:
    """Send ``n`` payloads of :func:`payloads` through :meth:`Counters.admit`, as a receiver does."""
    topic = f"pug/R1/{kind}"
    counters = Counters(logger=_quiet())
    order = Order(clock=lambda: STAMP) if kind in ORDERED else None
    out = Result(kind)
    start = time.perf_counter()
    for family, payload in islice(payloads(kind, seed), n):
        out.payloads += 1
        out.families[family] = out.families.get(family, 0) + 1
        try:
            got = counters.admit(kind, topic, payload, order=order)
        except Exception as exc:  # the boundary let one out: what this harness is here to find
            out.escaped += 1
            out.first_escape = out.first_escape or f"{family}: {type(exc).__name__}: {str(exc)[:200]}"
            continue
        if isinstance(got, Reject):
            out.rejected[got.code] = out.rejected.get(got.code, 0) + 1
            continue
        out.accepted += 1
        try:  # sent on again (agent, tools) and written as JSON (the logger)
            faithful = decode(kind, encode(got)) == got and bool(json.dumps(to_wire(got), allow_nan=False))
        except Exception:  # an accepted message that cannot be sent again is not a message
            faithful = False
        out.unfaithful += not faithful
    out.seconds = time.perf_counter() - start
    count = counters.get(topic)
    out.counted = count.accepted + count.rejected
    return out
