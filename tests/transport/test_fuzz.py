"""The boundary under hostile payloads: nothing escapes, every payload is counted, sizes are bounded first.

The suite runs a bounded number of fuzzed payloads per message type; ``bench/fuzz.py`` runs the full
count (100,000 per type) and prints the table.
"""

from __future__ import annotations

import logging
import math
from itertools import islice

import msgpack
import pytest

from pug_agent.transport import fuzz
from pug_agent.transport.codec import (
    KINDS,
    MAX_DEPTH,
    MAX_PAYLOAD,
    MAX_TEXT,
    REJECTS,
    DecodeError,
    StatusMsg,
    brief,
    decode,
    encode,
    to_wire,
)
from pug_agent.transport.counters import MAX_REASON, MAX_TOPICS, OTHER_TOPICS, Counters

from .test_codec import MALFORMED, PUB, SAMPLES

# the report's payload: arrays nested 1,020 deep, 1,021 bytes; it raised RecursionError in the codec
DEEP_1020 = b"\x91" * 1020 + b"\x90"
N_SUITE = 1500  # payloads per message type here (a few seconds in all); bench/fuzz.py runs 100,000


@pytest.mark.parametrize("kind", KINDS)
def test_fuzzed_payloads_never_escape_and_are_all_counted(kind: str) -> None:
    r = fuzz.run(kind, N_SUITE, seed=7)
    assert r.escaped == 0, r.first_escape
    assert "internal" not in r.rejected  # an unexpected exception inside the codec (counted, but a bug)
    assert r.unfaithful == 0
    assert r.payloads == N_SUITE and r.counted == N_SUITE
    assert r.accepted + sum(r.rejected.values()) == N_SUITE
    assert set(r.families) == set(fuzz.FAMILIES)
    assert set(r.rejected) <= set(REJECTS)
    # the generator reaches every stage of the boundary, not only msgpack's
    assert {"oversized", "not-msgpack", "limit", "schema", "field", "type", "not-finite", "range"} <= set(
        r.rejected
    ), r.rejected
    if kind in ("percepts", "world"):
        assert "duplicate" in r.rejected
    if kind in fuzz.ORDERED:
        assert "stale" in r.rejected  # mutations that stayed valid, with the seq already seen


def test_the_fuzzer_is_seeded() -> None:
    first = list(islice(fuzz.payloads("control", 3), 200))
    again = list(islice(fuzz.payloads("control", 3), 200))
    other = list(islice(fuzz.payloads("control", 4), 200))
    assert first == again and first != other


@pytest.mark.parametrize("kind", KINDS)
def test_the_reported_deep_payload_is_a_counted_limit_reject(kind: str) -> None:
    assert len(DEEP_1020) == 1021
    with pytest.raises(DecodeError) as info:
        decode(kind, DEEP_1020, f"pug/R1/{kind}")
    assert info.value.code == "limit" and f"deeper than {MAX_DEPTH}" in info.value.reason
    c = Counters()
    assert c.decode(kind, f"pug/R1/{kind}", DEEP_1020) is None
    assert c.get(f"pug/R1/{kind}").reasons == {"limit": 1}


def _nest(depth: int, leaf: object = None) -> object:
    value = leaf
    for _ in range(depth):
        value = [value]
    return value


def test_depth_is_checked_before_any_field() -> None:
    wire = to_wire(SAMPLES["control"])
    # a deep value where the codec used to render it (the schema, an unknown field's value)
    for key in ("schema", "note", "surplus"):
        obj = dict(wire, **{key: _nest(900)})
        with pytest.raises(DecodeError) as info:
            decode("control", msgpack.packb(obj))
        assert info.value.code == "limit", (key, info.value.reason)
    # the limit is exact: the messages nest 4 deep; 8 levels of containers pass the depth check
    assert isinstance(decode("status", encode(SAMPLES["status"])), StatusMsg)
    seven_below = dict(wire, note=_nest(MAX_DEPTH - 1))  # the payload map plus 7 arrays: 8 levels
    with pytest.raises(DecodeError) as info:
        decode("control", msgpack.packb(seven_below))
    assert info.value.code == "type"  # past the depth check, refused by the field's own rule
    eight_below = dict(wire, note=_nest(MAX_DEPTH))
    with pytest.raises(DecodeError) as info:
        decode("control", msgpack.packb(eight_below))
    assert info.value.code == "limit"


