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
         "trace": "trace", "status": "status", "plan-request": "plan-request",
         "plan-reply": "plan-reply"}  # fmt: skip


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


# --------------------------------------------------------------------------- mutations

_POOL: list[Any] = [None, True, False, -1, 0, 7, 1.5, -2.25, 2**64, "", "ok", "a b", "x" * 65, "R(1)",
                    [], ["A"], {}, {"k": 1.0}, {"k": "v"}, "pug.control"]  # fmt: skip


def _paths(obj: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [prefix]
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out += _paths(v, (*prefix, i))
    return out


def _mutate(obj: Any, path: tuple[Any, ...], how: str, value: Any) -> Any:
    if not path:
        return value if how == "set" else obj
    head, rest = path[0], path[1:]
    if isinstance(obj, dict):
        copy = dict(obj)
        if not rest and how == "delete":
            del copy[head]
        elif not rest and how == "add":
            copy["extra"] = value
        else:
            copy[head] = _mutate(obj[head], rest, how, value)
        return copy
    copy_list = list(obj)
    if not rest and how == "delete":
        del copy_list[head]
    else:
        copy_list[head] = _mutate(obj[head], rest, how, value)
    return copy_list


def _codec_accepts(kind: str, obj: Any) -> bool:
    try:
        decode(kind, msgpack.packb(obj))
    except DecodeError:
        return False
    except (TypeError, OverflowError, ValueError):  # msgpack cannot even pack it (2**64 as a key, ...)
        return False
    return True


@pytest.mark.parametrize("kind", sorted(SAMPLES))
def test_schema_and_codec_agree_on_mutations(kind: str) -> None:
    import random

    rng = random.Random(kind)
    base = msgpack.unpackb(encode(SAMPLES[kind]))
    check = validator(kind)
    paths = _paths(base)
    disagreements = []
    for _ in range(1500):
        path = rng.choice(paths)
        how = rng.choice(["set", "set", "delete", "add"])
        mutated = _mutate(base, path, how, rng.choice(_POOL))
        try:
            packed = msgpack.packb(mutated)
        except (TypeError, OverflowError, ValueError):
            continue
        if len(packed) > 65536:
            continue
        if check.is_valid(mutated) != _codec_accepts(kind, mutated):
            disagreements.append((path, how, mutated))
    assert not disagreements, disagreements[:3]
