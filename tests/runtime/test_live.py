"""The live system as separate processes on loopback Zenoh.

Each test starts only the daemons it needs, stops them by PID, and waits on
liveliness tokens and message conditions with bounds.  Marked ``live``
(``-m "not live"`` skips them); each takes a few seconds on two cores.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import threading
import time
from dataclasses import replace
from itertools import islice
from pathlib import Path
from typing import Any

import msgpack
import pytest
import zenoh

from pug_agent.knowledge import read_percepts
from pug_agent.memory import Entity
from pug_agent.transport import fuzz
from pug_agent.transport.codec import (
    REJECTS,
    ControlMsg,
    DecodeError,
    EventMsg,
    PerceptsMsg,
    WorldMsg,
    decode,
    encode,
)
from pug_agent.transport.order import new_publisher_id
from pug_agent.transport.session import wait_matched
from pug_agent.transport.topics import Topics
from tests import routes
from tests.conftest import ROOT, TABLE1
from tests.schema_util import validate
from tests.transport.loopback import Collector

from .mesh import PUG, Mesh

pytestmark = pytest.mark.live

R1 = Topics("R1")
FIGURE1 = ROOT / "knowledge" / "robot2d" / "scenes" / "figure1.world.lisp"


def arrived(c: Collector, target: str = "O3") -> bool:
    return any(m.kind == "arrival" and m.data.get("object") == target for m in c.messages(EventMsg))


def collisions(c: Collector) -> list[EventMsg]:
    return [m for m in c.messages(EventMsg) if m.kind == "collision"]


# --------------------------------------------------------------------------- pug run


def test_pug_run_reaches_o3_without_collision(tmp_path: Path) -> None:
    # in lockstep: whether the robot passes O1 and O2 cleanly does not depend on the machine's load
    proc = subprocess.run(
        [*PUG, "run", "--lockstep", "--json", "--out", str(tmp_path), "--timeout", "45"],
        capture_output=True,
        text=True,
        timeout=90,
        check=False,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    result = json.loads(proc.stdout)
    validate(result, "cli/run.json")
    assert result["reached"] is True and result["lockstep"] is True
    assert result["collisions"] == []
    assert type(result["sim_collisions"]) is int and result["sim_collisions"] == 0  # a count, as the list
    assert 2.0 < result["sim_time"] < 20.0
    # the control loop's figures are reported (its rate and jitter are measured in bench/latency.py)
    assert result["control_loop"] is not None  # the agent answered with its loop's figures
    assert result["control_clock"] is None  # in lockstep the agent has no clock of its own
    assert set(result["exit_codes"]) == {"sim", "agent", "logger"}
    assert all(code == 0 for code in result["exit_codes"].values()), result["exit_codes"]
    log = Path(result["log"])
    assert log.is_file() and log.stat().st_size > 1000
    stats = subprocess.run(
        [*PUG, "log", "stats", str(log), "--json"], capture_output=True, text=True, timeout=30
    )
    assert stats.returncode == 0, stats.stderr
    assert "pug/R1/control" in stats.stdout and "pug/R1/percepts" in stats.stdout


# --------------------------------------------------------------------------- two robots


def test_two_agents_for_two_robots_do_not_hear_each_other(mesh: Mesh) -> None:
    for robot in ("R1", "R2"):
        mesh.spawn(f"agent-{robot}", ["agent", "--robot", robot], wait_for=f"pug/{robot}/alive/agent")
    controls = {r: Collector(mesh.session, Topics(r).control, r) for r in ("R1", "R2")}
    pubs = {r: mesh.session.declare_publisher(Topics(r).percepts) for r in ("R1", "R2")}
    for p in pubs.values():
        assert wait_matched(p)
    scenes = {
        "R1": read_percepts(TABLE1),
        "R2": [Entity("robot", "R2", {"radius": 0.15, "move-rate": 0.0, "turn-rate": 0.0})]
        + [e for e in read_percepts(TABLE1) if e.type == "object"],
    }
    base = {"R1": 0, "R2": 100_000}  # disjoint sequence numbers tell whose percepts a control used
    ids = {r: new_publisher_id(f"sensor-{r}") for r in base}

    def fresh(r: str) -> list[ControlMsg]:
        return [m for m in controls[r].messages(ControlMsg) if m.percept_seq is not None]

    stop = threading.Event()
    for n in range(200):  # 50 Hz for at most 4 s
        for r in ("R1", "R2"):
            pubs[r].put(encode(PerceptsMsg.of(base[r] + n, time.time(), scenes[r], publisher=ids[r])))
        if len(fresh("R1")) >= 10 and len(fresh("R2")) >= 10:
            break
        stop.wait(0.02)  # pacing the publisher
    for r, other in (("R1", "R2"), ("R2", "R1")):
        msgs = fresh(r)
        assert len(msgs) >= 10
        assert all(m.robot == r for m in controls[r].messages(ControlMsg))
        lo = base[r]
        assert all(lo <= (m.percept_seq or 0) < lo + 100_000 for m in msgs), f"{r} used {other}'s percepts"
        status = mesh.status(r, "agent")
        assert status is not None
        topics = set(status["counters"])
        assert f"pug/{r}/percepts" in topics
        assert not any(t.startswith(f"pug/{other}/") for t in topics), topics
    for p in pubs.values():
        p.undeclare()


# --------------------------------------------------------------------------- malformed input


def _garbage() -> list[tuple[str, bytes]]:
    pub = new_publisher_id("test")
    good_p = msgpack.unpackb(encode(PerceptsMsg.of(0, 1.0, read_percepts(TABLE1), publisher=pub)))
    good_c = msgpack.unpackb(
        encode(ControlMsg(0, 1.0, "R1", {"move-rate": 0.0, "turn-rate": 0.0}, publisher=pub))
    )
    obj = good_p["entities"][1]
    return [
        (R1.percepts, encode(PerceptsMsg.of(0, 1.0, read_percepts(TABLE1), publisher=pub))[:-4]),  # truncated
        # wrong types (a name is a valid attribute value, so "far" would be accepted: use a map)
        (R1.percepts, msgpack.packb(dict(good_p, entities=[dict(obj, attributes={"distance": {"m": 1}})]))),
        (R1.percepts, msgpack.packb(dict(good_p, entities=[dict(obj, attributes={"distance": math.nan})]))),
        (R1.percepts, msgpack.packb(dict(good_p, schema="pug.unknown"))),
        (R1.percepts, b"\x91" + b"\x00" * 80_000),  # oversized
        (R1.control, msgpack.packb(good_c)[:-2]),  # truncated
        (R1.control, msgpack.packb(dict(good_c, controls={"move-rate": "fast"}))),
        (R1.control, msgpack.packb(dict(good_c, controls={"move-rate": math.inf, "turn-rate": 0.0}))),
        (R1.control, msgpack.packb(dict(good_c, controls={"move-rate": math.nan, "turn-rate": 0.0}))),
        (R1.control, msgpack.packb(dict(good_c, schema="pug.unknown"))),
        (R1.control, b"\x00" * 70_000),  # oversized
    ]


def test_malformed_payloads_are_counted_and_the_robot_still_arrives(mesh: Mesh) -> None:
    events = Collector(mesh.session, R1.events)
    mesh.spawn("agent", ["agent"], wait_for="pug/R1/alive/agent")
    mesh.spawn("sim", ["sim", "--world", str(FIGURE1)], wait_for="pug/R1/alive/sim")
    # BLOCK, not Zenoh's default DROP: every bad sample sent must reach the receivers to be counted
    block = zenoh.CongestionControl.BLOCK
    pubs = {
        k: routes.matched(mesh.session.declare_publisher(k, congestion_control=block))
        for k in (R1.percepts, R1.control)
    }
    garbage = _garbage()
    pace = threading.Event()
    deadline = time.monotonic() + 40.0
    n = 0
    sent = {R1.percepts: 0, R1.control: 0}
    while not arrived(events) and time.monotonic() < deadline:
        key, payload = garbage[n % len(garbage)]
        pubs[key].put(payload)
        sent[key] += 1
        n += 1
        pace.wait(0.03)  # pacing the attacker: about 33 bad messages a second
    assert arrived(events), [m.text for m in events.messages(EventMsg)]
    assert collisions(events) == []
    agent, sim = mesh.status("R1", "agent"), mesh.status("R1", "sim")
    assert agent is not None and sim is not None
    # the simulator decodes every control sample: each bad one is rejected, none slips through
    assert sim["counters"][R1.control]["rejected"] == sent[R1.control]
    assert sim["counters"][R1.control]["accepted"] > 0
    # the agent decodes only the newest percepts (older ones are replaced unread), so every bad
    # sample is either rejected or replaced, and none is accepted as percepts
    rejected = agent["counters"][R1.percepts]["rejected"]
    assert rejected > 0
    assert rejected + agent["values"]["percepts_replaced"] >= sent[R1.percepts]
    assert agent["counters"][R1.percepts]["accepted"] > 0
    assert all(c.alive() for c in mesh.children)
    for p in pubs.values():
        p.undeclare()


# --------------------------------------------------------------------------- fuzzed payloads


def _rejected(kind: str, n: int, seed: int) -> list[bytes]:
    """``n`` fuzzed payloads of ``kind`` that the codec rejects (a daemon decodes them the same way)."""
    out = []
    for _, payload in fuzz.payloads(kind, seed):
        if len(out) >= n:
            return out
        try:
            decode(kind, payload)
        except DecodeError:
            out.append(payload)
    raise AssertionError("unreachable: the fuzzer never ends")


def _far_stamped(n: int) -> list[bytes]:
    """``n`` valid percepts of a new publisher, stamped an hour ago or a day ahead, in turn."""
    intruder = new_publisher_id("intruder")
    scene = read_percepts(TABLE1)
    return [
        encode(PerceptsMsg.of(i, time.time() + (-3600.0 if i % 2 else 86400.0), scene, publisher=intruder))
        for i in range(n)
    ]


def _wait_status(mesh: Mesh, process: str, pred: Any, timeout: float = 30.0) -> dict[str, Any]:
    """The process's status once ``pred`` holds of it; the last one seen if the deadline passes first."""
    deadline = time.monotonic() + timeout
    status: dict[str, Any] = {}
    pace = threading.Event()
    while time.monotonic() < deadline:
        status = mesh.status("R1", process) or {}
        if status and pred(status):
            break
        pace.wait(0.05)  # pacing the polls
    return status


