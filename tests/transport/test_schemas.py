"""The JSON Schemas in schemas/ and the codec agree: what the codec writes validates, and what the
schemas reject the codec rejects too.  NaN and infinity (which JSON cannot carry) and unique entity keys
are checked by the codec alone."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import jsonschema
import msgpack
import pytest

from pug_agent.transport.codec import SCHEMAS, DecodeError, decode, encode

from .test_codec import MALFORMED, SAMPLES

SCHEMA_DIR = Path(__file__).resolve().parents[2] / "schemas"
FILES = {"percepts": "percepts", "control": "control", "world": "world", "events": "event",
         "trace": "trace", "status": "status"}  # fmt: skip


def validator(kind: str) -> jsonschema.Draft202012Validator:
    schema = json.loads((SCHEMA_DIR / f"{FILES[kind]}.json").read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def test_every_kind_has_a_schema() -> None:
    assert set(FILES) == set(SCHEMAS)
    for kind, name in SCHEMAS.items():
        assert json.loads((SCHEMA_DIR / f"{FILES[kind]}.json").read_text())["properties"]["schema"] == {
            "const": name
        }


@pytest.mark.parametrize("kind", sorted(SAMPLES))
def test_encoded_messages_validate(kind: str) -> None:
    validator(kind).validate(msgpack.unpackb(encode(SAMPLES[kind])))


def _finite(obj: Any) -> bool:
    if isinstance(obj, float):
        return math.isfinite(obj)
    if isinstance(obj, dict):
        return all(_finite(v) for v in obj.values())
    if isinstance(obj, list):
        return all(_finite(v) for v in obj)
    return True


def _unpacked(payload: bytes) -> Any:
    try:
        return msgpack.unpackb(payload, strict_map_key=False)
    except Exception:  # not msgpack at all: nothing for a schema to judge
        return None


# Rules a JSON Schema cannot state; only the codec enforces them (docs/topics.md says so).
CODEC_ONLY = {"duplicate entity"}
JUDGED = [m for m in MALFORMED if _unpacked(m[2]) is not None and len(m[2]) < 65536]


@pytest.mark.parametrize(("case", "kind", "payload", "reason"), JUDGED, ids=[m[0] for m in JUDGED])
def test_codec_rejects_what_schemas_reject(case: str, kind: str, payload: bytes, reason: str) -> None:
    obj = _unpacked(payload)
    if _finite(obj) and not isinstance(obj, msgpack.ExtType) and case not in CODEC_ONLY:
        assert not validator(kind).is_valid(obj), f"the schema accepts {case}"
    with pytest.raises(DecodeError):
        decode(kind, payload)
