"""Codec: round trips, and every kind of malformed payload is one DecodeError with a reason."""

from __future__ import annotations

import contextlib
import math

import msgpack
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pug_agent.memory import Entity
from pug_agent.transport.codec import (
    MAX_ENTITIES,
    MAX_PAYLOAD,
    ControlMsg,
    DecodeError,
    EntityMsg,
    EventMsg,
    GoalItem,
    IntentionItem,
    Message,
    MessageError,
    PaidItem,
    PerceptsMsg,
    PlanReplyMsg,
    PlanRequestMsg,
    SegmentItem,
    StatusMsg,
    TopicCount,
    TraceItem,
    TraceMsg,
    TrackItem,
    WorldMsg,
    decode,
    encode,
    to_wire,
)

PUB = "test-0123456789abcdef"  # the publisher id of the samples' envelopes


def table1() -> PerceptsMsg:
    return PerceptsMsg.of(
        7,
        1700000000.25,
        [
            Entity("robot", "R1", {"radius": 0.15, "move-rate": 0.0, "turn-rate": 0.0}),
            Entity("object", "O1", {"type": "obstacle", "distance": 2.0, "angle": 0.0, "radius": 0.4}),
            Entity("object", "O3", {"type": "target", "distance": 6.0, "angle": 0.0, "radius": 0.4}),
        ],
        publisher=PUB,
    )


SAMPLES: dict[str, Message] = {
    "percepts": table1(),
    "control": ControlMsg(
        3, 12.5, "R1", {"move-rate": 0.3, "turn-rate": -1.5}, percept_seq=7, publisher=PUB
    ),
    "world": WorldMsg(
        1,
        2.0,
        0.04,
        (EntityMsg("robot", "R1", {"x": 0.0, "y": 0.0, "heading": 0.0, "radius": 0.15}),),
        publisher=PUB,
    ),
    "events": EventMsg(
        0, 3.0, "collision", "sim", "R1 touches O1", {"object": "O1", "time": 1.5}, publisher=PUB
    ),
    "trace": TraceMsg(
        4,
        5.0,
        "beliefs",
        12,
        (TraceItem("belief", "robot-at", ("R1", "O3"), {"veracity": 0.45}),),
        publisher=PUB,
    ),
    "status": StatusMsg(
        2,
        6.0,
        "sim",
        3.5,
        {"main": {"rate_hz": 50.0, "runs": 175, "overruns": 0}},
        {"pug/R1/control": TopicCount(60, 2, "controls.move-rate: expected a finite number")},
        {"world": "figure1"},
        publisher=PUB,
    ),
    "plan-request": PlanRequestMsg(
        5,
        7.0,
        "R1",
        "9f" * 32,
        0.5,
        table1().items,
        (PaidItem(0, "robot-at", ("R1", "O3")),),
        (GoalItem("robot-at", ("R1", "O4")),),
        2.0,
        (
            TrackItem("warm-up", ("H1",), 1.5, 0.25, -0.125),
            TrackItem("deliver", ("R1", "P"), 0.0, 1.0, 0.0, (0, 1)),
        ),
        publisher=PUB,
    ),
    "plan-reply": PlanReplyMsg(
        5,
        7.5,
        "R1",
        "9f" * 32,
        120.5,
        (IntentionItem("move-to", ("R1", "O3")),),
        (SegmentItem("robot-at", ("R1", "O3"), (IntentionItem("move-to", ("R1", "O3")),), 10.0, 80),),
        "knowledge",
        "the knowledge differs",
        publisher=PUB,
    ),
}


@pytest.mark.parametrize("kind", sorted(SAMPLES))
def test_round_trip(kind: str) -> None:
    msg = SAMPLES[kind]
    assert decode(kind, encode(msg)) == msg


