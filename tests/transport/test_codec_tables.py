"""The codec's field tables and limits say what schemas/ says: the schemas are the one source of the
wire's shape, and a change to one side that the other does not follow fails here.

Every object of every schema that lists its properties is matched to a table of the codec
(:data:`codec.FIELDS`), and every bound a schema states (lengths, sizes, ranges, constants, enums) to a
constant of the codec; a bound or an object this test does not know fails too, so none is left
unchecked."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from pug_agent.transport import codec

SCHEMAS = Path(__file__).resolve().parents[2] / "schemas"
FILES = {"percepts": "percepts", "control": "control", "world": "world", "events": "event",
         "trace": "trace", "status": "status", "plan-request": "plan-request",
         "plan-reply": "plan-reply"}  # fmt: skip

# object (file, JSON pointer) -> the codec's table of its fields
OBJECTS = {
    **{(f, ""): kind for kind, f in FILES.items()},
    ("percepts", "/$defs/entity"): "entity",
    ("world", "/$defs/entity"): "entity",
    ("trace", "/properties/items/items"): "trace item",
    ("status", "/properties/counters/additionalProperties"): "topic count",
    ("status", "/properties/health/additionalProperties"): "loop health",
    ("plan-request", "/$defs/entity"): "entity",
    ("plan-request", "/$defs/paid"): "paid",
    ("plan-request", "/$defs/goal"): "goal",
    ("plan-request", "/$defs/track"): "track",
    ("plan-reply", "/$defs/intention"): "intention",
    ("plan-reply", "/$defs/segment"): "segment",
}

COUNT_MAX = 2**63 - 1
# (file, JSON pointer, keyword) -> the codec's value of that bound
BOUNDS: dict[tuple[str, str, str], Any] = {}
for f in FILES.values():
    BOUNDS[(f, "/properties/version", "const")] = codec.VERSION
    BOUNDS[(f, "/properties/stamp", "exclusiveMaximum")] = codec.MAX_STAMP
    BOUNDS[(f, "/$defs/name", "maxLength")] = codec.MAX_NAME
    BOUNDS[(f, "/$defs/count", "maximum")] = COUNT_MAX
for kind, f in FILES.items():
    BOUNDS[(f, "/properties/schema", "const")] = codec.SCHEMAS[kind]
for f in ("percepts", "world", "plan-request"):
    BOUNDS[(f, "/properties/entities", "maxItems")] = codec.MAX_ENTITIES
    BOUNDS[(f, "/$defs/entity/properties/id/oneOf/1", "maxItems")] = codec.MAX_ID_PARTS
    BOUNDS[(f, "/$defs/entity/properties/id/oneOf/1", "minItems")] = 1
    BOUNDS[(f, "/$defs/entity/properties/attributes", "maxProperties")] = codec.MAX_ATTRIBUTES
COUNT = "/properties/counters/additionalProperties/properties"
HEALTH = "/properties/health/additionalProperties/properties"
BOUNDS.update({
    ("control", "/properties/controls", "maxProperties"): codec.MAX_ATTRIBUTES,
    ("control", "/properties/note", "maxLength"): codec.MAX_TEXT,
    ("event", "/properties/text", "maxLength"): codec.MAX_TEXT,
    ("event", "/properties/data", "maxProperties"): codec.MAX_ATTRIBUTES,
    ("trace", "/properties/items", "maxItems"): codec.MAX_ITEMS,
    ("trace", "/properties/items/items/properties/args", "maxItems"): codec.MAX_ATTRIBUTES,
    ("trace", "/properties/items/items/properties/values", "maxProperties"): codec.MAX_ATTRIBUTES,
    ("status", "/properties/loops", "maxProperties"): codec.MAX_ITEMS,
    ("status", "/properties/loops/additionalProperties", "maxProperties"): codec.MAX_ATTRIBUTES,
    ("status", "/properties/counters", "maxProperties"): codec.MAX_ITEMS,
    ("status", "/properties/counters/propertyNames", "maxLength"): 4 * codec.MAX_NAME,
    ("status", f"{COUNT}/last_reject", "maxLength"): codec.MAX_TEXT,
    ("status", f"{COUNT}/reasons", "maxProperties"): codec.MAX_ATTRIBUTES,
    ("status", "/properties/values", "maxProperties"): codec.MAX_ATTRIBUTES,
    ("status", "/properties/health", "maxProperties"): codec.MAX_ITEMS,
    ("status", f"{HEALTH}/state", "enum"): list(codec.HEALTH_STATES),
    ("status", f"{HEALTH}/last_error", "maxLength"): codec.MAX_TEXT,
    ("plan-request", "/properties/ledger", "maxItems"): codec.MAX_ITEMS,
    ("plan-request", "/properties/goals/oneOf/0", "maxItems"): codec.MAX_ITEMS,
    ("plan-request", "/$defs/paid/properties/id/oneOf/1", "maxItems"): codec.MAX_ID_PARTS,
    ("plan-request", "/$defs/paid/properties/id/oneOf/1", "minItems"): 1,
    ("plan-request", "/$defs/goal/properties/id/oneOf/1", "maxItems"): codec.MAX_ID_PARTS,
    ("plan-request", "/$defs/goal/properties/id/oneOf/1", "minItems"): 1,
    ("plan-request", "/properties/memory", "maxItems"): codec.MAX_ITEMS,
    ("plan-request", "/$defs/track/properties/args", "maxItems"): codec.MAX_ATTRIBUTES,
    ("plan-request", "/$defs/track/properties/done", "maxItems"): codec.MAX_ATTRIBUTES,
    ("plan-reply", "/properties/code/oneOf/0", "enum"): list(codec.PLAN_REFUSALS),
    ("plan-reply", "/properties/error", "maxLength"): codec.MAX_TEXT,
    ("plan-reply", "/properties/intentions", "maxItems"): codec.MAX_ATTRIBUTES,
    ("plan-reply", "/properties/segments", "maxItems"): codec.MAX_ATTRIBUTES,
    ("plan-reply", "/$defs/intention/properties/args", "maxItems"): codec.MAX_ATTRIBUTES,
    ("plan-reply", "/$defs/segment/properties/intentions", "maxItems"): codec.MAX_ATTRIBUTES,
    ("plan-reply", "/$defs/segment/properties/id/oneOf/1", "maxItems"): codec.MAX_ID_PARTS,
    ("plan-reply", "/$defs/segment/properties/id/oneOf/1", "minItems"): 1,
})  # fmt: skip
KEYWORDS = ("maxLength", "minLength", "maxItems", "minItems", "maxProperties", "minProperties", "maximum",
            "exclusiveMaximum", "minimum", "exclusiveMinimum", "const", "enum")  # fmt: skip
UNBOUNDED = {"minLength": 1, "minimum": 0}  # bounds every name, count and stamp has: not a codec constant


def load(f: str) -> dict[str, Any]:
    data: dict[str, Any] = json.loads((SCHEMAS / f"{f}.json").read_text())
    return data


def walk(node: Any, pointer: str = "") -> Iterator[tuple[str, dict[str, Any]]]:
    if isinstance(node, dict):
        yield pointer, node
        for k, v in node.items():
            yield from walk(v, f"{pointer}/{k}")
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from walk(v, f"{pointer}/{i}")


@pytest.mark.parametrize("f", sorted(FILES.values()))
def test_every_object_s_fields_are_the_codec_s(f: str) -> None:
    for pointer, node in walk(load(f)):
        if "properties" not in node or pointer.endswith("/properties"):
            continue
        table = OBJECTS.get((f, pointer))
        assert table is not None, f"{f}.json{pointer}: an object the codec has no table for"
        allowed, required = codec.FIELDS[table]
        props, needed = set(node["properties"]), set(node.get("required", []))
        if pointer == "":  # a message: the envelope, then its own fields
            assert needed >= codec.ENVELOPE, f
            props, needed = props - codec.ENVELOPE, needed - codec.ENVELOPE
        assert (props, needed) == (set(allowed), set(required)), f"{f}.json{pointer} vs FIELDS[{table!r}]"
        assert node.get("additionalProperties") is False, f"{f}.json{pointer}: unknown fields are refused"


@pytest.mark.parametrize("f", sorted(FILES.values()))
def test_every_bound_is_the_codec_s(f: str) -> None:
    for pointer, node in walk(load(f)):
        for keyword in KEYWORDS:
            if keyword not in node:
                continue
            key = (f, pointer, keyword)
            if key not in BOUNDS and UNBOUNDED.get(keyword) == node[keyword]:
                continue
            assert key in BOUNDS, (
                f"{f}.json{pointer}: {keyword} {node[keyword]!r}, which no codec constant says"
            )
            assert node[keyword] == BOUNDS[key], f"{f}.json{pointer}: {keyword}"


def test_the_reject_codes_are_the_schema_s() -> None:
    text = load("status")["properties"]["counters"]["additionalProperties"]["properties"]["reasons"]
    listed = text["description"].split(": ", 1)[1].split(", ")
    assert listed == list(codec.REJECTS)


def test_a_changed_table_fails_here(monkeypatch: pytest.MonkeyPatch) -> None:
    # the check is not vacuous: a field the schema does not have is caught
    allowed, required = codec.FIELDS["entity"]
    monkeypatch.setitem(codec.FIELDS, "entity", (allowed | {"colour"}, required))
    with pytest.raises(AssertionError, match="entity"):
        test_every_object_s_fields_are_the_codec_s("percepts")
