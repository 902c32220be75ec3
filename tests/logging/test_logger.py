"""The MCAP logger: what it writes opens in MCAP readers, validates against schemas/, survives SIGKILL."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jsonschema
import pytest
import zenoh
from mcap.reader import make_reader

from pug_agent.cli import main
from pug_agent.logger import LogNode, McapLog, read_log, stats
from pug_agent.logs import paths
from pug_agent.transport.codec import ControlMsg, PerceptsMsg, StatusMsg, encode
from pug_agent.transport.counters import Counters
from pug_agent.transport.session import endpoint, free_tcp_port, loopback_config, wait_matched
from pug_agent.transport.topics import Topics

from .. import routes
from ..transport.test_codec import PUB, SAMPLES, table1

T = Topics("R1")
SCHEMAS = Path(__file__).resolve().parents[2] / "schemas"


def status_of(session: zenoh.Session, until: Callable[[StatusMsg], bool] = lambda s: True) -> StatusMsg:
    """The logger's status, asked again until it answers with one that satisfies ``until``."""
    return routes.status(session, "R1", "log", until)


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
            if channel.topic.startswith("/pug/R1/view/"):  # Foxglove's schemas: tests/view
                continue
            assert channel.message_encoding == "json" and schema is not None
            if schema.encoding == "jsonschema":
                jsonschema.validate(json.loads(message.data), json.loads(schema.data))