@pytest.mark.parametrize(
    ("payload", "code"),
    [
        (msgpack.packb("x" * 4097), "limit"),  # a string over 4,096 bytes
        (msgpack.packb(list(range(1025))), "limit"),  # an array over 1,024 entries
        (msgpack.packb({f"k{i}": 0 for i in range(1025)}), "limit"),
        (b"\xdd\xff\xff\xff\xff", "limit"),  # a header that claims 4 Gi entries
        (b"\xdb\xff\xff\xff\xff", "not-msgpack"),  # a string of 4 GiB: msgpack sees it is not there
        (b"\x91" * 1100 + b"\xc0", "limit"),  # deeper than msgpack's own limit
        (b"\xa2\xff\xfe", "not-msgpack"),  # bad UTF-8
        (DEEP_1020[:-1], "not-msgpack"),  # truncated
    ],
)
def test_msgpack_bounds_apply_while_unpacking(payload: bytes, code: str) -> None:
    with pytest.raises(DecodeError) as info:
        decode("percepts", payload)
    assert info.value.code == code, info.value.reason
    assert len(info.value.reason) <= MAX_TEXT


EXPECTED_CODES = {
    "truncated": "not-msgpack",
    "trailing bytes": "not-msgpack",
    "empty": "not-msgpack",
    "bad type byte": "not-msgpack",
    "not a map": "type",
    "integer map key": "not-msgpack",
    "unknown schema": "schema",
    "schema of another kind": "schema",
    "unknown version": "schema",
    "missing seq": "field",
    "unknown field": "field",
    "negative seq": "range",
    "string stamp": "type",
    "bool seq": "type",
    "string control": "type",
    "bool control": "type",
    "NaN control": "not-finite",
    "inf control": "not-finite",
    "NaN stamp": "not-finite",
    "NaN attribute": "not-finite",
    "inf in world": "not-finite",
    "NaN in event data": "not-finite",
    "NaN in trace": "not-finite",
    "NaN in status": "not-finite",
    "NaN simulated time": "not-finite",
    "simulated time a name": "type",
    "entities not a list": "type",
    "entity without id": "field",
    "entity id a number": "type",
    "name with a space": "type",
    "duplicate entity": "duplicate",
    "too many entities": "limit",
    "oversized": "oversized",
    "ext type": "not-msgpack",
    "null robot": "type",
    "negative counter": "range",
}


@pytest.mark.parametrize(("case", "kind", "payload", "reason"), MALFORMED, ids=[m[0] for m in MALFORMED])
def test_each_reject_has_its_code(case: str, kind: str, payload: bytes, reason: str) -> None:
    with pytest.raises(DecodeError) as info:
        decode(kind, payload)
    assert info.value.code == EXPECTED_CODES[case], info.value.reason


def test_stamps_and_counts_have_ranges() -> None:
    wire = to_wire(SAMPLES["control"])
    for stamp, code in ((2.0**32, "range"), (-1.0, "range"), (1e300, "range"), (4294967295.5, None)):
        try:
            decode("control", msgpack.packb(dict(wire, stamp=stamp)))
            got = None
        except DecodeError as exc:
            got = exc.code
        assert got == code, stamp
    # an integer field takes a float without a fraction (JSON Schema's integer), nothing else
    msg = decode("control", msgpack.packb(dict(wire, seq=3.0)))
    assert msg.seq == 3 and isinstance(msg.seq, int)
    for seq in (3.5, math.inf, 2.0**63):
        with pytest.raises(DecodeError):
            decode("control", msgpack.packb(dict(wire, seq=seq)))


class _Unprintable:
    def __repr__(self) -> str:
        raise RuntimeError("no repr")


