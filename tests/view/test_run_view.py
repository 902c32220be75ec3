"""``pug run --view``: Figure 1 watched live in Foxglove's protocol, and the same scene in the run's log."""

from __future__ import annotations

import json
import os
import queue
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

from pug_agent.transport.session import free_tcp_port
from pug_agent.view.scene import NAMES, topic

from .foxglove_client import FoxgloveClient, protobuf_decoder

DEADLINE = 60.0


def _lines(stream: Any, into: queue.Queue[str]) -> None:
    for line in stream:
        into.put(line)


def _robot_x(scene: dict[str, Any]) -> float:
    robot = next(e for e in scene["entities"] if e["id"] == "robot/R1")
    return float(robot["cylinders"][0]["pose"]["position"].get("x", 0.0))


def test_pug_run_view_waits_for_foxglove_and_shows_the_run(tmp_path: Path) -> None:
    port = free_tcp_port()
    # in lockstep, so that arriving without collision does not depend on the machine's load
    argv = [sys.executable, "-m", "pug_agent.cli", "run", "--view", "--view-port", str(port), "--json",
            "--lockstep", "--out", str(tmp_path), "--timeout", "45"]  # fmt: skip
    proc = subprocess.Popen(
        argv,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    try:
        err: queue.Queue[str] = queue.Queue()
        threading.Thread(target=_lines, args=(proc.stderr, err), daemon=True).start()
        end = time.monotonic() + DEADLINE
        said = ""
        while f"ws://127.0.0.1:{port}" not in said:  # it says where it serves once it does
            said = err.get(timeout=max(0.01, end - time.monotonic()))
        assert "waiting for Foxglove" in said
        assert not list(tmp_path.glob("*.txt"))  # no process starts before a client is there
        with FoxgloveClient("127.0.0.1", port) as client:
            client.advertised({topic("R1", n) for n in NAMES})
            for name in ("scene", "plan"):
                client.subscribe(topic("R1", name))
            first = client.wait_for(topic("R1", "scene"), lambda m: True)
            assert _robot_x(first) < 0.5  # seen from the start
            plan = client.wait_for(topic("R1", "plan"), lambda m: True)
            assert len(plan["entities"][0]["lines"][0]["points"]) > 10
            later = client.wait_for(topic("R1", "scene"), lambda m: _robot_x(m) > 2.0, deadline=DEADLINE)
            assert {"robot/R1", "object/O3", "observed"} <= {e["id"] for e in later["entities"]}
        out, _ = proc.communicate(timeout=DEADLINE)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10.0)
    assert proc.returncode == 0, out
    result = json.loads(out)
    assert result["reached"] is True and result["collisions"] == []
    counts: dict[str, int] = {}
    with open(result["log"], "rb") as f:  # the run's log holds the scene as it was served
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == topic("R1", "scene"):
                assert schema is not None and schema.name == "foxglove.SceneUpdate"
                scene = protobuf_decoder(schema.name, schema.data)(message.data)
    assert counts[topic("R1", "scene")] > 10 and counts[topic("R1", "plan")] >= 1
    assert counts[topic("R1", "beliefs")] >= 1 and counts[topic("R1", "controls")] >= 1
    assert _robot_x(scene) > 5.0  # the last scene of the log: the robot at O3
