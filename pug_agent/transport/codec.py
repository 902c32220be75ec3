"""Wire messages: msgpack payloads decoded and validated at the boundary into typed values.

Stable interface (the agent daemon, the simulator, the logger and user sensors rely on it):

* ``encode(msg) -> bytes``: a message dataclass to its msgpack payload.
* ``decode(kind, payload) -> msg``: ``kind`` is one of :data:`KINDS` (``"percepts"``, ``"control"``,
  ``"world"``, ``"events"``, ``"trace"``, ``"status"``; see :meth:`Topics.kind_of`).  Anything that is not a
  valid message of that kind raises :class:`DecodeError` ``(topic, reason, code)``, and nothing else ever
  escapes, whatever the bytes: truncated or trailing bytes, a payload over :data:`MAX_PAYLOAD` bytes,
  containers nested deeper than :data:`MAX_DEPTH`, a field of the wrong type, a missing or unknown
  field, NaN or infinity anywhere, an unknown schema or version, more than :data:`MAX_ENTITIES`
  entities, ...  ``code`` is one of :data:`REJECTS`.  Values are never clamped.
* ``to_wire(msg) -> dict`` and ``from_wire(kind, obj) -> msg``: the same maps as plain Python data
  (what ``schemas/*.json`` describe; the logger writes them as JSON).
* ``brief(value) -> str``: any value shown in at most about 60 characters, without recursion (the only
  way error text shows a received value).

Every payload is a map with an envelope ``schema`` (e.g. ``"pug.percepts"``), ``version`` (1),
``publisher`` (an id its publisher picks at random when it starts), ``seq`` (that publisher's sequence
number on the topic, from 0, increasing) and ``stamp`` (the publisher's wall clock, UNIX seconds), plus
the fields of its type.  The message dataclasses validate themselves when built, so an ill-formed message
cannot exist in the process either: building one with bad values raises :class:`MessageError`.
``docs/topics.md`` is the contract for people; ``schemas/`` for programs.

Hostile input is bounded before anything is copied or walked: the payload's size first, then msgpack's
own limits on every string, array and map while it unpacks (it stops nesting at 1024 by itself), then
the nesting depth, level by level without recursion, and only then the fields.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import msgpack

from pug_agent.errors import PugError
from pug_agent.memory import Entity, EntityId

VERSION = 1
MAX_PAYLOAD = 64 * 1024  # bytes; larger payloads are rejected before unpacking
MAX_ENTITIES = 256  # entities in one percepts or world message
MAX_ATTRIBUTES = 64  # attributes of one entity, controls in one message, values in a map
MAX_ITEMS = 1024  # items of one trace message, loops and counters of one status message
MAX_ID_PARTS = 8  # parts of a compound id such as (R1 O3)
MAX_NAME = 64  # characters of a name (type, id part, attribute, kind, level, ...)
MAX_TEXT = 1024  # characters of free text (event text, reject reasons, notes)
MAX_DEPTH = 8  # containers nested in one payload (the messages use 4)
MAX_STRING = 4 * MAX_TEXT  # bytes of one msgpack string or binary (UTF-8: up to 4 bytes a character)
MAX_CONTAINER = MAX_ITEMS  # entries of one msgpack array or map, checked while unpacking
MAX_STAMP = 2.0**32  # stamps are UNIX seconds before 2106 (so nanoseconds fit 64 bits)

KINDS = ("percepts", "control", "world", "events", "trace", "status", "plan-request", "plan-reply")
PLAN_REFUSALS = ("knowledge", "request", "busy", "failed")  # why a planner did not plan (a reply's code)

# A name must be readable back as a symbol of the knowledge language (and print as itself).
_NAME = re.compile(r"[^\s()\[\]^\"';\\\x00-\x1f\x7f-\x9f]+")
# Text may hold tabs and newlines, but no other control character (they would drive a terminal).
_CONTROL = re.compile(r"[\x00-\x08\x0b-\x1f\x7f-\x9f]")

# Why a received message was dropped: the code of every reject, counted per topic in ``status``.
REJECTS: dict[str, str] = {
    "oversized": f"a payload over {MAX_PAYLOAD} bytes (refused before it is unpacked)",
    "not-msgpack": "not one complete msgpack value: truncated, trailing bytes, a bad type byte, bad "
    "UTF-8, a map key that is not a string, an extension type",
    "limit": f"containers nested deeper than {MAX_DEPTH}, or a string, array, map or text longer than "
    "its limit",
    "schema": "another schema or version than the topic's",
    "field": "a missing or unknown field",
    "type": "a value of the wrong type, or a name or id that is not one",
    "not-finite": "NaN or infinity",
    "range": "a number out of its range (a negative seq, a stamp before 1970 or after 2106, an integer "
    "over 64 bits)",
    "duplicate": "the same (type, id) twice in one message",
    "refused": "a valid message this receiver does not take (another robot's controls, a key that is "
    "not one of the robot's)",
    "stale": "a seq not newer than the last accepted from the same publisher (a replay, or out of order)",
    "stamp-old": "a stamp further behind the receiver's clock than its window allows",
    "stamp-future": "a stamp further ahead of the receiver's clock than its window allows",
    "internal": "an unexpected failure while decoding (a bug): counted, never raised",
}

AttrValue = float | str
Number = int | float

# The fields of every map on the wire: (all it may have, those it must have).  schemas/ is the contract;
# tests/transport/test_codec_tables.py checks that these, and the limits above, say what it says.
ENVELOPE = frozenset({"schema", "version", "publisher", "seq", "stamp"})
FIELDS: dict[str, tuple[frozenset[str], frozenset[str]]] = {
    # the messages, by kind, besides the envelope
    "percepts": (frozenset({"entities", "time"}), frozenset({"entities"})),
    "control": (frozenset({"robot", "controls", "percept_seq", "note"}), frozenset({"robot", "controls"})),
    "world": (frozenset({"time", "entities"}), frozenset({"time", "entities"})),
    "events": (frozenset({"kind", "source", "text", "data"}), frozenset({"kind", "source"})),
    "trace": (frozenset({"level", "cycle", "items"}), frozenset({"level", "cycle"})),
    "status": (
        frozenset({"process", "uptime", "loops", "counters", "values", "health"}),
        frozenset({"process", "uptime"}),
    ),
    # the maps inside them
    "entity": (frozenset({"type", "id", "attributes"}), frozenset({"type", "id", "attributes"})),
    "trace item": (frozenset({"kind", "name", "args", "values"}), frozenset({"kind", "name"})),
    "topic count": (
        frozenset({"accepted", "rejected", "last_reject", "reasons", "restarts"}),
        frozenset({"accepted", "rejected"}),
    ),
    "loop health": (
        frozenset({"state", "errors", "last_error", "last_error_stamp"}),
        frozenset({"state", "errors"}),
    ),
    # a planner's query and its answer (pug/<service>/plan/motion and .../task), and their maps
    "plan-request": (
        frozenset({"robot", "knowledge", "threshold", "entities", "ledger", "goals", "seconds", "memory"}),
        frozenset({"robot", "knowledge", "threshold", "entities", "ledger", "seconds"}),
    ),
    "plan-reply": (
        frozenset({"robot", "knowledge", "code", "error", "intentions", "segments", "ms"}),
        frozenset({"robot", "knowledge", "ms"}),
    ),
    "paid": (frozenset({"motive", "name", "id"}), frozenset({"motive", "name", "id"})),
    "goal": (frozenset({"name", "id"}), frozenset({"name", "id"})),
    "intention": (frozenset({"skill", "args"}), frozenset({"skill", "args"})),
    "track": (
        frozenset({"skill", "args", "integral", "mismatch", "rate", "done"}),
        frozenset({"skill", "args", "integral", "mismatch", "rate"}),
    ),
    "segment": (
        frozenset({"name", "id", "intentions", "utility", "steps"}),
        frozenset({"name", "id", "intentions", "utility", "steps"}),
    ),
}


class MessageError(PugError, ValueError):
    """A message value that breaks its schema (raised while building one); ``code`` is one of
    :data:`REJECTS`.  (A ``ValueError`` too, as a bad value is.)"""

    def __init__(self, reason: str, code: str = "type") -> None:
        super().__init__(reason)
        self.reason = reason
        self.code = code

    def __str__(self) -> str:  # the reason alone, as a ValueError says it
        return self.reason


class DecodeError(PugError):
    """A payload received on ``topic`` that is not a valid message; ``reason`` says why, ``code`` (one of
    :data:`REJECTS`) in one word."""

    def __init__(self, topic: str, reason: str, code: str = "type") -> None:
        super().__init__(f"{topic}: {reason}")
        self.topic = topic
        self.reason = reason
        self.code = code


@dataclass(frozen=True, slots=True)
class Reject:
    """Why a received message was dropped: ``code`` (one of :data:`REJECTS`) and a reason for people."""

    code: str
    reason: str


# --------------------------------------------------------------------------- checks

_BRIEF = 40  # characters of a string or bytes shown in an error


def brief(value: object) -> str:
    """``value`` for an error message, in at most about 60 characters: scalars by their repr (strings cut
    short), containers by their size only.  Never recursive, never raises, whatever ``value`` is."""
    cls = value.__class__
    if value is None or cls is bool or cls is float:
        return repr(value)
    if cls is int:
        bits = value.bit_length()  # type: ignore[attr-defined]  # an int
        return repr(value) if bits <= 64 else f"<an integer of {bits} bits>"
    if cls is str or cls is bytes:
        n = len(value)  # type: ignore[arg-type]  # a str or bytes
        head = repr(value[:_BRIEF])  # type: ignore[index]  # a str or bytes
        if len(head) > 60:  # escapes take up to 4 characters each
            head = head[:57] + "..."
        return head if n <= _BRIEF else f"{head}... ({n} {'characters' if cls is str else 'bytes'})"
    if isinstance(value, (list, tuple)):
        return f"<an array of {len(value)} items>"
    if isinstance(value, Mapping):
        try:
            return f"<a map of {len(value)} entries>"
        except Exception:  # a mapping whose len fails: its type is all there is to say
            return "<a map>"
    return f"<{cls.__name__[:_BRIEF]}>"


def _fail(where: str, expected: str, got: object, code: str = "type") -> MessageError:
    return MessageError(f"{where}: expected {expected}, got {type(got).__name__} {brief(got)}", code)


_NESTED = frozenset((dict, list, tuple))


def _check_depth(obj: object) -> None:
    """Containers nested at most :data:`MAX_DEPTH` deep, checked level by level (no recursion), so a
    hostile payload never reaches code that recurses (repr, equality, the checks below)."""
    level: list[Any] = [obj] if obj.__class__ in _NESTED else []
    depth = 0
    while level:
        depth += 1
        if depth > MAX_DEPTH:
            raise MessageError(f"payload: containers nested deeper than {MAX_DEPTH}", "limit")
        nested = _NESTED
        level = [
            v
            for c in level
            for v in (c.values() if c.__class__ is dict else c)
            if v.__class__ in nested
        ]


# Names seen valid before (the same few dozen recur in every message); bounded, so hostile input cannot
# grow it without limit.
_VALID_NAMES: set[str] = set()
_VALID_NAMES_MAX = 4096


def _name(value: object, where: str) -> str:
    if value.__class__ is str and value in _VALID_NAMES:
        return value
    if not isinstance(value, str):
        raise _fail(where, "a name (string)", value)
    if not 0 < len(value) <= MAX_NAME or not _NAME.fullmatch(value):
        raise _fail(where, f"a name of 1 to {MAX_NAME} characters without spaces or brackets", value)
    if len(_VALID_NAMES) < _VALID_NAMES_MAX:
        _VALID_NAMES.add(value)
    return value


def _text(value: object, where: str) -> str:
    if not isinstance(value, str):
        raise _fail(where, "a string", value)
    if len(value) > MAX_TEXT:
        raise MessageError(f"{where}: text of {len(value)} characters exceeds {MAX_TEXT}", "limit")
    bad = _CONTROL.search(value)
    if bad:
        raise MessageError(
            f"{where}: expected text without control characters (tabs and newlines are fine), got "
            f"{ord(bad.group()):#04x} at character {bad.start()}"
        )
    return value


def _float(value: object, where: str) -> float:
    if value.__class__ is float and math.isfinite(value):
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _fail(where, "a number", value)
    try:
        out = float(value)
    except OverflowError:
        raise _fail(where, "a finite number", value, "range") from None
    if not math.isfinite(out):
        raise _fail(where, "a finite number", value, "not-finite")
    return out


def _number(value: object, where: str) -> Number:
    """A finite number kept as int or float (counts stay integers)."""
    if isinstance(value, int) and not isinstance(value, bool):
        if not -(2**63) <= value < 2**63:
            raise _fail(where, "an integer within 64 bits", value, "range")
        return value
    return _float(value, where)


def _count(value: object, where: str) -> int:
    """An integer from 0 to 2**63-1; a float with no fraction counts too (JSON Schema's "integer")."""
    if value.__class__ is float and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise _fail(where, "an integer", value)
    if not 0 <= value < 2**63:
        raise _fail(where, "an integer from 0 to 2**63-1", value, "range")
    return value


def _value(value: object, where: str) -> AttrValue:
    if isinstance(value, str):
        return _name(value, where)
    return _float(value, where)


def _map(value: object, where: str, limit: int = MAX_ATTRIBUTES) -> Mapping[Any, Any]:
    if not isinstance(value, Mapping):
        raise _fail(where, "a map", value)
    if len(value) > limit:
        raise MessageError(f"{where}: {len(value)} entries exceed the limit of {limit}", "limit")
    return value


def _seq(value: object, where: str, limit: int) -> tuple[Any, ...]:
    if not isinstance(value, (list, tuple)):
        raise _fail(where, "an array", value)
    if len(value) > limit:
        raise MessageError(f"{where}: {len(value)} entries exceed the limit of {limit}", "limit")
    return tuple(value)


def _attrs(value: object, where: str | Callable[[], str]) -> Mapping[str, AttrValue]:
    """A map of names to numbers or names.  ``where`` may be a function, called only to report a fault
    (this is the hot path of every percept)."""
    if value.__class__ is dict and len(value) <= MAX_ATTRIBUTES:
        valid = _VALID_NAMES
        fast = True
        for k, v in value.items():
            if k not in valid or not (
                (v.__class__ is float and math.isfinite(v)) or (v.__class__ is str and v in valid)
            ):
                fast = False
                break
        if fast:
            return MappingProxyType(dict(value))
    w = where() if callable(where) else where
    m = _map(value, w)
    return MappingProxyType({_name(k, f"{w} key"): _value(v, f"{w}.{k}") for k, v in m.items()})


def _floats(value: object, where: str) -> Mapping[str, float]:
    m = _map(value, where)
    return MappingProxyType({_name(k, f"{where} key"): _float(v, f"{where}.{k}") for k, v in m.items()})


def _numbers(value: object, where: str) -> Mapping[str, Number]:
    m = _map(value, where)
    return MappingProxyType({_name(k, f"{where} key"): _number(v, f"{where}.{k}") for k, v in m.items()})


def _counts(value: object, where: str) -> Mapping[str, int]:
    m = _map(value, where)
    return MappingProxyType({_name(k, f"{where} key"): _count(v, f"{where}.{k}") for k, v in m.items()})


def _id(value: object, where: str) -> EntityId:
    if isinstance(value, str):
        return _name(value, where)
    if isinstance(value, (list, tuple)):
        if not 1 <= len(value) <= MAX_ID_PARTS:
            raise _fail(where, f"an id of 1 to {MAX_ID_PARTS} parts", value)
        return tuple(_name(p, f"{where}[{i}]") for i, p in enumerate(value))
    raise _fail(where, "an id (a name or an array of names)", value)


def _set(obj: object, name: str, value: object) -> None:
    object.__setattr__(obj, name, value)


def _envelope(msg: Any) -> None:
    _set(msg, "publisher", _name(msg.publisher, "publisher"))
    _set(msg, "seq", _count(msg.seq, "seq"))
    _set(msg, "stamp", _float(msg.stamp, "stamp"))
    if not 0 <= msg.stamp < MAX_STAMP:
        raise MessageError(
            f"stamp: expected seconds since the epoch (0 to {MAX_STAMP:.0f}), got {msg.stamp}", "range"
        )


# --------------------------------------------------------------------------- message types


@dataclass(frozen=True, slots=True)
class EntityMsg:
    """One entity: ``{type, id, attributes}``; maps 1:1 to :class:`pug_agent.memory.Entity`."""

    type: str
    id: EntityId
    attributes: Mapping[str, AttrValue] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _set(self, "type", _name(self.type, "entity type"))
        _set(self, "id", _id(self.id, "entity id"))
        _set(self, "attributes", _attrs(self.attributes, lambda: f"{self.type} {_shown(self.id)} attributes"))

    @staticmethod
    def from_entity(e: Entity) -> EntityMsg:
        return EntityMsg(e.type, e.id, dict(e.attrs))

    def entity(self) -> Entity:
        return Entity(self.type, self.id, dict(self.attributes), veracity=1.0)

    def wire(self) -> dict[str, Any]:
        return {"type": self.type, "id": _wire_id(self.id), "attributes": dict(self.attributes)}


def _shown(ident: object) -> str:
    return " ".join(ident) if isinstance(ident, tuple) else str(ident)


def _wire_id(ident: EntityId) -> str | list[str]:
    return ident if isinstance(ident, str) else list(ident)


_ENTITY_KEYS = FIELDS["entity"][0]


def _entities(value: object, where: str) -> tuple[EntityMsg, ...]:
    items = _seq(value, where, MAX_ENTITIES)
    out = []
    seen: set[tuple[str, EntityId]] = set()
    for i, item in enumerate(items):
        if isinstance(item, EntityMsg):
            e = item
        else:
            if not (item.__class__ is dict and item.keys() == _ENTITY_KEYS):
                m = _map(item, f"{where}[{i}]")
                _keys(m, f"{where}[{i}]", *FIELDS["entity"])
            e = EntityMsg(item["type"], item["id"], item["attributes"])
        if (e.type, e.id) in seen:
            raise MessageError(f"{where}: entity {e.type} {_shown(e.id)} is given twice", "duplicate")
        seen.add((e.type, e.id))
        out.append(e)
    return tuple(out)


@dataclass(frozen=True, slots=True)
class PerceptsMsg:
    """What the robot perceives now, egocentric (``pug/<robot>/percepts``).

    ``time``, from a simulator, is the simulated time of the sample (seconds since its reset; None
    from a real sensor): what an agent in lockstep with the simulator runs on."""

    seq: int
    stamp: float
    items: tuple[EntityMsg, ...]
    time: float | None = None
    publisher: str = field(kw_only=True)

    SCHEMA = "pug.percepts"
    KIND = "percepts"

    def __post_init__(self) -> None:
        _envelope(self)
        _set(self, "items", _entities(self.items, "entities"))
        if self.time is not None:
            _set(self, "time", _float(self.time, "time"))

    def entities(self) -> list[Entity]:
        """The percepts as memory entities (veracity 1)."""
        return [e.entity() for e in self.items]

    @staticmethod
    def of(
        seq: int, stamp: float, entities: list[Entity], *, publisher: str, time: float | None = None
    ) -> PerceptsMsg:
        items = tuple(EntityMsg.from_entity(e) for e in entities)
        return PerceptsMsg(seq, stamp, items, time, publisher=publisher)

    def fields(self) -> dict[str, Any]:
        out: dict[str, Any] = {"entities": [e.wire() for e in self.items]}
        if self.time is not None:
            out["time"] = self.time
        return out


@dataclass(frozen=True, slots=True)
class ControlMsg:
    """Control values for one robot entity (``pug/<robot>/control``).

    ``percept_seq`` is the ``seq`` of the percepts the controls were computed from (None if none);
    ``note`` says why when the controls are not the cycle's (e.g. ``"stale-percepts"``).
    """

    seq: int
    stamp: float
    robot: str
    controls: Mapping[str, float]
    percept_seq: int | None = None
    note: str = ""
    publisher: str = field(kw_only=True)

    SCHEMA = "pug.control"
    KIND = "control"

    def __post_init__(self) -> None:
        _envelope(self)
        _set(self, "robot", _name(self.robot, "robot"))
        _set(self, "controls", _floats(self.controls, "controls"))
        if self.percept_seq is not None:
            _set(self, "percept_seq", _count(self.percept_seq, "percept_seq"))
        _set(self, "note", _text(self.note, "note"))

    def fields(self) -> dict[str, Any]:
        out: dict[str, Any] = {"robot": self.robot, "controls": dict(self.controls)}
        if self.percept_seq is not None:
            out["percept_seq"] = self.percept_seq
        if self.note:
            out["note"] = self.note
        return out


@dataclass(frozen=True, slots=True)
class WorldMsg:
    """Ground truth in world coordinates (``pug/<robot>/world``); ``time`` is simulated seconds."""

    seq: int
    stamp: float
    time: float
    items: tuple[EntityMsg, ...]
    publisher: str = field(kw_only=True)

    SCHEMA = "pug.world"
    KIND = "world"

    def __post_init__(self) -> None:
        _envelope(self)
        _set(self, "time", _float(self.time, "time"))
        _set(self, "items", _entities(self.items, "entities"))

    def fields(self) -> dict[str, Any]:
        return {"time": self.time, "entities": [e.wire() for e in self.items]}


@dataclass(frozen=True, slots=True)
class EventMsg:
    """Something that happened (``pug/<robot>/events``): ``kind`` such as ``collision``, ``arrival``,
    ``control-timeout``; ``source`` the process that says so; ``data`` named values."""

    seq: int
    stamp: float
    kind: str
    source: str
    text: str = ""
    data: Mapping[str, AttrValue] = field(default_factory=dict)
    publisher: str = field(kw_only=True)

    SCHEMA = "pug.event"
    KIND = "events"

    def __post_init__(self) -> None:
        _envelope(self)
        _set(self, "kind", _name(self.kind, "kind"))
        _set(self, "source", _name(self.source, "source"))
        _set(self, "text", _text(self.text, "text"))
        _set(self, "data", _attrs(self.data, "data"))

    def fields(self) -> dict[str, Any]:
        return {"kind": self.kind, "source": self.source, "text": self.text, "data": dict(self.data)}


@dataclass(frozen=True, slots=True)
class TraceItem:
    """One thing the agent thinks: ``kind`` (belief, goal, intention, plan-step, ...), ``name``
    (predicate or skill), ``args`` (id parts or arguments) and named ``values``."""

    kind: str
    name: str
    args: tuple[str, ...] = ()
    values: Mapping[str, AttrValue] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _set(self, "kind", _name(self.kind, "item kind"))
        _set(self, "name", _name(self.name, "item name"))
        args = _seq(self.args, f"{self.name} args", MAX_ATTRIBUTES)
        _set(self, "args", tuple(_name(a, f"{self.name} args[{i}]") for i, a in enumerate(args)))
        _set(self, "values", _attrs(self.values, f"{self.name} values"))

    def wire(self) -> dict[str, Any]:
        return {"kind": self.kind, "name": self.name, "args": list(self.args), "values": dict(self.values)}


@dataclass(frozen=True, slots=True)
class TraceMsg:
    """The agent's beliefs, intentions or plans at one level (``pug/<robot>/trace/<level>``)."""

    seq: int
    stamp: float
    level: str
    cycle: int
    items: tuple[TraceItem, ...] = ()
    publisher: str = field(kw_only=True)

    SCHEMA = "pug.trace"
    KIND = "trace"

    def __post_init__(self) -> None:
        _envelope(self)
        _set(self, "level", _name(self.level, "level"))
        _set(self, "cycle", _count(self.cycle, "cycle"))
        items = _seq(self.items, "items", MAX_ITEMS)
        out = []
        for i, item in enumerate(items):
            if not isinstance(item, TraceItem):
                m = _map(item, f"items[{i}]")
                _keys(m, f"items[{i}]", *FIELDS["trace item"])
                item = TraceItem(m["kind"], m["name"], m.get("args", ()), m.get("values", {}))
            out.append(item)
        _set(self, "items", tuple(out))

    def fields(self) -> dict[str, Any]:
        return {"level": self.level, "cycle": self.cycle, "items": [i.wire() for i in self.items]}


@dataclass(frozen=True, slots=True)
class TopicCount:
    """Messages accepted and rejected on one topic, why the last one was rejected, the rejects by code
    (:data:`REJECTS`) and how many times a new publisher took over the topic (``restarts``)."""

    accepted: int = 0
    rejected: int = 0
    last_reject: str = ""
    reasons: Mapping[str, int] = field(default_factory=dict)
    restarts: int = 0

    def __post_init__(self) -> None:
        _set(self, "accepted", _count(self.accepted, "accepted"))
        _set(self, "rejected", _count(self.rejected, "rejected"))
        _set(self, "last_reject", _text(self.last_reject, "last_reject"))
        _set(self, "reasons", _counts(self.reasons, "reasons"))
        _set(self, "restarts", _count(self.restarts, "restarts"))

    def wire(self) -> dict[str, Any]:
        return {
            "accepted": self.accepted,
            "rejected": self.rejected,
            "last_reject": self.last_reject,
            "reasons": dict(self.reasons),
            "restarts": self.restarts,
        }


HEALTH_STATES = ("ok", "failing", "stalled", "stopped", "failed")


@dataclass(frozen=True, slots=True)
class LoopHealth:
    """How one supervised loop or handler is doing: ``state`` (one of :data:`HEALTH_STATES`), the
    unexpected exceptions it has survived, the last one's text and when (UNIX seconds, 0 for none)."""

    state: str = "ok"
    errors: int = 0
    last_error: str = ""
    last_error_stamp: float = 0.0

    def __post_init__(self) -> None:
        if self.state not in HEALTH_STATES:
            raise _fail("state", f"one of {', '.join(HEALTH_STATES)}", self.state)
        _set(self, "errors", _count(self.errors, "errors"))
        _set(self, "last_error", _text(self.last_error, "last_error"))
        _set(self, "last_error_stamp", _float(self.last_error_stamp, "last_error_stamp"))

    def wire(self) -> dict[str, Any]:
        return {
            "state": self.state,
            "errors": self.errors,
            "last_error": self.last_error,
            "last_error_stamp": self.last_error_stamp,
        }


@dataclass(frozen=True, slots=True)
class StatusMsg:
    """A process's health (reply of ``pug/<robot>/status/<process>``): per loop its named figures
    (``rate_hz``, ``runs``, ``overruns``, ...), per topic its counts, other named values, and per
    supervised loop or handler its :class:`LoopHealth`."""

    seq: int
    stamp: float
    process: str
    uptime: float
    loops: Mapping[str, Mapping[str, Number]] = field(default_factory=dict)
    counters: Mapping[str, TopicCount] = field(default_factory=dict)
    values: Mapping[str, AttrValue] = field(default_factory=dict)
    health: Mapping[str, LoopHealth] = field(default_factory=dict)
    publisher: str = field(kw_only=True)

    SCHEMA = "pug.status"
    KIND = "status"

    def __post_init__(self) -> None:
        _envelope(self)
        _set(self, "process", _name(self.process, "process"))
        _set(self, "uptime", _float(self.uptime, "uptime"))
        loops = _map(self.loops, "loops", MAX_ITEMS)
        _set(
            self,
            "loops",
            MappingProxyType({_name(k, "loops key"): _numbers(v, f"loops.{k}") for k, v in loops.items()}),
        )
        counters = _map(self.counters, "counters", MAX_ITEMS)
        out: dict[str, TopicCount] = {}
        for k, v in counters.items():
            if not isinstance(v, TopicCount):
                m = _map(v, f"counters.{k}")
                _keys(m, f"counters.{k}", *FIELDS["topic count"])
                v = TopicCount(
                    m["accepted"], m["rejected"], m.get("last_reject", ""), m.get("reasons", {}),
                    m.get("restarts", 0),
                )  # fmt: skip
            out[_topic_key(k, "counters key")] = v
        _set(self, "counters", MappingProxyType(out))
        _set(self, "values", _attrs(self.values, "values"))
        health = _map(self.health, "health", MAX_ITEMS)
        loops_health: dict[str, LoopHealth] = {}
        for k, v in health.items():
            if not isinstance(v, LoopHealth):
                m = _map(v, f"health.{k}")
                _keys(m, f"health.{k}", *FIELDS["loop health"])
                v = LoopHealth(
                    m["state"], m["errors"], m.get("last_error", ""), m.get("last_error_stamp", 0.0)
                )
            loops_health[_name(k, "health key")] = v
        _set(self, "health", MappingProxyType(loops_health))

    def fields(self) -> dict[str, Any]:
        return {
            "process": self.process,
            "uptime": self.uptime,
            "loops": {k: dict(v) for k, v in self.loops.items()},
            "counters": {k: v.wire() for k, v in self.counters.items()},
            "values": dict(self.values),
            "health": {k: v.wire() for k, v in self.health.items()},
        }


def _topic_key(value: object, where: str) -> str:
    if (
        not isinstance(value, str)
        or not 0 < len(value) <= 4 * MAX_NAME
        or any(c.isspace() for c in value)
        or _CONTROL.search(value)
    ):
        raise _fail(where, "a key expression", value)
    return value


# --------------------------------------------------------------------------- planning over Zenoh


def _item(value: object, where: str, kind: str) -> Mapping[str, Any]:
    """A map with exactly the fields of ``FIELDS[kind]``."""
    m = _map(value, where)
    _keys(m, where, *FIELDS[kind])
    return m


@dataclass(frozen=True, slots=True)
class PaidItem:
    """An achievement paid already: ``motive`` (its index in the knowledge) for instance ``(name id)``."""

    motive: int
    name: str
    id: EntityId

    def __post_init__(self) -> None:
        _set(self, "motive", _count(self.motive, "motive"))
        _set(self, "name", _name(self.name, "name"))
        _set(self, "id", _id(self.id, "id"))

    def wire(self) -> dict[str, Any]:
        return {"motive": self.motive, "name": self.name, "id": _wire_id(self.id)}


@dataclass(frozen=True, slots=True)
class GoalItem:
    """A goal instance ``(name id)``."""

    name: str
    id: EntityId

    def __post_init__(self) -> None:
        _set(self, "name", _name(self.name, "name"))
        _set(self, "id", _id(self.id, "id"))

    def wire(self) -> dict[str, Any]:
        return {"name": self.name, "id": _wire_id(self.id)}


@dataclass(frozen=True, slots=True)
class IntentionItem:
    """An intention: a skill and its arguments."""

    skill: str
    args: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        _set(self, "skill", _name(self.skill, "skill"))
        args = _seq(self.args, f"{self.skill} args", MAX_ATTRIBUTES)
        _set(self, "args", tuple(_name(a, f"{self.skill} args[{i}]") for i, a in enumerate(args)))

    def wire(self) -> dict[str, Any]:
        return {"skill": self.skill, "args": list(self.args)}


def _intentions(value: object, where: str) -> tuple[IntentionItem, ...]:
    out = []
    for i, item in enumerate(_seq(value, where, MAX_ATTRIBUTES)):
        if not isinstance(item, IntentionItem):
            m = _item(item, f"{where}[{i}]", "intention")
            item = IntentionItem(m["skill"], m["args"])
        out.append(item)
    return tuple(out)


@dataclass(frozen=True, slots=True)
class TrackItem:
    """What the intention of a PID skill (``skill`` with ``args``) carries after its last cycle: the
    integral of its mismatch, that mismatch and its rate; a composite skill's: its mismatch and
    the positions of the parts it has done (``done``)."""

    skill: str
    args: tuple[str, ...]
    integral: float
    mismatch: float
    rate: float
    done: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        _set(self, "skill", _name(self.skill, "skill"))
        args = _seq(self.args, f"{self.skill} args", MAX_ATTRIBUTES)
        _set(self, "args", tuple(_name(a, f"{self.skill} args[{i}]") for i, a in enumerate(args)))
        for name in ("integral", "mismatch", "rate"):
            _set(self, name, _float(getattr(self, name), f"{self.skill} {name}"))
        for name in ("integral", "mismatch"):  # a mismatch is never negative, nor its integral
            value = getattr(self, name)
            if value < 0:
                raise MessageError(f"{self.skill} {name}: expected 0 or more, got {value}", "range")
        done = _seq(self.done, f"{self.skill} done", MAX_ATTRIBUTES)
        _set(self, "done", tuple(_count(n, f"{self.skill} done[{i}]") for i, n in enumerate(done)))

    def wire(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "skill": self.skill,
            "args": list(self.args),
            "integral": self.integral,
            "mismatch": self.mismatch,
            "rate": self.rate,
        }
        if self.done:
            out["done"] = list(self.done)
        return out


@dataclass(frozen=True, slots=True)
class SegmentItem:
    """One motion plan of a task plan: the goal ``(name id)`` it pursues, its intentions, and what the
    task planner's simulation of it gave (``utility``, ``steps``)."""

    name: str
    id: EntityId
    intentions: tuple[IntentionItem, ...]
    utility: float = 0.0
    steps: int = 0

    def __post_init__(self) -> None:
        _set(self, "name", _name(self.name, "name"))
        _set(self, "id", _id(self.id, "id"))
        _set(self, "intentions", _intentions(self.intentions, "intentions"))
        _set(self, "utility", _float(self.utility, "utility"))
        _set(self, "steps", _count(self.steps, "steps"))

    def wire(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "id": _wire_id(self.id),
            "intentions": [i.wire() for i in self.intentions],
            "utility": self.utility,
            "steps": self.steps,
        }


def _items(value: object, where: str, cls: Any, kind: str, limit: int = MAX_ITEMS) -> tuple[Any, ...]:
    out = []
    for i, item in enumerate(_seq(value, where, limit)):
        if not isinstance(item, cls):
            m = _item(item, f"{where}[{i}]", kind)
            item = cls(**m)
        out.append(item)
    return tuple(out)


@dataclass(frozen=True, slots=True)
class PlanRequestMsg:
    """A query to a planner (``pug/<service>/plan/motion`` or ``.../task``): plan for ``robot`` from its
    percepts (``items``), with the achievements it has paid (``ledger``), for ``goals`` (None: every
    outstanding goal), with the knowledge whose SHA-256 is ``knowledge`` read at ``threshold``, within
    ``seconds`` of wall clock (0: no wall-clock budget, as in lockstep), going on from what the
    intentions of PID skills under way carry (``memory``)."""

    seq: int
    stamp: float
    robot: str
    knowledge: str
    threshold: float
    items: tuple[EntityMsg, ...]
    ledger: tuple[PaidItem, ...] = ()
    goals: tuple[GoalItem, ...] | None = None
    seconds: float = 0.0
    memory: tuple[TrackItem, ...] = ()
    publisher: str = field(kw_only=True)

    SCHEMA = "pug.plan-request"
    KIND = "plan-request"

    def __post_init__(self) -> None:
        _envelope(self)
        _set(self, "robot", _name(self.robot, "robot"))
        _set(self, "knowledge", _name(self.knowledge, "knowledge"))
        _set(self, "threshold", _float(self.threshold, "threshold"))
        _set(self, "items", _entities(self.items, "entities"))
        _set(self, "ledger", _items(self.ledger, "ledger", PaidItem, "paid"))
        if self.goals is not None:
            _set(self, "goals", _items(self.goals, "goals", GoalItem, "goal"))
        _set(self, "seconds", _float(self.seconds, "seconds"))
        if self.seconds < 0:
            raise MessageError(f"seconds: expected 0 or more, got {self.seconds}", "range")
        _set(self, "memory", _items(self.memory, "memory", TrackItem, "track"))

    def fields(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "robot": self.robot,
            "knowledge": self.knowledge,
            "threshold": self.threshold,
            "entities": [e.wire() for e in self.items],
            "ledger": [p.wire() for p in self.ledger],
            "seconds": self.seconds,
        }
        if self.goals is not None:
            out["goals"] = [g.wire() for g in self.goals]
        if self.memory:
            out["memory"] = [t.wire() for t in self.memory]
        return out


@dataclass(frozen=True, slots=True)
class PlanReplyMsg:
    """A planner's answer: for ``robot``, with the knowledge ``knowledge`` (the planner's own SHA-256),
    the ``intentions`` of a motion plan or the ``segments`` of a task plan, and the milliseconds it took
    (``ms``); or, when it did not plan, ``code`` (one of :data:`PLAN_REFUSALS`) and ``error`` (why)."""

    seq: int
    stamp: float
    robot: str
    knowledge: str
    ms: float
    intentions: tuple[IntentionItem, ...] = ()
    segments: tuple[SegmentItem, ...] = ()
    code: str | None = None
    error: str = ""
    publisher: str = field(kw_only=True)

    SCHEMA = "pug.plan-reply"
    KIND = "plan-reply"

    def __post_init__(self) -> None:
        _envelope(self)
        _set(self, "robot", _name(self.robot, "robot"))
        _set(self, "knowledge", _name(self.knowledge, "knowledge"))
        _set(self, "ms", _float(self.ms, "ms"))
        if self.ms < 0:
            raise MessageError(f"ms: expected 0 or more, got {self.ms}", "range")
        _set(self, "intentions", _intentions(self.intentions, "intentions"))
        _set(self, "segments", _items(self.segments, "segments", SegmentItem, "segment", MAX_ATTRIBUTES))
        if self.code is not None and (self.code.__class__ is not str or self.code not in PLAN_REFUSALS):
            raise _fail("code", f"one of {', '.join(PLAN_REFUSALS)}", self.code)
        _set(self, "error", _text(self.error, "error"))

    def fields(self) -> dict[str, Any]:
        out: dict[str, Any] = {"robot": self.robot, "knowledge": self.knowledge, "ms": self.ms}
        if self.intentions:
            out["intentions"] = [i.wire() for i in self.intentions]
        if self.segments:
            out["segments"] = [s.wire() for s in self.segments]
        if self.code is not None:
            out["code"] = self.code
        if self.error:
            out["error"] = self.error
        return out


Message = (
    PerceptsMsg | ControlMsg | WorldMsg | EventMsg | TraceMsg | StatusMsg | PlanRequestMsg | PlanReplyMsg
)

_TYPES: dict[str, Any] = {
    t.KIND: t
    for t in (PerceptsMsg, ControlMsg, WorldMsg, EventMsg, TraceMsg, StatusMsg, PlanRequestMsg, PlanReplyMsg)
}
_ATTR = {"entities": "items"}  # wire field -> dataclass field where they differ
SCHEMAS: dict[str, str] = {k: t.SCHEMA for k, t in _TYPES.items()}  # kind -> schema name


def _keys(m: Mapping[Any, Any], where: str, allowed: frozenset[str], required: frozenset[str]) -> None:
    for k in m:
        if k not in allowed:
            raise MessageError(f"{where}: unknown field {brief(k)}", "field")
    missing = sorted(required - set(m))
    if missing:
        raise MessageError(f"{where}: missing field {missing[0]!r}", "field")


# --------------------------------------------------------------------------- wire


def to_wire(msg: Message) -> dict[str, Any]:
    """The message as the map ``schemas/`` describe (plain dicts, lists, str, int, float)."""
    return {
        "schema": msg.SCHEMA,
        "version": VERSION,
        "publisher": msg.publisher,
        "seq": msg.seq,
        "stamp": msg.stamp,
        **msg.fields(),
    }


def encode(msg: Message) -> bytes:
    """The msgpack payload of a message; :class:`MessageError` if it would exceed :data:`MAX_PAYLOAD`."""
    payload: bytes = msgpack.packb(to_wire(msg), use_bin_type=True)
    if len(payload) > MAX_PAYLOAD:
        raise MessageError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}", "oversized")
    return payload


