"""The MCAP logger: what it writes opens in MCAP readers, validates against schemas/, survives SIGKILL."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import jsonschema
import pytest
import zenoh
from mcap.reader import make_reader

from pug_agent.cli import main
from pug_agent.logger import McapLog, read_log, stats
from pug_agent.transport.codec import ControlMsg, PerceptsMsg, encode
from pug_agent.transport.counters import Counters
from pug_agent.transport.session import endpoint, free_tcp_port, loopback_config, wait_matched
from pug_agent.transport.topics import Topics

from ..transport.test_codec import PUB, SAMPLES, table1

T = Topics("R1")
SCHEMAS = Path(__file__).resolve().parents[2] / "schemas"


def _write(path: Path) -> Counters:
    counters = Counters()
    out = McapLog(path, "R1")
    ns = time.time_ns()
    for i in range(5):
        msg = PerceptsMsg(i, 1.0 + i, table1().items, publisher=PUB)
        out.sample(T.percepts, encode(msg), ns + i, counters)
    out.sample(T.control, encode(SAMPLES["control"]), ns + 10, counters)
    out.sample(T.control, b"\x93\x01", ns + 11, counters)  # truncated: rejected, still logged
    out.sample(T.events, encode(SAMPLES["events"]), ns + 12, counters)
    out.sample(T.trace("beliefs"), encode(SAMPLES["trace"]), ns + 13, counters)
    out.alive(T.alive("sim"), True, ns + 14)
    out.close()
    return counters


def test_log_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    counters = _write(path)
    assert counters.get(T.control).rejected == 1
    lf = read_log(path)
    assert lf.complete and not lf.problem
    topics = [r.topic for r in lf.records]
    assert topics.count(T.percepts) == 5
    assert topics.count("pug/R1/_rejected") == 1
    assert lf.records[0].data["seq"] == 0 and lf.records[0].schema == "pug.percepts"
    # a complete file also opens with the indexed (seeking) reader, as Foxglove does
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == len(lf.records)
        for schema, channel, message in reader.iter_messages():
            assert channel.message_encoding == "json" and schema is not None
            if schema.encoding == "jsonschema":
                jsonschema.validate(json.loads(message.data), json.loads(schema.data))


def test_stats_counts_per_topic(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "run.mcap"
    _write(path)
    data = stats(path)
    assert {t: v["messages"] for t, v in data["topics"].items()} == {
        T.percepts: 5,
        T.control: 1,
        T.events: 1,
        T.trace("beliefs"): 1,
        "pug/R1/_rejected": 1,
        "pug/R1/_alive": 1,
    }
    assert data["rejected"] == {T.control: 1}
    assert main(["log", "stats", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["messages"] == 10
    jsonschema.validate(out, json.loads((SCHEMAS / "cli" / "log-stats.json").read_text()))
    assert main(["log", "stats", str(path)]) == 0
    text = capsys.readouterr().out
    assert "10 messages" in text and "rejected on pug/R1/control: 1" in text
    assert main(["log", "show", str(path)]) == 0
    text = capsys.readouterr().out
    assert "REJECTED pug/R1/control: not msgpack" in text
    assert "collision from sim: R1 touches O1" in text
    assert "belief (robot-at R1 O3) veracity=0.45" in text


def test_show_refuses_what_is_not_mcap(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"hello world, not mcap")
    assert main(["log", "show", str(bad)]) == 2
    assert "not a valid MCAP file" in capsys.readouterr().err
    assert main(["log", "stats", str(tmp_path / "missing.mcap")]) == 2


def test_truncated_file_reads_up_to_the_cut(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    _write(path)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    for size in range(8, len(data), 97):
        cut.write_bytes(data[:size])
        lf = read_log(cut)
        assert not lf.complete and lf.problem
        assert [r.topic for r in lf.records] == [r.topic for r in read_log(path).records][: len(lf.records)]


def test_sigkilled_logger_keeps_what_it_logged(tmp_path: Path) -> None:
    """Publish percepts at 200 Hz to a `pug log` process, kill -9 it, and see what the file holds."""
    port = free_tcp_port()
    path = tmp_path / "killed.mcap"
    appeared = threading.Event()
    with zenoh.open(loopback_config([endpoint(port)], [])) as session:
        token_sub = session.liveliness().declare_subscriber(
            T.alive("log"), lambda s: s.kind == zenoh.SampleKind.PUT and appeared.set()
        )
        argv = [sys.executable, "-m", "pug_agent.cli", "log", "--robot", "R1", "--out", str(path),
                "--connect", endpoint(port), "--no-multicast-scouting"]  # fmt: skip
        proc = subprocess.Popen(argv, stderr=subprocess.DEVNULL, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        try:
            assert appeared.wait(20.0), "the logger never appeared"
            pub = session.declare_publisher(T.percepts)
            assert wait_matched(pub, 10.0)
            sent: list[float] = []
            start = time.monotonic()
            for i in range(400):  # 2 s at 200 Hz, on deadlines
                deadline = start + i / 200
                threading.Event().wait(max(0.0, deadline - time.monotonic()))
                pub.put(encode(PerceptsMsg(i, time.time(), table1().items, publisher=PUB)))
                sent.append(time.time())
            proc.send_signal(signal.SIGKILL)
            killed_at = time.time()
            proc.wait(10.0)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(10.0)
        token_sub.undeclare()
    lf = read_log(path)
    assert not lf.complete  # no footer: it was killed
    seqs = [r.data["seq"] for r in lf.records if r.topic == T.percepts]
    assert seqs == list(range(len(seqs)))  # in order, nothing missing up to the cut
    lost = len(sent) - len(seqs)
    window = killed_at - sent[len(seqs) - 1] if seqs else float("inf")
    print(f"\nSIGKILLed logger: kept {len(seqs)} of {len(sent)} messages, lost {lost}; "
          f"the last kept was published {window * 1000:.0f} ms before the kill")  # fmt: skip
    assert window < 0.5  # at most a fraction of a second is lost
    assert main(["log", "stats", str(path)]) == 0


def _foxglove_subset(node: dict[str, object], where: str) -> None:
    """What Foxglove's JSON Schema reader needs: a type on every field, properties on every object,
    items on every array, and no $ref, oneOf or const."""
    assert not {"$ref", "oneOf", "anyOf", "const"} & set(node), where
    t = node.get("type")
    assert t in ("object", "array", "string", "number", "integer", "boolean"), where
    if t == "object":
        props = node.get("properties")
        assert isinstance(props, dict), where
        for k, v in props.items():
            _foxglove_subset(v, f"{where}.{k}")
    if t == "array":
        items = node.get("items")
        assert isinstance(items, dict), where
        _foxglove_subset(items, f"{where}[]")


@pytest.mark.parametrize("name", ["percepts", "control", "world", "event", "trace", "status"])
def test_viewer_schemas_are_in_foxglove_s_subset(name: str) -> None:
    from pug_agent.logger import viewer_schema

    view = viewer_schema(json.loads((SCHEMAS / f"{name}.json").read_text()))
    _foxglove_subset(view, name)


def test_log_node_records_and_answers_status(tmp_path: Path) -> None:
    from pug_agent.logger import LogNode
    from pug_agent.transport.codec import StatusMsg, decode

    port = free_tcp_port()
    path = tmp_path / "node.mcap"
    stop = threading.Event()
    with (
        zenoh.open(loopback_config([endpoint(port)], [])) as log_session,
        zenoh.open(loopback_config([], [endpoint(port)])) as session,
    ):
        node = LogNode(log_session, "R1", path, flush_interval=0.05)
        thread = threading.Thread(target=node.run, args=(stop,), daemon=True)
        thread.start()
        try:
            pub = session.declare_publisher(T.control)
            assert wait_matched(pub)
            for i in range(20):
                pub.put(encode(ControlMsg(i, time.time(), "R1", {"move-rate": 0.01 * i}, publisher=PUB)))
            pub.put(b"garbage")
            other = session.declare_publisher("pug/R2/control")  # another robot's: not recorded
            other.put(encode(ControlMsg(0, time.time(), "R2", {"move-rate": 1.0}, publisher=PUB)))
            assert node.counters.wait(T.control, accepted=20, rejected=1)
            deadline = time.monotonic() + 10.0
            replies: list[zenoh.Reply] = []
            while not replies and time.monotonic() < deadline:  # the queryable may not be known yet
                replies = [r for r in session.get(T.status("log"), timeout=2.0) if r.ok is not None]
            status = decode("status", replies[0].ok.payload.to_bytes())
            assert isinstance(status, StatusMsg) and status.process == "log"
            assert status.counters[T.control].accepted == 20 and status.counters[T.control].rejected == 1
        finally:
            stop.set()
            thread.join(10.0)
    lf = read_log(path)
    assert lf.complete
    controls = [r.data for r in lf.records if r.topic == T.control]
    assert [c["seq"] for c in controls] == list(range(20))
    assert not any("R2" in r.topic for r in lf.records)


def test_metadata_says_what_was_recorded(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    _write(path)
    with open(path, "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert meta["pug"]["robot"] == "R1" and meta["pug"]["keys"] == "pug/R1/**"