def _count(status: dict[str, Any], topic: str) -> dict[str, Any]:
    zero = {"accepted": 0, "rejected": 0, "reasons": {}, "restarts": 0}
    return dict(zero, **status.get("counters", {}).get(topic, {}))


def test_thousands_of_fuzzed_payloads_leave_every_daemon_running_and_counted(mesh: Mesh) -> None:
    events = Collector(mesh.session, R1.events)
    controls = Collector(mesh.session, R1.control)
    mesh.spawn("logger", ["log", "record", "--out", str(mesh.out / "fuzz.mcap")], wait_for="pug/R1/alive/log")
    mesh.spawn("agent", ["agent"], wait_for="pug/R1/alive/agent")
    # BLOCK, not Zenoh's default DROP: every bad sample sent must reach the receivers to be counted
    block = zenoh.CongestionControl.BLOCK
    pubs = {k: mesh.session.declare_publisher(k, congestion_control=block) for k in (R1.percepts, R1.control)}
    for p in pubs.values():
        assert wait_matched(p)
    bad_percepts = _rejected("percepts", 4000, seed=11)
    bad_controls = _rejected("control", 2000, seed=12)

    # 1. no simulator yet: only our percepts reach the agent, so its counts must add up exactly.
    # The report's payload first, alone: the belief thread reads it, rejects it, and goes on.
    pubs[R1.percepts].put(b"\x91" * 1020 + b"\x90")
    agent = _wait_status(mesh, "agent", lambda s: _count(s, R1.percepts)["reasons"].get("limit") == 1)
    assert _count(agent, R1.percepts)["reasons"].get("limit") == 1, agent
    far = _far_stamped(50)  # valid, but the agent drops them; the logger records them
    flood = bad_percepts[:3000] + far
    for payload in flood:
        pubs[R1.percepts].put(payload)
    sent_percepts = 1 + len(flood)

    def settled(s: dict[str, Any]) -> bool:  # each sample decoded and rejected, or replaced unread
        return _count(s, R1.percepts)["rejected"] + s["values"]["percepts_replaced"] == sent_percepts

    agent = _wait_status(mesh, "agent", settled)
    assert settled(agent), agent
    assert _count(agent, R1.percepts)["accepted"] == 0
    assert set(_count(agent, R1.percepts)["reasons"]) <= set(REJECTS)

    # 2. the simulator starts; the flood goes on, on both topics, while the robot drives to its target
    mesh.spawn("sim", ["sim", "--world", str(FIGURE1)], wait_for="pug/R1/alive/sim")
    taking = _wait_status(mesh, "sim", lambda s: _count(s, R1.control)["accepted"] > 0)
    assert _count(taking, R1.control)["accepted"] > 0  # so a replay below is older than one it took
    mine = [m for m in controls.messages(ControlMsg) if m.publisher.startswith("agent-")]
    first = min(mine, key=lambda m: m.seq)  # from before the simulator started
    pace = threading.Event()
    deadline = time.monotonic() + 60.0
    more_percepts, more_controls = iter(bad_percepts[3000:]), iter(bad_controls)
    sent_controls = replays = 0
    while (not arrived(events) or sent_controls < len(bad_controls)) and time.monotonic() < deadline:
        for payload in islice(more_controls, 5):
            pubs[R1.control].put(payload)
            sent_controls += 1
            if sent_controls % 50 == 0:  # one of the agent's own controls again: valid, but old
                if replays % 2:  # verbatim, as captured seconds ago
                    old = first
                else:  # stamped now, with a seq older than one the simulator took
                    old = replace(first, stamp=time.time())
                pubs[R1.control].put(encode(old))
                replays += 1
        for payload in islice(more_percepts, 1):
            pubs[R1.percepts].put(payload)
            sent_percepts += 1
        pace.wait(0.02)  # pacing the attacker: about 300 bad messages a second
    assert arrived(events), [m.text for m in events.messages(EventMsg)]
    assert collisions(events) == []
    assert sent_controls == len(bad_controls) and replays == 40, (sent_controls, replays)

    # every bad control counted by the simulator, as stale (replays) or by what is wrong with it
    sim = _wait_status(mesh, "sim", lambda s: _count(s, R1.control)["rejected"] == sent_controls + replays)
    sim_c = _count(sim, R1.control)
    assert sim_c["rejected"] == sent_controls + replays, sim_c
    assert sim_c["reasons"].get("stale", 0) + sim_c["reasons"].get("stamp-old", 0) == replays
    assert sim_c["reasons"].get("stale", 0) > 0 and sim_c["reasons"].get("stamp-old", 0) > 0
    assert sim_c["accepted"] > 0
    # the logger decodes everything: the fuzzed ones rejected, the replays and far stamps recorded
    fuzzed = sent_percepts - len(far)
    log = _wait_status(
        mesh,
        "log",
        lambda s: (_count(s, R1.percepts)["rejected"], _count(s, R1.control)["rejected"])
        == (fuzzed, sent_controls),
    )
    assert (_count(log, R1.percepts)["rejected"], _count(log, R1.control)["rejected"]) == (
        fuzzed,
        sent_controls,
    ), log
    # the belief loop kept reading: the simulator's percepts were used after the flood
    agent = mesh.status("R1", "agent")
    assert agent is not None
    agent_p = _count(agent, R1.percepts)
    assert agent_p["accepted"] > 0 and agent["loops"]["belief"]["runs"] > 0
    assert agent_p["rejected"] + agent["values"]["percepts_replaced"] >= fuzzed + len(far)
    assert any(m.percept_seq is not None for m in controls.messages(ControlMsg))
    assert all(c.alive() for c in mesh.children)
    for p in pubs.values():
        p.undeclare()