def from_wire(kind: str, obj: object) -> Message:
    """Validate a decoded map as a message of ``kind``; :class:`MessageError` if it is not one.

    ``obj`` is plain data (dicts, lists, str, int, float, as msgpack or JSON give); its nesting depth is
    checked first, without recursion."""
    cls = _TYPES.get(kind)
    if cls is None:
        raise MessageError(f"unknown topic kind {brief(kind)}", "schema")
    _check_depth(obj)
    m = _map(obj, "payload")
    schema = m.get("schema")
    if schema != cls.SCHEMA:
        raise MessageError(f"schema: expected {cls.SCHEMA!r}, got {brief(schema)}", "schema")
    version = m.get("version")
    if isinstance(version, bool) or version != VERSION:
        raise MessageError(f"version: expected {VERSION}, got {brief(version)}", "schema")
    allowed, required = FIELDS[kind]
    _keys(m, cls.SCHEMA, allowed | ENVELOPE, required | ENVELOPE)
    body = {_ATTR.get(k, k): v for k, v in m.items() if k not in ("schema", "version")}
    msg: Message = cls(**body)
    return msg


def _no_ext(code: int, data: bytes) -> object:
    raise MessageError(f"msgpack extension type {code} is not allowed", "not-msgpack")


# msgpack's own bounds, applied while it unpacks: nothing longer is ever allocated
_UNPACK: dict[str, Any] = {
    "raw": False,
    "strict_map_key": True,
    "ext_hook": _no_ext,
    "timestamp": 0,
    "max_str_len": MAX_STRING,
    "max_bin_len": MAX_STRING,
    "max_ext_len": MAX_STRING,
    "max_array_len": MAX_CONTAINER,
    "max_map_len": MAX_CONTAINER,
}