def test_brief_is_bounded_and_never_recursive() -> None:
    deep: list[object] = []
    for _ in range(100_000):  # far deeper than Python's recursion limit
        deep = [deep]
    shown = [
        brief("x" * 100_000),
        brief(b"\x00" * 100_000),
        brief(1 << 100_000),  # repr() of it raises (over 4,300 digits)
        brief(deep),
        brief({i: [i] for i in range(10_000)}),
        brief(_Unprintable()),
        brief(math.nan),
        brief(-(2**63)),
    ]
    assert all(len(s) <= 80 for s in shown), shown
    assert shown[2] == "<an integer of 100001 bits>"
    assert shown[3] == "<an array of 1 items>" and shown[5] == "<_Unprintable>"
    assert shown[0].startswith("'xxx") and shown[0].endswith("(100000 characters)")


def test_error_text_never_shows_a_long_value() -> None:
    wire = to_wire(SAMPLES["control"])
    for obj in (dict(wire, robot="y" * 4000), dict(wire, **{"z" * 4000: 1}), dict(wire, schema="s" * 4000)):
        with pytest.raises(DecodeError) as info:
            decode("control", msgpack.packb(obj))
        assert len(info.value.reason) < 200, info.value.reason


def test_a_failing_check_is_a_counted_reject(caplog: pytest.LogCaptureFixture) -> None:
    def broken(msg: object) -> str | None:
        raise KeyError("a bug in the receiver's rule")

    c = Counters()
    payload = encode(SAMPLES["control"])
    with caplog.at_level(logging.ERROR, logger="pug.transport"):
        assert c.decode("control", "pug/R1/control", payload, check=broken) is None
    count = c.get("pug/R1/control")
    assert (count.accepted, count.rejected, count.reasons) == (0, 1, {"internal": 1})
    assert "KeyError" in count.last_reject
    assert any("checking a message" in r.getMessage() for r in caplog.records)  # with its traceback
    assert c.decode("control", "pug/R1/control", payload, check=lambda m: "not ours") is None
    assert c.get("pug/R1/control").reasons == {"internal": 1, "refused": 1}


def test_counters_stay_bounded_whatever_the_keys() -> None:
    c = Counters(logger=logging.getLogger("pug.test.quiet"))
    for i in range(MAX_TOPICS + 50):
        c.reject(f"pug/R1/trace/x{i}", "r" * 5000, "type")
    c.reject("pug/R1/" + "k" * 5000, "too long a key", "refused")
    for code in REJECTS:  # every code on every topic: the largest a status message can get
        for t in list(c.snapshot()):
            c.reject(t, "r" * 5000, code)
    snap = c.snapshot()
    assert len(snap) == MAX_TOPICS + 1
    other = snap[OTHER_TOPICS]
    assert other.rejected == 51 + len(REJECTS)
    assert other.reasons["type"] == 51 and other.reasons["refused"] == 2
    assert all(len(t.last_reject) <= MAX_REASON for t in snap.values())
    c.reject("pug/R1/trace/x0", "why", "no-such-code")
    assert c.get("pug/R1/trace/x0").reasons["internal"] == 2  # an unknown code is counted as internal
    # whatever came, the status message that carries the counts can be built and sent (with room left)
    status = StatusMsg(0, 1.0, "log", 1.0, counters=c.snapshot(), publisher=PUB)
    assert decode("status", encode(status)) == status
    assert len(encode(status)) < MAX_PAYLOAD // 2


def test_control_characters_never_reach_a_terminal() -> None:
    wire = to_wire(SAMPLES["events"])
    for obj in (
        dict(wire, kind="arrival\x1b[2J"),  # a name: no control character at all
        dict(wire, source="sim\x00"),
        dict(wire, data={"obj\x9bect": 1.0}),  # C1 too
        dict(wire, text="R1 \x1b]0;owned\x07 reaches O3"),  # text: tabs and newlines only
        dict(wire, text="line\rover"),
    ):
        with pytest.raises(DecodeError) as info:
            decode("events", msgpack.packb(obj))
        assert info.value.code == "type", info.value.reason
    ok = decode("events", msgpack.packb(dict(wire, text="two\tcolumns\nand a line")))
    assert ok.text == "two\tcolumns\nand a line"  # type: ignore[union-attr]
    status = to_wire(SAMPLES["status"])
    status["counters"] = {"pug/R1/\x1bcontrol": {"accepted": 1, "rejected": 0}}
    with pytest.raises(DecodeError, match="key expression"):
        decode("status", msgpack.packb(status))