# --------------------------------------------------------------------------- safety


def test_killing_the_agent_makes_the_simulator_stop_the_robot(mesh: Mesh) -> None:
    events = Collector(mesh.session, R1.events)
    world = Collector(mesh.session, R1.world)
    agent = mesh.spawn("agent", ["agent"], wait_for="pug/R1/alive/agent")
    mesh.spawn(
        "sim", ["sim", "--world", str(FIGURE1), "--control-timeout", "0.5"], wait_for="pug/R1/alive/sim"
    )

    def robot_x(m: WorldMsg) -> tuple[float, float]:
        r = next(e for e in m.items if e.type == "robot")
        return (float(r.attributes["x"]), float(r.attributes["y"]))

    assert world.wait_for(lambda c: any(robot_x(m)[0] > 0.5 for m in c.messages(WorldMsg)), timeout=20.0)
    assert agent.proc is not None
    agent.proc.kill()  # SIGKILL to the agent's PID only
    assert events.wait_for(
        lambda c: any(m.kind == "control-timeout" for m in c.messages(EventMsg))
    ), "the simulator did not time out the controls"
    timeout = next(m for m in events.messages(EventMsg) if m.kind == "control-timeout")
    assert float(timeout.data["age"]) > 0.5  # zeroed because the last control grew older than 0.5 s
    zeroed_at = float(timeout.data["time"])  # simulated time of the step that applied zero controls

    def after(c: Collector) -> list[WorldMsg]:
        return [m for m in c.messages(WorldMsg) if m.time > zeroed_at]

    assert world.wait_for(lambda c: len(after(c)) >= 10)
    poses = [robot_x(m) for m in after(world)]
    assert max(abs(a[0] - poses[0][0]) + abs(a[1] - poses[0][1]) for a in poses) < 1e-9
    assert mesh.wait(lambda alive: "pug/R1/alive/agent" not in alive, timeout=10.0)