def _exc_text(exc: BaseException) -> str:
    """``Type: message`` of an exception, bounded; never raises (a message may fail to render)."""
    try:
        text = str(exc)
    except Exception:  # an exception whose message cannot be rendered: its type says enough
        text = ""
    text = text[:200]
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _unpack(payload: bytes) -> Any:
    try:
        return msgpack.unpackb(payload, **_UNPACK)
    except MessageError:
        raise
    except msgpack.StackError:
        raise MessageError("not msgpack: nested deeper than msgpack's limit of 1024", "limit") from None
    except Exception as exc:  # hostile bytes may fail inside msgpack in many ways; each is a reject
        text = _exc_text(exc)
        if isinstance(exc, ValueError) and " exceeds max_" in text:
            raise MessageError(f"too large: {text}", "limit") from None
        raise MessageError(f"not msgpack: {text}", "not-msgpack") from None


def decode(kind: str, payload: bytes, topic: str | None = None) -> Message:
    """Decode and validate a payload received for ``kind``; :class:`DecodeError` if it is not valid.

    Whatever the payload, nothing but :class:`DecodeError` escapes: a failure of any other type while
    decoding or validating (a bug) is a ``DecodeError`` with code ``internal``.  ``topic`` (the key
    expression) names the topic in the error; it defaults to ``kind``.
    """
    where = topic or kind
    try:
        if len(payload) > MAX_PAYLOAD:
            size = len(payload)
            raise MessageError(f"oversized: payload of {size} bytes exceeds {MAX_PAYLOAD}", "oversized")
        return from_wire(kind, _unpack(payload))
    except MessageError as exc:
        raise DecodeError(where, exc.reason[:MAX_TEXT], exc.code) from None
    except Exception as exc:  # every failure is a reject, never a crash of the receiver
        raise DecodeError(where, f"internal: {_exc_text(exc)}", "internal") from None