def test_percepts_map_to_entities() -> None:
    back = decode("percepts", encode(table1()))
    assert isinstance(back, PerceptsMsg)
    ents = back.entities()
    assert ents[0] == Entity("robot", "R1", {"radius": 0.15, "move-rate": 0.0, "turn-rate": 0.0})
    assert all(e.veracity == 1.0 for e in ents)
    assert ents[1].attrs["type"] == "obstacle"


def test_percepts_carry_the_simulated_time_when_a_simulator_sends_them() -> None:
    assert "time" not in to_wire(table1())  # a real sensor's percepts have none
    msg = PerceptsMsg.of(3, 1700000000.25, table1().entities(), publisher=PUB, time=1.25)
    back = decode("percepts", encode(msg))
    assert isinstance(back, PerceptsMsg) and back.time == 1.25 and back == msg


def test_integers_are_numbers() -> None:
    wire = to_wire(SAMPLES["control"])
    wire["controls"] = {"move-rate": 1, "turn-rate": 0}
    msg = decode("control", msgpack.packb(wire))
    assert isinstance(msg, ControlMsg)
    assert msg.controls["move-rate"] == 1.0 and isinstance(msg.controls["move-rate"], float)


def test_messages_are_frozen() -> None:
    msg = SAMPLES["control"]
    assert isinstance(msg, ControlMsg)
    with pytest.raises(AttributeError):
        msg.seq = 4  # type: ignore[misc]
    with pytest.raises(TypeError):
        msg.controls["move-rate"] = 9.0  # type: ignore[index]


def test_building_a_bad_message_fails() -> None:
    with pytest.raises(MessageError, match="finite"):
        ControlMsg(0, 1.0, "R1", {"move-rate": math.nan}, publisher=PUB)
    with pytest.raises(MessageError, match="finite"):
        EntityMsg("object", "O1", {"distance": math.inf})


def _packed(kind: str, **changes: object) -> bytes:
    wire = to_wire(SAMPLES[kind])
    for path, value in changes.items():
        *head, last = path.split("__")
        target = wire
        for h in head:
            target = target[int(h)] if isinstance(target, list) else target[h]
        if value is _DELETE:
            del target[last]
        else:
            target[last] = value
    return bytes(msgpack.packb(wire))


_DELETE = object()


def _entity(i: int) -> dict[str, object]:
    return {"type": "object", "id": f"O{i}", "attributes": {"distance": 1.0}}