# --------------------------------------------------------------------------- an external sensor


def test_external_sensor_drives_the_agent_and_controls_match_the_schema(mesh: Mesh) -> None:
    raw = Collector(mesh.session, R1.control)
    mesh.spawn("agent", ["agent"], wait_for="pug/R1/alive/agent")
    sensor = mesh.spawn_argv(
        "sensor", [sys.executable, str(ROOT / "examples" / "sensor_publisher.py"), "--duration", "30"]
    )
    assert sensor.proc is not None
    code = sensor.proc.wait(timeout=45)
    out = sensor.output.read_text()
    result: dict[str, Any] = json.loads(out.strip().splitlines()[-1])
    assert code == 0 and result["reached"], out
    assert result["controls_received"] > 20 and result["controls_rejected"] == 0
    payloads = [p for _, p in raw.raw]
    assert len(payloads) > 20
    for p in payloads:
        validate(msgpack.unpackb(p, raw=False), "control.json")
    used = [m for m in raw.messages(ControlMsg) if m.percept_seq is not None]
    assert len(used) > 20


def test_sigterm_to_pug_run_stops_every_child(tmp_path: Path) -> None:
    import os
    import re
    import signal

    proc = subprocess.Popen(
        [*PUG, "run", "--out", str(tmp_path), "--timeout", "60"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    assert proc.stdout is not None
    pids: dict[str, int] = {}
    try:
        for line in proc.stdout:  # bounded: pug run prints a line a second and ends by its timeout
            m = re.search(r"started (\w+) \(pid (\d+)\)", line)
            if m:
                pids[m.group(1)] = int(m.group(2))
            if "sim" in pids and line.lstrip().startswith("t "):  # the world is running
                break
        assert set(pids) == {"logger", "agent", "sim"}
        proc.send_signal(signal.SIGTERM)  # pug run's own PID
        rest = proc.communicate(timeout=30)[0]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert proc.returncode == 128 + signal.SIGTERM, rest  # stopped by a signal, before arrival
    assert "interrupted by SIGTERM, NOT reached" in rest
    for pid in pids.values():
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)  # gone (pug run waited for it), not merely signalled
    for name in ("sim", "agent", "logger"):
        assert "Traceback" not in (tmp_path / f"{name}.txt").read_text()
    stats = subprocess.run([*PUG, "log", "stats", str(tmp_path / "run.mcap")], capture_output=True, text=True)
    assert stats.returncode == 0 and "pug/R1/percepts" in stats.stdout, stats.stdout + stats.stderr


def test_a_child_that_fails_is_reported_and_the_others_stopped(tmp_path: Path) -> None:
    proc = subprocess.run(
        [*PUG, "run", "--json", "--out", str(tmp_path), "--timeout", "30", "--agent-arg=--no-such-flag"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 1
    result = json.loads(proc.stdout)
    validate(result, "cli/run.json")
    assert result["reached"] is False
    assert "agent" in result["error"] and "did not start" in result["error"]
    assert "--no-such-flag" in proc.stderr  # the agent's own complaint, from its output file
    assert result["exit_codes"]["logger"] == 0


def test_pug_run_with_another_world_and_explicit_knowledge(tmp_path: Path) -> None:
    world = tmp_path / "straight.world.lisp"
    world.write_text(
        "(world (robot ^id R7 ^x 0 ^y 0 ^heading 90 ^radius 0.15)\n"
        "       (object ^id T1 ^type target ^x 0 ^y 2 ^radius 0.3))\n"
    )
    flags = ["--json", "--no-log", "--out", str(tmp_path / "out"), "--timeout", "40", "--world", str(world)]
    proc = subprocess.run(
        [*PUG, "run", *flags, "--knowledge", str(ROOT / "knowledge" / "robot2d")],
        capture_output=True,
        text=True,
        timeout=80,
        check=False,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    result = json.loads(proc.stdout)
    validate(result, "cli/run.json")
    assert result["targets"] == ["T1"] and result["arrived"] == ["T1"]
    assert result["log"] is None and set(result["exit_codes"]) == {"sim", "agent"}
