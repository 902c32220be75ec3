"""``pug log`` records the view's channels: a recorded run opens in Foxglove's 3D panel as it looked live."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

from pug_agent.logger import McapLog
from pug_agent.transport.codec import encode
from pug_agent.transport.counters import Counters
from pug_agent.transport.topics import Topics
from pug_agent.view.scene import NAMES, SceneView, topic

from .foxglove_client import protobuf_decoder
from .scenes import event, figure1, moved, planned, world

T = Topics("R1")


def test_a_recorded_mcap_holds_the_scene_channels(tmp_path: Path, robot_kb: Any) -> None:
    path = tmp_path / "run.mcap"
    log = McapLog(path, "R1")
    live = SceneView("R1")  # what `pug view` would have served for the same messages
    served: list[tuple[str, bytes]] = []
    _, trajectory = planned(robot_kb, percept_seq=0)
    msgs = [("world", T.world, world(n, n * 0.1, moved(figure1(), 0.1 * n, 0.0, 0.0))) for n in range(5)]
    msgs.insert(1, ("trace", T.trace("trajectory"), trajectory))
    msgs.append(("events", T.events, event("collision", {"object": "O1"})))
    counters = Counters()
    ns = time.time_ns()
    for n, (kind, key, msg) in enumerate(msgs):
        log.sample(key, encode(msg), ns + n, counters)
        served += [(o.topic, o.data) for o in live.feed(kind, msg)]
    log.close()
    assert counters.get(T.world).accepted == 5

    recorded: list[tuple[str, bytes]] = []
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        by_topic = {c.topic: c for c in summary.channels.values()}
        for name in NAMES:  # every view channel is in the file, with Foxglove's schema
            assert topic("R1", name) in by_topic
        scene_channel = by_topic[topic("R1", "scene")]
        scene_schema = summary.schemas[scene_channel.schema_id]
        assert scene_schema.name == "foxglove.SceneUpdate" and scene_schema.encoding == "protobuf"
        assert scene_channel.message_encoding == "protobuf"
        decode = protobuf_decoder(scene_schema.name, scene_schema.data)  # as Foxglove reads it
        scenes = []
        for _, channel, message in reader.iter_messages():
            if channel.topic.startswith("/pug/R1/view/"):
                recorded.append((channel.topic, message.data))
            if channel.topic == scene_channel.topic:
                scenes.append(decode(message.data))
    assert recorded == served  # the same bytes live and logged
    assert len(scenes) == 5
    ids = {e["id"] for e in scenes[-1]["entities"]}
    assert {"robot/R1", "object/O1", "object/O2", "object/O3", "observed"} <= ids
    topics = {t for t, _ in recorded}
    assert {topic("R1", n) for n in ("scene", "plan", "tf", "path", "log")} <= topics