def test_stats_counts_per_topic(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "run.mcap"
    _write(path)
    data = stats(path)
    assert {t: v["messages"] for t, v in data["topics"].items() if not t.startswith("/pug/R1/view/")} == {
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
    assert out["messages"] == 12  # with the view's log line of the event and table of the beliefs
    jsonschema.validate(out, json.loads((SCHEMAS / "cli" / "log-stats.json").read_text()))
    assert main(["log", "stats", str(path)]) == 0
    text = capsys.readouterr().out
    assert "12 messages" in text and "rejected on pug/R1/control: 1" in text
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


def test_sigkilled_logger_keeps_what_it_logged_and_recover_makes_it_complete(tmp_path: Path) -> None:
    """Publish percepts at 200 Hz to a `pug log record` process, kill -9 it in the middle of the
    stream, and `pug log recover` the file: the indexed reader then reads every message that reached
    the file, which is at least every message the logger said was on disk before the kill."""
    port = free_tcp_port()
    path = tmp_path / "killed.mcap"
    appeared = threading.Event()
    with zenoh.open(loopback_config([endpoint(port)], [])) as session:
        token_sub = session.liveliness().declare_subscriber(
            T.alive("log"), lambda s: s.kind == zenoh.SampleKind.PUT and appeared.set()
        )
        argv = [sys.executable, "-m", "pug_agent.cli", "log", "record", "--robot", "R1", "--out", str(path),
                "--connect", endpoint(port), "--no-multicast-scouting"]  # fmt: skip
        proc = subprocess.Popen(argv, stderr=subprocess.DEVNULL, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        try:
            assert appeared.wait(20.0), "the logger never appeared"
            pub = session.declare_publisher(T.percepts)
            assert wait_matched(pub, 10.0)
            def publish(first: int, count: int) -> None:
                start = time.monotonic()
                for i in range(first, first + count):  # at 200 Hz, on deadlines
                    threading.Event().wait(max(0.0, start + (i - first) / 200 - time.monotonic()))
                    pub.put(encode(PerceptsMsg(i, time.time(), table1().items, publisher=PUB)))

            publish(0, 200)
            durable = status_of(session, lambda s: s.loops["write"]["durable"] >= 200)
            assert durable.loops["write"]["written"] >= 200
            publish(200, 200)
            proc.send_signal(signal.SIGKILL)  # in the middle of the stream: the last flush is not done
            proc.wait(10.0)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(10.0)
        token_sub.undeclare()
    cut = read_log(path)
    assert not cut.complete  # no footer: it was killed
    seqs = [r.data["seq"] for r in cut.records if r.topic == T.percepts]
    assert seqs == list(range(len(seqs)))  # in order, nothing missing up to the cut
    assert len(cut.records) >= durable.loops["write"]["durable"]  # all the logger had said was on disk
    with open(path, "rb") as f, pytest.raises(Exception):  # noqa: B017  # any of the reader's errors
        list(make_reader(f).iter_messages())  # the indexed reader refuses the cut file
    assert main(["log", "recover", str(path)]) == 0
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        indexed = [(c.topic, _data(c, m.data)) for _, c, m in reader.iter_messages(log_time_order=False)]
    assert [d for _, d in indexed] == [r.data for r in cut.records]  # in full: every message the cut held
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == len(cut.records)
    assert read_log(path).complete
    assert main(["log", "recover", str(path)]) == 0  # a complete file: nothing to do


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
    port = free_tcp_port()
    path = tmp_path / "node.mcap"
    path.write_bytes(b"an earlier run's log")
    stop = threading.Event()
    other_seen = threading.Event()
    with (
        zenoh.open(loopback_config([endpoint(port)], [])) as log_session,
        zenoh.open(loopback_config([], [endpoint(port)])) as session,
    ):
        # a second subscriber in the logger's own session: once it has the other robot's sample, the
        # logger's subscription has had its chance to take it too
        probe = log_session.declare_subscriber("pug/R2/**", lambda s: other_seen.set())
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
            assert wait_matched(other)
            other.put(encode(ControlMsg(0, time.time(), "R2", {"move-rate": 1.0}, publisher=PUB)))
            assert other_seen.wait(routes.DEADLINE)
            assert node.counters.wait(T.control, accepted=20, rejected=1)
            status = status_of(session, lambda s: T.control in s.counters)
            assert status.process == "log"
            assert status.counters[T.control].accepted == 20 and status.counters[T.control].rejected == 1
            assert status.values["file"] == "node-1.mcap"  # the earlier log was not overwritten
            assert status.loops["write"]["errors"] == 0
        finally:
            stop.set()
            thread.join(10.0)
            probe.undeclare()
    assert path.read_bytes() == b"an earlier run's log"
    lf = read_log(tmp_path / "node-1.mcap")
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


# --------------------------------------------------------------------------- recovering a cut log


def _data(c: Any, data: bytes) -> object:
    """A message as read_log gives it: JSON decoded, other encodings (the view's protobuf) as None."""
    return json.loads(data) if c.message_encoding == "json" else None


def _indexed(path: Path) -> list[tuple[str, object]]:
    with open(path, "rb") as f:
        return [(c.topic, _data(c, m.data)) for _, c, m in make_reader(f).iter_messages(log_time_order=False)]


def test_recover_makes_every_cut_of_a_log_complete(tmp_path: Path) -> None:
    whole = tmp_path / "run.mcap"
    _write(whole)
    data = whole.read_bytes()
    for size in range(8, len(data), 61):
        cut = tmp_path / f"cut-{size}.mcap"
        cut.write_bytes(data[:size])
        kept = read_log(cut)
        out = tmp_path / f"recovered-{size}.mcap"
        assert main(["log", "recover", str(cut), "--out", str(out)]) == 0
        assert cut.read_bytes() == data[:size]  # --out leaves the cut file as it is
        assert _indexed(out) == [(r.topic, r.data) for r in kept.records]
        with open(out, "rb") as f:
            meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
        assert meta["pug.recovered"]["messages"] == str(len(kept.records))
        if size >= 1000:  # past the logger's own metadata (written first): it is carried over
            assert meta["pug"]["robot"] == "R1"
    assert not list(tmp_path.glob(".*.recovering"))  # no temporary file left behind


def test_recover_in_place_replaces_the_cut_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "run.mcap"
    _write(path)
    whole = _indexed(path)
    path.write_bytes(path.read_bytes()[:-200])  # the summary and footer gone
    assert main(["log", "recover", str(path)]) == 0
    assert f"recovered {len(whole)} messages on " in capsys.readouterr().out
    assert _indexed(path) == whole
    assert main(["log", "recover", str(path)]) == 0
    assert f"complete, {len(whole)} messages: nothing to recover" in capsys.readouterr().out


def test_a_corrupt_record_length_allocates_nothing(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    _write(path)
    data = path.read_bytes()
    at = data.index(b"pug.percepts") - 64  # somewhere in the first chunk
    forged = tmp_path / "forged.mcap"
    forged.write_bytes(data[:8] + b"\x01" + (3 * 2**30).to_bytes(8, "little") + data[at:])
    assert read_log(forged).problem.startswith("RecordLengthLimitExceeded")
    assert main(["log", "recover", str(forged)]) == 0
    assert _indexed(forged) == []


def test_recover_refuses_what_is_not_a_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"hello world, not mcap")
    assert main(["log", "recover", str(bad)]) == 2
    assert capsys.readouterr().err.strip() == f"error: {bad}: not an MCAP file"
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    assert main(["log", "recover", str(empty)]) == 2
    assert capsys.readouterr().err.strip() == f"error: {empty} is empty: nothing to recover"
    assert bad.read_bytes() == b"hello world, not mcap" and sorted(p.name for p in tmp_path.iterdir()) == [
        "bad.mcap",
        "empty.mcap",
    ]


# --------------------------------------------------------------------------- never overwrite


def test_a_second_start_does_not_overwrite_the_first(tmp_path: Path) -> None:
    path = tmp_path / "R1.mcap"
    _write(path)
    first = path.read_bytes()
    second, third = McapLog(path, "R1"), McapLog(path, "R1")
    second.close()
    third.close()
    assert (second.path.name, third.path.name) == ("R1-1.mcap", "R1-2.mcap")
    assert paths.next_free(path) == tmp_path / "R1-3.mcap"  # the name pug run gives its logger
    assert path.read_bytes() == first and read_log(second.path).complete
    replaced = McapLog(path, "R1", overwrite=True)
    replaced.close()
    assert replaced.path == path and read_log(path).records == []


def test_the_compose_logger_keeps_the_previous_run_s_log() -> None:
    import yaml

    from pug_agent.cli import build_parser
    from pug_agent.logger import cmd_record

    compose = yaml.safe_load((Path(__file__).resolve().parents[2] / "docker" / "compose.yaml").read_text())
    args = build_parser().parse_args([str(c) for c in compose["services"]["logger"]["command"]])
    assert args.func is cmd_record and args.out == "/logs/R1.mcap" and not args.overwrite


# --------------------------------------------------------------------------- a supervised writer


def _run_node(tmp_path: Path, publish: Callable[[zenoh.Publisher], None]) -> tuple[LogNode, list[int], bool]:
    """Run a LogNode, publish to it, and return it, what `run` returned (if it did) and whether its
    liveliness token was withdrawn."""
    port = free_tcp_port()
    stop = threading.Event()
    result: list[int] = []
    token_gone = threading.Event()
    with (
        zenoh.open(loopback_config([endpoint(port)], [])) as log_session,
        zenoh.open(loopback_config([], [endpoint(port)])) as session,
    ):
        appeared = threading.Event()

        def on_token(sample: zenoh.Sample) -> None:
            (appeared if sample.kind == zenoh.SampleKind.PUT else token_gone).set()

        tokens = session.liveliness().declare_subscriber(T.alive("log"), on_token)
        node = LogNode(log_session, "R1", tmp_path / "node.mcap", flush_interval=0.05)
        thread = threading.Thread(target=lambda: result.append(node.run(stop)), daemon=True)
        thread.start()
        try:
            assert appeared.wait(10.0)
            pub = session.declare_publisher(T.control)
            assert wait_matched(pub)
            publish(pub)
            thread.join(20.0)  # returns by itself when the writer cannot go on
            gone = token_gone.wait(10.0) if result else False
        finally:
            stop.set()
            thread.join(10.0)
            tokens.undeclare()
    return node, result, gone


def _control(i: int) -> bytes:
    return encode(ControlMsg(i, time.time(), "R1", {"move-rate": 0.01}, publisher=PUB))


def test_an_unexpected_writer_error_is_counted_and_the_writer_goes_on(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = McapLog.sample

    def sample(self: McapLog, key: str, payload: bytes, log_ns: int, counters: Counters) -> None:
        if payload == b"boom":
            raise RuntimeError("a bug in the writer")
        real(self, key, payload, log_ns, counters)

    monkeypatch.setattr(McapLog, "sample", sample)
    port = free_tcp_port()
    stop = threading.Event()
    with (
        zenoh.open(loopback_config([endpoint(port)], [])) as log_session,
        zenoh.open(loopback_config([], [endpoint(port)])) as session,
    ):
        node = LogNode(log_session, "R1", tmp_path / "node.mcap", flush_interval=0.05)
        thread = threading.Thread(target=node.run, args=(stop,), daemon=True)
        thread.start()
        try:
            pub = session.declare_publisher(T.control)
            assert wait_matched(pub)
            for i in range(5):
                pub.put(_control(i))
            pub.put(b"boom")
            for i in range(5, 10):
                pub.put(_control(i))
            assert node.counters.wait(T.control, accepted=10)  # the writer went on after the error
            status = status_of(session, lambda s: s.loops["write"]["errors"] >= 1)
            assert status.loops["write"]["errors"] == 1
            assert status.values["write_last_error"] == "RuntimeError"
            health = status.health["write"]  # the same shape as every daemon's supervised loops
            assert (health.state, health.errors, health.last_error) == ("ok", 1, "RuntimeError")
            assert health.last_error_stamp > 0
        finally:
            stop.set()
            thread.join(10.0)
    assert not thread.is_alive() and not node.failure
    lf = read_log(tmp_path / "node.mcap")
    assert lf.complete and [r.data["seq"] for r in lf.records if r.topic == T.control] == list(range(10))


def test_a_writer_that_cannot_go_on_withdraws_the_token_and_fails(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import errno

    def full(self: McapLog) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(McapLog, "flush", full)
    node, result, gone = _run_node(tmp_path, lambda pub: pub.put(_control(0)))
    assert result == [1] and gone
    assert node.failure == f"cannot write {tmp_path / 'node.mcap'}: No space left on device"


def test_a_writer_failing_on_every_sample_gives_up(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from pug_agent.logger import MAX_CONSECUTIVE_ERRORS

    def broken(self: McapLog, key: str, payload: bytes, log_ns: int, counters: Counters) -> None:
        raise ValueError("always")

    monkeypatch.setattr(McapLog, "sample", broken)

    def publish(pub: zenoh.Publisher) -> None:
        for i in range(2 * MAX_CONSECUTIVE_ERRORS):  # enough for a run of failures, whatever comes between
            pub.put(_control(i))

    node, result, gone = _run_node(tmp_path, publish)
    assert result == [1] and gone
    assert node.errors >= MAX_CONSECUTIVE_ERRORS
    assert node.failure.startswith(f"the writer failed: RuntimeError: {MAX_CONSECUTIVE_ERRORS} items")


# --------------------------------------------------------------------------- the command line


def test_show_with_a_limit_succeeds_on_a_complete_log(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "run.mcap"
    _write(path)
    assert main(["log", "show", str(path), "--limit", "3"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 1 + 3 and lines[0].startswith(f"# {path}: starts ")  # the header, 3 messages
    assert "ends early" not in "\n".join(lines)


def test_pug_log_without_a_command_records_nothing(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def no_session(*args: object) -> None:
        raise AssertionError("pug log opened a Zenoh session")

    monkeypatch.setattr(zenoh, "open", no_session)
    assert main(["log"]) == 2
    assert "pug log: error: choose a command: record, show, stats, recover" in capsys.readouterr().err
    assert main(["log", "--log-level", "DEBUG"]) == 2  # a clear error, not "invalid choice: 'DEBUG'"
    err = capsys.readouterr().err
    assert "choose a command" in err and "invalid choice" not in err


def test_pug_log_help_lists_every_command(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["log", "--help"])
    assert info.value.code == 0
    text = capsys.readouterr().out
    listed = {line.split()[0] for line in text.splitlines() if line.startswith("    ") and line.split()}
    assert {"record", "show", "stats", "recover"} <= listed
    assert "--log-level" in text


def test_log_level_is_taken_before_or_after_the_command(tmp_path: Path) -> None:
    from pug_agent.cli import build_parser

    parser = build_parser()
    assert parser.parse_args(["log", "record"]).log_level == "INFO"
    assert parser.parse_args(["log", "--log-level", "DEBUG", "record"]).log_level == "DEBUG"
    assert parser.parse_args(["log", "record", "--log-level", "warning"]).log_level == "WARNING"
    assert parser.parse_args(["log", "--log-level", "ERROR", "stats", "x.mcap"]).log_level == "ERROR"
    path = tmp_path / "run.mcap"
    _write(path)
    assert main(["log", "--log-level", "DEBUG", "stats", str(path)]) == 0
    assert main(["log", "show", str(path), "--log-level", "ERROR"]) == 0