MALFORMED: list[tuple[str, str, bytes, str]] = [
    ("truncated", "percepts", encode(table1())[:-5], "not msgpack"),
    ("trailing bytes", "percepts", encode(table1()) + b"\x00", "not msgpack"),
    ("empty", "percepts", b"", "not msgpack"),
    ("bad type byte", "control", b"\xc1", "not msgpack"),
    ("not a map", "control", msgpack.packb([1, 2, 3]), "expected a map"),
    ("integer map key", "control", msgpack.packb({1: 2}), "not msgpack"),
    ("unknown schema", "control", _packed("control", schema="pug.steering"), "schema"),
    ("schema of another kind", "percepts", encode(SAMPLES["control"]), "schema"),
    ("unknown version", "control", _packed("control", version=2), "version"),
    ("missing seq", "control", _packed("control", seq=_DELETE), "missing field 'seq'"),
    ("unknown field", "control", _packed("control", speed=3.0), "unknown field 'speed'"),
    ("negative seq", "control", _packed("control", seq=-1), "seq"),
    ("string stamp", "control", _packed("control", stamp="now"), "stamp"),
    ("bool seq", "control", _packed("control", seq=True), "seq"),
    ("string control", "control", _packed("control", controls={"move-rate": "fast"}), "move-rate"),
    ("bool control", "control", _packed("control", controls={"move-rate": True}), "move-rate"),
    ("NaN control", "control", _packed("control", controls={"move-rate": math.nan}), "finite"),
    ("inf control", "control", _packed("control", controls={"turn-rate": -math.inf}), "finite"),
    ("NaN stamp", "control", _packed("control", stamp=math.nan), "finite"),
    ("NaN attribute", "percepts", _packed("percepts", entities__1__attributes__distance=math.nan), "finite"),
    ("inf in world", "world", _packed("world", time=math.inf), "finite"),
    ("NaN simulated time", "percepts", _packed("percepts", time=math.nan), "finite"),
    ("simulated time a name", "percepts", _packed("percepts", time="now"), "time"),
    ("NaN in event data", "events", _packed("events", data={"time": math.nan}), "finite"),
    ("NaN in trace", "trace", _packed("trace", items__0__values__veracity=math.nan), "finite"),
    ("NaN in status", "status", _packed("status", loops={"main": {"rate_hz": math.nan}}), "finite"),
    ("entities not a list", "percepts", _packed("percepts", entities={"a": 1}), "array"),
    ("entity without id", "percepts", _packed("percepts", entities__0__id=_DELETE), "missing field 'id'"),
    ("entity id a number", "percepts", _packed("percepts", entities__0__id=3), "id"),
    ("name with a space", "percepts", _packed("percepts", entities__0__type="my robot"), "name"),
    ("duplicate entity", "percepts", _packed("percepts", entities=[_entity(1), _entity(1)]), "twice"),
    (
        "too many entities",
        "percepts",
        _packed("percepts", entities=[_entity(i) for i in range(MAX_ENTITIES + 1)]),
        "limit",
    ),
    ("oversized", "percepts", b"\x00" * (MAX_PAYLOAD + 1), "oversized"),
    ("ext type", "control", msgpack.packb(msgpack.ExtType(5, b"xx")), "extension"),
    ("null robot", "control", _packed("control", robot=None), "robot"),
    (
        "negative counter",
        "status",
        _packed("status", counters={"pug/R1/control": {"accepted": -1, "rejected": 0}}),
        "accepted",
    ),
]


@pytest.mark.parametrize(("case", "kind", "payload", "reason"), MALFORMED, ids=[m[0] for m in MALFORMED])
def test_malformed_is_one_decode_error(case: str, kind: str, payload: bytes, reason: str) -> None:
    with pytest.raises(DecodeError) as info:
        decode(kind, payload, topic=f"pug/R1/{kind}")
    assert info.value.topic == f"pug/R1/{kind}"
    assert reason in info.value.reason


def test_unknown_kind() -> None:
    with pytest.raises(DecodeError, match="unknown topic kind"):
        decode("steering", encode(SAMPLES["control"]))


def test_encode_refuses_oversized() -> None:
    items = tuple(TraceItem("belief", "x" * 60, ("A" * 60,)) for _ in range(1000))
    big = TraceMsg(0, 1.0, "beliefs", 0, items, publisher=PUB)
    with pytest.raises(MessageError, match="exceeds"):
        encode(big)


_names = st.from_regex(r"[A-Za-z][A-Za-z0-9\-]{0,10}", fullmatch=True)
_values = st.one_of(st.floats(allow_nan=False, allow_infinity=False), _names)


@given(
    st.lists(
        st.tuples(_names, _names, st.dictionaries(_names, _values, max_size=6)),
        max_size=12,
        unique_by=lambda t: (t[0], t[1]),
    ),
    st.integers(0, 2**63 - 1),
    st.floats(0, 4e9),
)
def test_percepts_round_trip_property(
    ents: list[tuple[str, str, dict[str, object]]], seq: int, stamp: float
) -> None:
    msg = PerceptsMsg(seq, stamp, tuple(EntityMsg(t, i, a) for t, i, a in ents), publisher=PUB)  # type: ignore[arg-type]
    assert decode("percepts", encode(msg)) == msg


@given(st.binary(max_size=200))
def test_random_bytes_never_crash(data: bytes) -> None:
    for kind in ("percepts", "control", "status"):
        with contextlib.suppress(DecodeError):
            decode(kind, data)
