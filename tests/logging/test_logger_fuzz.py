"""The logger's sample path under fuzzed payloads: every one written (as a message or as a reject), none
fatal, and the file still opens in MCAP's readers and validates against its schemas."""

from __future__ import annotations

import json
import time
from itertools import islice
from pathlib import Path

import jsonschema
from mcap.reader import make_reader

from pug_agent.logger import McapLog, read_log
from pug_agent.transport import fuzz
from pug_agent.transport.counters import Counters
from pug_agent.transport.topics import Topics

T = Topics("R1")
DEEP_1020 = b"\x91" * 1020 + b"\x90"  # the report's payload: it made `pug log` exit 1


def test_fuzzed_samples_are_logged_or_recorded_as_rejects(tmp_path: Path) -> None:
    path = tmp_path / "fuzz.mcap"
    counters = Counters()
    out = McapLog(path, "R1")
    ns = time.time_ns()
    sent = 0
    for kind in ("percepts", "control", "events", "trace"):
        key = T.trace("beliefs") if kind == "trace" else getattr(T, kind)
        samples = [DEEP_1020] + [p for _, p in islice(fuzz.payloads(kind, 5), 150)]
        for payload in samples:
            out.sample(key, payload, ns + sent, counters)
            sent += 1
    out.close()
    counts = counters.snapshot()
    assert sum(c.accepted + c.rejected for c in counts.values()) == sent
    assert all(c.reasons.get("limit", 0) >= 1 for c in counts.values())  # the deep one each time
    rejected = sum(c.rejected for c in counts.values())
    lf = read_log(path)
    assert lf.complete and not lf.problem
    samples = [r for r in lf.records if "/view/" not in r.topic]  # beside them: the live view's channels
    assert len(samples) == sent
    assert sum(1 for r in samples if r.topic == "pug/R1/_rejected") == rejected
    with open(path, "rb") as f:
        for schema, _, message in make_reader(f).iter_messages():
            if schema is not None and schema.encoding == "jsonschema":
                jsonschema.validate(json.loads(message.data), json.loads(schema.data))
