"""``pug view`` serves Foxglove's WebSocket protocol: a client sees the channels and decodes the scene."""

from __future__ import annotations

import base64
import os
import subprocess
import sys
from collections.abc import Iterator
from typing import Any

import pytest
import zenoh

from pug_agent.transport.codec import encode
from pug_agent.transport.session import endpoint, free_tcp_port, loopback_config
from pug_agent.transport.topics import Topics
from pug_agent.view.scene import SceneView, channels, topic

from .. import routes
from .foxglove_client import FoxgloveClient
from .scenes import planned, world

T = Topics("R1")


@pytest.fixture
def view() -> Iterator[tuple[zenoh.Session, int]]:
    """A `pug view` process connected to this test's Zenoh session; (the session, its WebSocket port)."""
    zport, wport = free_tcp_port(), free_tcp_port()
    with zenoh.open(loopback_config([endpoint(zport)], [])) as session:
        argv = [sys.executable, "-m", "pug_agent.cli", "view", "--robot", "R1", "--port", str(wport),
                "--connect", endpoint(zport), "--no-multicast-scouting"]  # fmt: skip
        proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                env={**os.environ, "PYTHONUNBUFFERED": "1"})  # fmt: skip
        try:
            routes.token(session, T.alive("view"))  # it serves before it declares its token
            yield session, wport
        finally:
            proc.terminate()
            code = proc.wait(20.0)
        assert code == 0  # SIGTERM stops it cleanly


def test_pug_view_serves_the_scene_to_a_websocket_client(
    view: tuple[zenoh.Session, int], robot_kb: Any
) -> None:
    session, port = view
    with FoxgloveClient("127.0.0.1", port) as client:
        assert client.server_info.get("name", "pug R1") == "pug R1"
        wanted = {c.topic: c for c in channels("R1")}
        advertised = client.advertised(set(wanted))
        for t, c in wanted.items():
            a = advertised[t]
            assert (a["schemaName"], a["encoding"], a["schemaEncoding"]) == (
                c.schema_name,
                c.encoding,
                c.schema_encoding,
            )
            got = base64.b64decode(a["schema"]) if c.encoding == "protobuf" else a["schema"].encode()
            assert got == c.schema
        for name in ("scene", "plan"):
            client.subscribe(topic("R1", name))
        routes.status(session, "R1", "view", until=lambda s: s.loops["draw"]["subscriptions"] >= 2)

        pub = routes.matched(session.declare_publisher(T.world))
        trace_pub = routes.matched(session.declare_publisher(T.trace("trajectory")))
        pub.put(b"\x81\xa6schema\xa8pug.nope")  # refused at the boundary, counted, never drawn
        first = world(0, 0.0)
        pub.put(encode(first))
        t, data, scene = client.next_message()
        assert t == topic("R1", "scene")
        # what is served is what the one conversion makes, byte for byte (what the logger records)
        assert data == SceneView("R1").feed("world", first)[0].data
        ids = {e["id"] for e in scene["entities"]}
        assert ids == {"robot/R1", "object/O1", "object/O2", "object/O3"}
        robot = next(e for e in scene["entities"] if e["id"] == "robot/R1")
        assert robot["frame_id"] == "world" and robot["texts"][0]["text"] == "R1"

        _, trajectory = planned(robot_kb, percept_seq=0)
        trace_pub.put(encode(trajectory))
        t, plan_bytes, plan = client.next_message()
        assert t == topic("R1", "plan")
        (predicted,) = plan["entities"]
        assert predicted["id"] == "predicted" and len(predicted["lines"][0]["points"]) > 10
        with FoxgloveClient("127.0.0.1", port) as late:  # comes after the plan: it is sent again
            late.advertised({topic("R1", "plan")})
            late.subscribe(topic("R1", "plan"))
            assert late.next_message()[:2] == (topic("R1", "plan"), plan_bytes)

        status = routes.status(session, "R1", "view", until=lambda s: s.counters[T.world].rejected >= 1)
        assert status.counters[T.world].accepted == 1


def test_pug_view_refuses_a_busy_port(
    view: tuple[zenoh.Session, int], capsys: pytest.CaptureFixture[str]
) -> None:
    from pug_agent.cli import main

    _, port = view
    assert main(["view", "--port", str(port), "--no-multicast-scouting", "--duration", "1"]) == 2
    assert f"error: cannot serve Foxglove on 127.0.0.1:{port}: " in capsys.readouterr().err
