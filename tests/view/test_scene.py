"""The view's conversion: what each pug message draws, decoded as Foxglove decodes it."""

from __future__ import annotations

import itertools
import json
import math
from typing import Any

import jsonschema
import pytest

from pug_agent.transport.codec import EntityMsg, WorldMsg
from pug_agent.view.scene import GREEN, GREY, NAMES, RED, SCENE_PERIOD, SceneView, channels, topic
from tests.transport.test_codec import PUB

from .scenes import DECODERS, event, figure1, moved, planned, wire, world

SCENE = topic("R1", "scene")


def decoded(view: SceneView, outputs: list[Any], name: str) -> list[Any]:
    """The messages of channel ``name`` among ``outputs``, decoded with the channel's own schema."""
    ch = next(c for c in channels(view.robot) if c.topic == topic(view.robot, name))
    out = []
    for o in outputs:
        if o.topic != ch.topic:
            continue
        if ch.encoding == "json":
            msg = json.loads(o.data)
            jsonschema.validate(msg, json.loads(ch.schema))
            out.append(msg)
        else:
            out.append(DECODERS[ch.schema_name](o.data))
    return out


def entities(update: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {e["id"]: e for e in update.get("entities", [])}


def xy(p: dict[str, Any]) -> tuple[float, float]:
    pos = p.get("position", {})
    return pos.get("x", 0.0), pos.get("y", 0.0)


def rgb(colour: dict[str, Any]) -> tuple[float, float, float]:
    return (colour.get("r", 0.0), colour.get("g", 0.0), colour.get("b", 0.0))


def test_channels_have_foxglove_schemas() -> None:
    chans = {c.topic.rsplit("/", 1)[-1]: c for c in channels("R1")}
    assert list(chans) == list(NAMES)
    assert chans["scene"].schema_name == "foxglove.SceneUpdate" and chans["scene"].encoding == "protobuf"
    assert chans["tf"].schema_name == "foxglove.FrameTransforms"
    assert chans["log"].schema_name == "foxglove.Log"
    assert chans["beliefs"].encoding == "json" and chans["beliefs"].schema_encoding == "jsonschema"
    assert all(c.topic.startswith("/pug/R1/view/") for c in chans.values())


def test_the_world_draws_robot_objects_and_labels_beside_them() -> None:
    view = SceneView("R1")
    out = view.feed("world", world(0, 0.0))
    assert [o.topic.rsplit("/", 1)[-1] for o in out] == ["scene", "tf", "path"]
    (update,) = decoded(view, out, "scene")
    assert update["deletions"][0]["type"] == "ALL"  # each scene message is the whole picture
    ents = entities(update)
    assert set(ents) == {"robot/R1", "object/O1", "object/O2", "object/O3"}
    assert all(e["frame_id"] == "world" for e in ents.values())
    robot = ents["robot/R1"]
    assert xy(robot["cylinders"][0]["pose"]) == (0.0, 0.0)
    assert robot["cylinders"][0]["size"]["x"] == pytest.approx(0.3)  # its diameter
    assert robot["arrows"]  # its heading
    assert xy(ents["object/O2"]["cylinders"][0]["pose"]) == (4.0, 1.0)
    for e in ents.values():
        (disc,), (label,) = e["cylinders"], e["texts"]
        cx, cy = xy(disc["pose"])
        lx, ly = xy(label["pose"])
        assert label["text"] == e["id"].split("/")[1]
        assert math.hypot(lx - cx, ly - cy) > disc["size"]["x"] / 2  # beside its marker, not on it
    assert rgb(ents["object/O3"]["cylinders"][0]["color"]) == pytest.approx(GREEN)
    assert rgb(ents["object/O1"]["cylinders"][0]["color"]) == pytest.approx(GREY)
    (tf,) = decoded(view, out, "tf")
    assert tf["transforms"][0]["parent_frame_id"] == "world" and tf["transforms"][0]["child_frame_id"] == "R1"


def test_an_obstacle_turns_red_once_the_simulator_reports_a_collision() -> None:
    view = SceneView("R1")
    view.feed("world", world(0, 0.0))
    (log,) = decoded(
        view, view.feed("events", event("collision", {"object": "O1"}, "R1 collides with O1")), "log"
    )
    assert (
        log["level"] == "WARNING"
        and log["message"] == "collision: R1 collides with O1"
        and log["name"] == "sim"
    )
    ents = entities(decoded(view, view.feed("world", world(1, 0.02)), "scene")[0])  # drawn at once
    assert rgb(ents["object/O1"]["cylinders"][0]["color"]) == pytest.approx(RED)
    assert rgb(ents["object/O2"]["cylinders"][0]["color"]) == pytest.approx(GREY)
    # the simulator starting again is a new run: nothing is hit yet
    view.feed("world", world(2, 1.0))
    ents = entities(decoded(view, view.feed("world", world(3, 0.0)), "scene")[0])
    assert rgb(ents["object/O1"]["cylinders"][0]["color"]) == pytest.approx(GREY)


def test_the_scene_is_drawn_at_most_every_period_of_simulated_time() -> None:
    view = SceneView("R1")
    times = [0.0, 0.05, 0.1, 0.15, 0.2]
    scenes = [
        t for n, t in enumerate(times) if any(o.topic == SCENE for o in view.feed("world", world(n, t)))
    ]
    assert scenes == [0.0, 0.1, 0.2] and SCENE_PERIOD == 0.1


def test_the_observed_path_and_the_distance_from_the_predicted_one(robot_kb: Any) -> None:
    view = SceneView("R1")
    _, trajectory = planned(robot_kb, percept_seq=0)
    view.feed("world", world(0, 0.0))
    view.feed("trace", trajectory)
    state = figure1()
    for n in range(1, 6):  # the robot moves along +x, 0.3 m to the left of the plan (which goes along +x)
        out = view.feed("world", world(n, n * SCENE_PERIOD, moved(state, 0.2 * n, 0.3, 0.0)))
    (update,) = decoded(view, out, "scene")
    line = entities(update)["observed"]["lines"][0]["points"]
    assert [(p.get("x", 0.0), p.get("y", 0.0)) for p in line][-1] == pytest.approx((1.0, 0.3))
    assert len(line) == 6
    (path,) = decoded(view, out, "path")
    assert path["deviation"] == pytest.approx(0.3, abs=0.02) and path["plan_version"] == 1


def test_the_plan_is_placed_where_it_was_made(robot_kb: Any) -> None:
    """The trajectory is egocentric; the ground truth of the percepts it was made from places it."""
    view = SceneView("R1")
    view.feed(
        "world", world(7, 0.0, moved(figure1(), 1.0, 2.0, 90.0))
    )  # seq 7: the robot at (1, 2) facing +y
    view.feed("world", world(8, 0.02, moved(figure1(), -3.0, -3.0, 0.0)))  # where it is later: no matter
    _, trajectory = planned(robot_kb, percept_seq=7)
    (update,) = decoded(view, view.feed("trace", trajectory), "plan")
    predicted = entities(update)["predicted"]
    points = [(p.get("x", 0.0), p.get("y", 0.0)) for p in predicted["lines"][0]["points"]]
    assert points[0] == pytest.approx((1.0, 2.0), abs=1e-6)
    end = points[-1]  # towards O3, 6 m ahead along +y, stopping within reach of it
    assert end[0] == pytest.approx(1.0, abs=0.05) and 6.5 < end[1] < 8.0
    assert all(b[1] >= a[1] - 1e-9 for a, b in itertools.pairwise(points))


def test_tables_of_beliefs_goals_intentions_and_controls() -> None:
    view = SceneView("R1")
    beliefs = wire(
        "beliefs",
        3,
        [
            ("belief", "robot-at", ("R1", "O3"), {"distance": 6.0, "veracity": 0.25, "utility": 0.0}),
            ("percepts", "sample", (), {"seq": 4.0, "count": 4.0}),
        ],
    )
    (table,) = decoded(view, view.feed("trace", beliefs), "beliefs")
    assert table == {
        "cycle": 3,
        "rows": [
            {"instance": "(robot-at R1 O3)", "veracity": 0.25, "utility": 0.0, "attributes": "distance=6"}
        ],
    }
    state = wire(
        "intentions",
        9,
        [
            ("intention", "move-to", ("R1", "O3"), {"applicable": 1.0, "activation": 0.75}),
            ("control", "robot", ("R1",), {"move-rate": 0.05, "turn-rate": -1.0}),
            ("goal", "robot-at", ("R1", "O3"), {"veracity": 0.25, "utility": 10.0}),
            ("cycle", "state", (), {"percept_seq": 4.0, "plan_version": 1.0, "utility": 0.0}),
        ],
    )
    out = view.feed("trace", state)
    assert decoded(view, out, "intentions")[0]["rows"] == [
        {"intention": "(move-to R1 O3)", "activation": 0.75, "applicable": True}
    ]
    assert decoded(view, out, "goals")[0]["rows"] == [
        {"instance": "(robot-at R1 O3)", "veracity": 0.25, "utility": 10.0}
    ]
    controls = decoded(view, out, "controls")[0]
    assert controls["stale"] is False and controls["rows"] == [
        {"entity": "(robot R1)", "control": "move-rate", "value": 0.05},
        {"entity": "(robot R1)", "control": "turn-rate", "value": -1.0},
    ]
    stale = wire(
        "intentions", 10, [("control", "robot", ("R1",), {"move-rate": 0.0}), ("stale", "percepts", (), {})]
    )
    assert decoded(view, view.feed("trace", stale), "controls")[0]["stale"] is True


def test_what_cannot_be_drawn_is_counted_not_raised(robot_kb: Any) -> None:
    view = SceneView("R1")
    assert view.feed("trace", wire("plans", 1, [("plan-step", "move-to", ("R1", "O3"), {})])) == []
    # a trajectory before any ground truth, or one that sees a single object, places nothing
    _, trajectory = planned(robot_kb)
    assert view.feed("trace", trajectory) == [] and view.unplaced == 1
    view.feed("world", world(0, 0.0))
    lonely = wire(
        "trajectory",
        2,
        [
            ("simulated", "object", ("O1",), {"step": float(k), "distance": 2.0 - k, "angle": 0.0})
            for k in range(3)
        ],
    )
    assert view.feed("trace", lonely) == [] and view.unplaced == 2
    # a world without a robot, or whose entities have no place, still draws what it can
    odd = WorldMsg(
        5, 0.0, 9.0, (EntityMsg("object", "O9", {"x": 1.0, "y": 1.0}), EntityMsg("thing", "T", {})),
        publisher=PUB,
    )
    (update,) = decoded(view, view.feed("world", odd), "scene")
    assert set(entities(update)) == {"object/O9"}
    assert view.feed("percepts", odd) == []


def test_the_observed_path_stays_bounded() -> None:
    from pug_agent.view.scene import OBSERVED_MAX

    view = SceneView("R1")
    for n in range(3 * OBSERVED_MAX):  # a long run: 0.1 m a step along +x (drawn every 100 steps)
        robot = EntityMsg("robot", "R1", {"x": 0.1 * n, "y": 0.0, "heading": 0.0, "radius": 0.2})
        view.feed("world", WorldMsg(n, 0.0, n * 0.001, (robot,), publisher=PUB))
    assert len(view.observed) <= OBSERVED_MAX
    assert view.observed[0] == (0.0, 0.0) and view.observed[-1][0] == pytest.approx(
        0.1 * (3 * OBSERVED_MAX - 1)
    )
    xs = [p[0] for p in view.observed]
    assert xs == sorted(xs)  # thinned, never reordered
