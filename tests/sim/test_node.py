"""The simulator node over loopback Zenoh: controls applied, bad ones counted, zeroed after the timeout."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from typing import Any

import msgpack
import pytest
import zenoh

from pug_agent.transport.codec import ControlMsg, EventMsg, PerceptsMsg, WorldMsg, encode
from pug_agent.transport.order import new_publisher_id
from pug_agent.transport.session import endpoint, free_tcp_port, loopback_config, wait_matched
from pug_agent.transport.topics import Topics
from pug_sim.node import SimNode, SimOptions
from pug_sim.world import load_world

from .. import routes
from ..transport.loopback import Collector
from .test_world import FIGURE1

T = Topics("R1")
PUB = "test-0123456789abcdef"  # the test's publisher id


@pytest.fixture
def sim() -> Iterator[tuple[zenoh.Session, SimNode]]:
    port = free_tcp_port()
    stop = threading.Event()
    with (
        zenoh.open(loopback_config([endpoint(port)], [])) as sim_session,
        zenoh.open(loopback_config([], [endpoint(port)])) as test_session,
    ):
        node = SimNode(sim_session, load_world(FIGURE1), SimOptions(rate=100.0, control_timeout=0.3))
        thread = threading.Thread(target=node.run, args=(stop,), daemon=True)
        thread.start()
        try:
            yield test_session, node
        finally:
            stop.set()
            thread.join(5.0)
            assert not thread.is_alive()


def _kinds(c: Collector) -> list[str]:
    return [e.kind for e in c.messages(EventMsg)]


def test_controls_move_the_robot_then_time_out(sim: tuple[zenoh.Session, SimNode]) -> None:
    session, node = sim
    events = Collector(session, T.events)
    percepts = Collector(session, T.percepts)
    world = Collector(session, T.world)
    pub = session.declare_publisher(T.control)
    assert wait_matched(pub)
    assert percepts.wait_for(lambda c: len(c.messages(PerceptsMsg)) > 3)

    # valid controls, interleaved with garbage the node must count and drop
    bad = [
        b"\x93\x01",  # truncated
        msgpack.packb({"schema": "pug.control", "version": 1, "seq": 0, "stamp": 1.0, "robot": "R1",
                       "controls": {"move-rate": float("nan")}}),
        encode(ControlMsg(0, time.time(), "R2", {"move-rate": 1.0}, publisher=PUB)),  # another robot's
    ]  # fmt: skip
    for i in range(10):
        good = ControlMsg(i, time.time(), "R1", {"move-rate": 0.01, "turn-rate": 0.0}, publisher=PUB)
        pub.put(encode(good))
        pub.put(bad[i % len(bad)])
    assert events.wait_for(lambda c: "control-resumed" in _kinds(c))
    assert world.wait_for(lambda c: any(w.items[0].attributes["x"] > 0 for w in c.messages(WorldMsg)))

    # no more controls: once the last one is older than the timeout (0.3 s), the robot stops and an
    # event says so, with the age the simulator measured on its own clock
    assert events.wait_for(lambda c: "control-timeout" in _kinds(c))
    timeout = next(e for e in events.messages(EventMsg) if e.kind == "control-timeout")
    assert timeout.data["timeout"] == 0.3
    assert float(timeout.data["age"]) > 0.3
    n = len(percepts.messages(PerceptsMsg))
    assert percepts.wait_for(lambda c: len(c.messages(PerceptsMsg)) > n + 2)
    latest = percepts.messages(PerceptsMsg)[-1].entities()[0]
    assert latest.type == "robot" and latest.attrs["move-rate"] == 0.0

    count = node.counters.get(T.control)
    assert (count.accepted, count.rejected) == (10, 10)
    assert "not msgpack" in count.last_reject  # the last one sent was truncated

    # the status queryable
    status = routes.status(session, "R1", "sim")
    assert status.process == "sim"
    assert status.counters[T.control].rejected == 10
    assert status.loops["step"]["runs"] > 0


def test_controls_beyond_the_robots_limits_are_clamped_counted_and_noted(
    sim: tuple[zenoh.Session, SimNode],
) -> None:
    # Figure 1's world: (limits ^move-rate (-0.2 0.2) ^turn-rate (-6 6))
    session, node = sim
    events = Collector(session, T.events)
    world = Collector(session, T.world)
    pub = session.declare_publisher(T.control)
    assert wait_matched(pub)
    sent = [(0.5, 22.5), (0.1, -30.0), (-0.4, 3.0), (0.1, 2.0)]  # three beyond, the last within
    seq = 0

    def robot(w: WorldMsg) -> dict[str, Any]:
        return next(dict(e.attributes) for e in w.items if e.type == "robot")

    for move, turn in sent:
        for _ in range(3):  # the node applies the latest control on each tick: send until it has
            pub.put(encode(ControlMsg(seq, time.time(), "R1", {"move-rate": move, "turn-rate": turn},
                                      publisher=PUB)))  # fmt: skip
            seq += 1
        want = (min(max(move, -0.2), 0.2), min(max(turn, -6.0), 6.0))

        def seen(c: Collector, want: tuple[float, float] = want) -> bool:
            return any((robot(w)["move-rate"], robot(w)["turn-rate"]) == want for w in c.messages(WorldMsg))

        assert world.wait_for(seen)
    applied = [robot(w) for w in world.messages(WorldMsg)]
    assert all(-0.2 <= r["move-rate"] <= 0.2 and -6.0 <= r["turn-rate"] <= 6.0 for r in applied)
    assert events.wait_for(lambda c: "control-unclamped" in _kinds(c))
    # noted when clamping starts and when it stops (once each, unless a control timeout came between)
    kinds = [k for k in _kinds(events) if k in ("control-clamped", "control-unclamped")]
    assert kinds[:2] == ["control-clamped", "control-unclamped"] and len(kinds) % 2 == 0
    first = next(e for e in events.messages(EventMsg) if e.kind == "control-clamped")
    assert (first.data["turn-rate"], first.data["applied-turn-rate"]) == (22.5, 6.0)
    assert (first.data["move-rate"], first.data["applied-move-rate"]) == (0.5, 0.2)
    # each tick that applied a clamped control is counted: each of the three was applied at least once
    status = routes.status(session, "R1", "sim")
    assert status.values["clamped_controls"] == node.env.clamped >= 3


def test_liveliness_token(sim: tuple[zenoh.Session, SimNode]) -> None:
    session, _ = sim
    routes.token(session, T.alive_all)
    keys = [str(r.ok.key_expr) for r in session.liveliness().get(T.alive_all, timeout=5.0) if r.ok]
    assert keys == [T.alive("sim")]


def test_cli_runs_and_stops(capsys: pytest.CaptureFixture[str]) -> None:
    from pug_agent.cli import main

    port = free_tcp_port()
    argv = [
        "sim",
        "--rate",
        "100",
        "--max-time",
        "0.2",
        "--listen",
        endpoint(port),
        "--no-multicast-scouting",
    ]
    assert main(argv) == 0


def test_cli_bad_world(tmp_path: object, capsys: pytest.CaptureFixture[str]) -> None:
    from pathlib import Path

    from pug_agent.cli import main

    bad = Path(str(tmp_path)) / "bad.world.lisp"
    bad.write_text("(world (robot ^id R1 ^x 0))\n")
    assert main(["sim", "--world", str(bad), "--no-multicast-scouting"]) == 2
    assert "bad.world.lisp:1:8: error: robot: missing ^heading" in capsys.readouterr().err


def test_cli_robot_renames_the_robot_and_its_topics() -> None:
    from pug_agent.cli import main

    port = free_tcp_port()
    argv = ["sim", "--robot", "R2", "--rate", "100", "--max-time", "3", "--listen", endpoint(port),
            "--no-multicast-scouting"]  # fmt: skip
    rc: list[int] = []
    thread = threading.Thread(target=lambda: rc.append(main(argv)), daemon=True)
    with zenoh.open(loopback_config([], [endpoint(port)])) as session:
        r1 = Collector(session, "pug/R1/**")
        r2 = Collector(session, "pug/R2/percepts", robot="R2")
        thread.start()
        assert r2.wait_for(lambda c: len(c.messages(PerceptsMsg)) > 0)
        robot = r2.messages(PerceptsMsg)[0].entities()[0]
        assert (robot.type, robot.id) == ("robot", "R2")
        thread.join(10.0)
    assert rc == [0] and r1.raw == []


def test_replayed_old_and_far_stamped_controls_are_dropped_and_a_restart_is_accepted(
    sim: tuple[zenoh.Session, SimNode],
) -> None:
    session, node = sim
    percepts = Collector(session, T.percepts)
    pub = session.declare_publisher(T.control, congestion_control=zenoh.CongestionControl.BLOCK)
    assert wait_matched(pub)
    first, restarted = new_publisher_id("agent"), new_publisher_id("agent")

    def control(seq: int, publisher: str, move: float, stamp_offset: float = 0.0) -> bytes:
        stamp = time.time() + stamp_offset
        values = {"move-rate": move, "turn-rate": 0.0}
        return encode(ControlMsg(seq, stamp, "R1", values, publisher=publisher))

    def moving_at(move: float) -> bool:
        return percepts.wait_for(lambda c: moving_at_any(c, move))

    pub.put(control(10, first, 0.01))
    for payload in (
        control(10, first, 0.05),  # a replay
        control(4, first, 0.05),  # an older one, after a newer
        control(11, first, 0.05, -3600.0),  # stamped an hour ago
        control(12, first, 0.05, 86400.0),  # stamped a day ahead
    ):
        pub.put(payload)
    assert node.counters.wait(T.control, accepted=1, rejected=4)
    assert moving_at(0.01)
    pub.put(control(0, restarted, 0.02))  # the agent restarted: a new id, seq from 0
    assert node.counters.wait(T.control, accepted=2)
    assert moving_at(0.02)
    assert not moving_at_any(percepts, 0.05)
    count = node.counters.get(T.control)
    assert (count.accepted, count.rejected, count.restarts) == (2, 4, 1)
    assert count.reasons == {"stale": 2, "stamp-old": 1, "stamp-future": 1}
    status = routes.status(session, "R1", "sim")
    assert status.counters[T.control] == count


def moving_at_any(c: Collector, move: float) -> bool:
    return any(m.entities()[0].attrs["move-rate"] == pytest.approx(move) for m in c.messages(PerceptsMsg))


# --------------------------------------------------------------------------- supervision


def _run_sim(node: SimNode, stop: threading.Event) -> tuple[threading.Thread, list[int]]:
    rc: list[int] = []
    thread = threading.Thread(target=lambda: rc.append(node.run(stop)), daemon=True)
    thread.start()
    return thread, rc


def test_a_step_that_raises_is_counted_and_the_simulator_goes_on() -> None:
    port = free_tcp_port()
    stop = threading.Event()
    with (
        zenoh.open(loopback_config([endpoint(port)], [])) as sim_session,
        zenoh.open(loopback_config([], [endpoint(port)])) as test_session,
    ):
        node = SimNode(sim_session, load_world(FIGURE1), SimOptions(rate=100.0))
        real_step = node.env.step
        calls = [0]

        def flaky_step(control: object) -> object:
            calls[0] += 1
            if calls[0] % 10 == 3:
                raise RuntimeError(f"step bug {calls[0]}")
            return real_step(control)  # type: ignore[arg-type]

        node.env.step = flaky_step  # type: ignore[assignment,method-assign]  # fails one tick in ten
        percepts = Collector(test_session, T.percepts)
        thread, rc = _run_sim(node, stop)
        try:
            assert percepts.wait_for(lambda c: len(c.messages(PerceptsMsg)) > 30)
            status = node.status()
            assert status.health["step"].errors >= 2 and status.health["step"].state in ("ok", "failing")
            assert status.health["step"].last_error.startswith("RuntimeError: step bug")
            assert status.health["on-control"].errors == 0
            assert node.failure is None and thread.is_alive()
        finally:
            stop.set()
            thread.join(5.0)
        assert rc == [0]


def test_a_simulator_that_cannot_go_on_withdraws_its_token_and_returns_3() -> None:
    from pug_agent.runtime.supervise import EXIT_FAILED

    port = free_tcp_port()
    stop = threading.Event()
    with (
        zenoh.open(loopback_config([endpoint(port)], [])) as sim_session,
        zenoh.open(loopback_config([], [endpoint(port)])) as test_session,
    ):
        node = SimNode(sim_session, load_world(FIGURE1), SimOptions(rate=100.0), fatal_after=0.3)
        broken = [False]
        real_step = node.env.step

        def step(control: object) -> object:
            if broken[0]:
                raise RuntimeError("the world is gone")
            return real_step(control)  # type: ignore[arg-type]

        node.env.step = step  # type: ignore[assignment,method-assign]
        seen: list[str] = []
        cond = threading.Condition()

        def on_alive(sample: zenoh.Sample) -> None:
            with cond:
                seen.append("put" if sample.kind == zenoh.SampleKind.PUT else "delete")
                cond.notify_all()

        sub = test_session.liveliness().declare_subscriber(T.alive("sim"), on_alive, history=True)
        events = Collector(test_session, T.events)
        thread, rc = _run_sim(node, stop)
        try:
            with cond:
                assert cond.wait_for(lambda: "put" in seen, timeout=10.0)
            broken[0] = True
            with cond:
                assert cond.wait_for(lambda: "delete" in seen, timeout=10.0)
            thread.join(10.0)
            assert rc == [EXIT_FAILED] and seen == ["put", "delete"]
            assert node.failure is not None and "step has failed on every run" in node.failure
            assert events.wait_for(lambda c: "failed" in _kinds(c))
            assert node.status().health["step"].state == "failed"
        finally:
            stop.set()
            thread.join(5.0)
            sub.undeclare()


def test_a_control_handler_that_raises_is_counted_and_the_next_control_applies(
    sim: tuple[zenoh.Session, SimNode], monkeypatch: pytest.MonkeyPatch
) -> None:
    session, node = sim
    real = node.counters.decode
    calls = [0]

    def flaky(*args: Any, **kwargs: Any) -> object:
        calls[0] += 1
        if calls[0] == 1:
            raise RecursionError("maximum recursion depth exceeded")  # what hostile nesting once did
        return real(*args, **kwargs)

    monkeypatch.setattr(node.counters, "decode", flaky)  # a bug inside the handler, on the first sample
    pub = session.declare_publisher(T.control)
    assert wait_matched(pub)
    events = Collector(session, T.events)
    for i in range(2):
        values = {"move-rate": 0.01, "turn-rate": 0.0}
        pub.put(encode(ControlMsg(i, time.time(), "R1", values, publisher=PUB)))
    assert events.wait_for(lambda c: "control-resumed" in _kinds(c))
    health = node.status().health["on-control"]
    assert health.errors == 1 and health.last_error.startswith("RecursionError")
    assert node.counters.get(T.control).accepted == 1


# --------------------------------------------------------------------------- lockstep


@pytest.fixture
def lockstep() -> Iterator[tuple[zenoh.Session, SimNode]]:
    port = free_tcp_port()
    stop = threading.Event()
    with (
        zenoh.open(loopback_config([endpoint(port)], [])) as sim_session,
        zenoh.open(loopback_config([], [endpoint(port)])) as test_session,
    ):
        options = SimOptions(rate=50.0, lockstep=True, lockstep_timeout=0.5)
        node = SimNode(sim_session, load_world(FIGURE1), options)
        thread = threading.Thread(target=node.run, args=(stop,), daemon=True)
        thread.start()
        try:
            yield test_session, node
        finally:
            stop.set()
            thread.join(5.0)
            assert not thread.is_alive()


def test_in_lockstep_the_world_waits_for_the_agent_and_ticks_on_each_answer(
    lockstep: tuple[zenoh.Session, SimNode],
) -> None:
    session, node = lockstep
    percepts = Collector(session, T.percepts)
    world = Collector(session, T.world)
    pub = routes.matched(session.declare_publisher(T.control))
    waiting = routes.status(session, "R1", "sim", until=lambda s: s.values["controls"] == "awaiting-agent")
    assert waiting.values["sim_time"] == 0.0 and not percepts.raw  # no agent: nothing happens yet
    token = session.liveliness().declare_token(T.alive("agent"))  # the agent is there
    try:
        answered = 0
        for seq in range(25):  # an agent that answers each sample: a tick each, and time moves by dt
            assert percepts.wait_for(lambda c, seq=seq: any(m.seq == seq for m in c.messages(PerceptsMsg)))
            sample = next(m for m in percepts.messages(PerceptsMsg) if m.seq == seq)
            assert sample.time == pytest.approx(seq * 0.02)
            pub.put(encode(ControlMsg(seq, time.time(), "R1", {"move-rate": 0.01}, seq, publisher=PUB)))
            answered += 1
        assert percepts.wait_for(lambda c: len(c.messages(PerceptsMsg)) == answered + 1)
        assert world.wait_for(lambda c: len(c.messages(WorldMsg)) == answered + 1)
        assert node.lockstep_timeouts == 0  # one tick per answer: the world times below
        times = [m.time for m in world.messages(WorldMsg)]
        assert times == pytest.approx([k * 0.02 for k in range(answered + 1)])
        x = [float(m.items[0].attributes["x"]) for m in world.messages(WorldMsg)]
        assert x[-1] == pytest.approx(answered * 0.01 * 20 * 0.02)  # move-rate per agent cycle, 20 Hz
        # an answer for an older sample does not count: the world waits, then steps with zero controls
        events = Collector(session, T.events)
        pub.put(encode(ControlMsg(99, time.time(), "R1", {"move-rate": 1.0}, 3, publisher=PUB)))
        assert events.wait_for(lambda c: "control-timeout" in _kinds(c))
        timeout = next(e for e in events.messages(EventMsg) if e.kind == "control-timeout")
        assert timeout.data["time"] == pytest.approx(answered * 0.02)  # said before the tick
        assert world.wait_for(lambda c: len(c.messages(WorldMsg)) >= answered + 2)
        assert node.lockstep_timeouts >= 1
        assert float(world.messages(WorldMsg)[answered + 1].items[0].attributes["x"]) == pytest.approx(x[-1])
    finally:
        token.undeclare()


def test_a_fault_on_its_topic_pushes_or_teleports_the_robot_and_a_bad_one_is_refused(
    sim: tuple[zenoh.Session, SimNode],
) -> None:
    from pug_sim.faults import Fault, send

    session, node = sim
    events = Collector(session, T.events)
    world = Collector(session, T.world)
    assert world.wait_for(lambda c: len(c.messages(WorldMsg)) > 2)
    text = send(session, "R1", Fault("push", {"dx": -0.5, "dy": 1.25, "dheading": 30.0}))
    assert text is not None and "R1 pushed (push dx -0.5 dy 1.25 dheading 30)" in text
    assert events.wait_for(lambda c: "pushed" in _kinds(c))  # the reply may come before the event
    pushed = next(e for e in events.messages(EventMsg) if e.kind == "pushed")
    first = int(pushed.data["percept_seq"])

    def pose(m: WorldMsg) -> tuple[float, float, float]:
        r = m.items[0].attributes
        return (float(r["x"]), float(r["y"]), float(r["heading"]))

    assert world.wait_for(lambda c: c.messages(WorldMsg)[-1].seq >= first)
    after = next(m for m in world.messages(WorldMsg) if m.seq >= first)  # at rest: no control came
    assert pose(after) == pytest.approx((-0.5, 1.25, 30.0))
    assert send(session, "R1", Fault("teleport", {"x": 3.0, "heading": -90.0})) is not None
    assert world.wait_for(lambda c: pose(c.messages(WorldMsg)[-1]) == pytest.approx((3.0, 1.25, -90.0)))

    # an event that is no fault is a counted refusal, never a move
    pub = session.declare_publisher(T.fault)
    assert wait_matched(pub)
    for kind, data in (("push", {"dz": 1.0}), ("collision", {}), ("teleport", {"x": "far"})):
        pub.put(
            encode(EventMsg(len(kind), time.time(), kind, "test", "", data, publisher=new_publisher_id("t")))
        )
    assert node.counters.wait(T.fault, rejected=3)
    count = node.counters.get(T.fault)
    assert (count.accepted, count.rejected) == (2, 3) and count.reasons == {"refused": 3}
    assert "not a fault" in count.last_reject
    assert pose(world.messages(WorldMsg)[-1]) == pytest.approx((3.0, 1.25, -90.0))
