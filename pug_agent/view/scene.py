"""Pug messages as Foxglove's: the one conversion that ``pug view`` serves and ``pug log`` records.

A view of one kind of domain, like ``pug plot``: the two-dimensional world that ``pug sim`` publishes on
``pug/<robot>/world``, where the entity of type ``robot`` has ``^x ^y ^heading ^radius`` and every other
entity with ``^x ^y`` is an object, drawn as a disc of its ``^radius`` and coloured by its ``^type``:
``target`` green, anything else grey, and red once the simulator has reported a collision with it
(``collision`` events on ``pug/<robot>/events``).  Metres, heading in degrees counter-clockwise from +x.

:class:`SceneView` takes decoded messages (:mod:`pug_agent.transport.codec`) one at a time and returns
the Foxglove messages they make, already encoded, each for one of the channels of :func:`channels`:

====================  ==========================  ==================================================
channel               schema                      what
====================  ==========================  ==================================================
``scene``             ``foxglove.SceneUpdate``    robot, heading, objects, labels, observed path
``plan``              ``foxglove.SceneUpdate``    the current plan's predicted path
``tf``                ``foxglove.FrameTransforms``  ``world`` to the robot's frame (named by its id)
``path``              ``pug.view.path`` (JSON)    plan version, the robot's distance from the
                                                  predicted path (``deviation``, metres)
``beliefs``           ``pug.view.beliefs``        rows: instance, veracity, utility, attributes
``goals``             ``pug.view.goals``          rows: instance, veracity, utility
``intentions``        ``pug.view.intentions``     rows: intention, activation, applicable
``controls``          ``pug.view.controls``       rows: entity, control, value
``log``               ``foxglove.Log``            every event, as a log line
====================  ==========================  ==================================================

Each channel is ``/pug/<robot>/view/<name>`` (the leading slash keeps them apart from Zenoh's key
expressions, which the logger's other channels are named by).  Every ``scene`` and ``plan`` message
deletes what its channel showed before and draws everything again, so the newest message alone is the
picture (what Foxglove shows after a seek in a recording).  The scene is drawn at most every
``SCENE_PERIOD`` simulated seconds, whatever the simulator's rate.

The predicted path comes from the agent's ``trace/trajectory``: the percepts its plan predicts, step by
step, egocentric.  The robot's poses along it are recovered from the objects it sees (as ``pug plot``
does) in the frame of the robot when it perceived what the plan was made from; the ground-truth pose
of that moment (the world message with the same ``seq`` as those percepts: ``pug sim`` numbers the two
together), or the newest one when that is no longer known, places them in the world.
"""

from __future__ import annotations

import itertools
import json
import math
from collections import OrderedDict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from foxglove.messages import (
    ArrowPrimitive,
    Color,
    CylinderPrimitive,
    FrameTransform,
    FrameTransforms,
    LinePrimitive,
    LinePrimitiveLineType,
    Log,
    LogLevel,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneEntityDeletion,
    SceneEntityDeletionType,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    Vector3,
)

from pug_agent.errors import PugError
from pug_agent.memory import Entity, EntityId
from pug_agent.planning.plot import world_poses
from pug_agent.transport.codec import EventMsg, TraceItem, TraceMsg, WorldMsg
from pug_agent.transport.topics import check_chunk

FRAME = "world"
ROBOT = "robot"  # the world's entity type that is the robot
TARGET = "target"  # an object's ^type drawn as a target
SCENE_PERIOD = 0.1  # simulated seconds between two scene messages at least
POSES_KEPT = 1024  # ground-truth poses remembered by seq, to place a plan where it was made
OBSERVED_MAX = 1000  # points of the observed path at most (beyond, its oldest half is thinned)
OBSERVED_STEP = 0.05  # metres the robot moves before the observed path gets a new point
DISC = 0.02  # metres: the height of the discs objects are drawn as
LABEL_GAP = 0.1  # metres between a disc's edge and its label
MIN_ARROW = 0.05  # metres: the heading arrow's scale for a robot of no (or a tiny) radius

BLUE = (0.122, 0.467, 0.706)  # tab:blue
ORANGE = (1.0, 0.498, 0.055)  # tab:orange
GREEN = (0.173, 0.627, 0.173)  # tab:green
RED = (0.839, 0.153, 0.157)  # matplotlib's tab:red, as in pug plot
GREY = (0.5, 0.5, 0.5)

WARNING_EVENTS = {"collision", "control-timeout", "stale-percepts", "plan-failing", "diverging", "diagnostic"}
ERROR_EVENTS = {"planner-error", "bad-control", "trajectory-error"}

Pose2 = tuple[float, float, float]  # x, y, heading in degrees


@dataclass(frozen=True)
class ViewChannel:
    """One channel of the view: its topic, schema and message encoding."""

    topic: str
    schema_name: str
    schema_encoding: str  # "protobuf" or "jsonschema"
    schema: bytes
    encoding: str  # "protobuf" or "json"


@dataclass(frozen=True)
class Output:
    """One message for channel ``topic``: its bytes, and the time it speaks of (UNIX nanoseconds)."""

    topic: str
    data: bytes
    stamp_ns: int


def _rows(title: str, row: dict[str, Any]) -> dict[str, Any]:
    return {
        "title": title,
        "type": "object",
        "properties": {
            "cycle": {"type": "integer", "description": "the agent level's cycle"},
            "stale": {"type": "boolean", "description": "the percepts were stale: zero controls"},
            "rows": {"type": "array", "items": {"type": "object", "properties": row}},
        },
    }


_NUM, _STR, _BOOL = {"type": "number"}, {"type": "string"}, {"type": "boolean"}
JSON_SCHEMAS: dict[str, dict[str, Any]] = {
    "path": {
        "title": "pug.view.path",
        "type": "object",
        "properties": {
            "time": {**_NUM, "description": "simulated seconds"},
            "plan_version": {"type": "integer"},
            "deviation": {**_NUM, "description": "metres from the robot to the predicted path"},
            "observed": {"type": "integer", "description": "points of the observed path"},
            "predicted": {"type": "integer", "description": "points of the predicted path"},
        },
    },
    "beliefs": _rows(
        "pug.view.beliefs", {"instance": _STR, "veracity": _NUM, "utility": _NUM, "attributes": _STR}
    ),
    "goals": _rows("pug.view.goals", {"instance": _STR, "veracity": _NUM, "utility": _NUM}),
    "intentions": _rows("pug.view.intentions", {"intention": _STR, "activation": _NUM, "applicable": _BOOL}),
    "controls": _rows("pug.view.controls", {"entity": _STR, "control": _STR, "value": _NUM}),
}
PROTOBUF: dict[str, Any] = {"scene": SceneUpdate, "plan": SceneUpdate, "tf": FrameTransforms, "log": Log}
NAMES = ("scene", "plan", "tf", "path", "beliefs", "goals", "intentions", "controls", "log")


def topic(robot: str, name: str) -> str:
    """The Foxglove topic of view channel ``name`` for ``robot``."""
    return f"/pug/{check_chunk(robot, 'a robot id')}/view/{name}"


def channels(robot: str) -> list[ViewChannel]:
    """Every channel of the view of ``robot``, in the order of :data:`NAMES`."""
    out = []
    for name in NAMES:
        if name in PROTOBUF:
            s = PROTOBUF[name].get_schema()
            out.append(ViewChannel(topic(robot, name), s.name, s.encoding, bytes(s.data), "protobuf"))
        else:
            schema = JSON_SCHEMAS[name]
            data = json.dumps(schema).encode()
            out.append(ViewChannel(topic(robot, name), schema["title"], "jsonschema", data, "json"))
    return out


# --------------------------------------------------------------------------- drawing


def _colour(rgb: tuple[float, float, float], a: float = 1.0) -> Color:
    return Color(r=rgb[0], g=rgb[1], b=rgb[2], a=a)


def _yaw(heading: float) -> Quaternion:
    h = math.radians(heading) / 2.0
    return Quaternion(z=math.sin(h), w=math.cos(h))


def _pose(x: float, y: float, z: float = 0.0, heading: float = 0.0) -> Pose:
    return Pose(position=Vector3(x=x, y=y, z=z), orientation=_yaw(heading))


def _disc(x: float, y: float, r: float, rgb: tuple[float, float, float], a: float) -> CylinderPrimitive:
    return CylinderPrimitive(
        pose=_pose(x, y, DISC / 2), size=Vector3(x=2 * r, y=2 * r, z=DISC), bottom_scale=1.0, top_scale=1.0,
        color=_colour(rgb, a),
    )  # fmt: skip


def _label(text: str, x: float, y: float, r: float) -> TextPrimitive:
    """A label beside its disc (up and to the right of it), never on it."""
    d = (r + LABEL_GAP) / math.sqrt(2.0)
    return TextPrimitive(
        pose=_pose(x + d, y + d, 0.05), billboard=True, font_size=14.0, scale_invariant=True,
        color=_colour((0.1, 0.1, 0.1)), text=text,
    )  # fmt: skip


def _line(points: Sequence[tuple[float, float]], rgb: tuple[float, float, float], z: float) -> LinePrimitive:
    return LinePrimitive(
        type=LinePrimitiveLineType.LineStrip, pose=_pose(0.0, 0.0), thickness=0.03,
        points=[Point3(x=x, y=y, z=z) for x, y in points], color=_colour(rgb),
    )  # fmt: skip


def _clear(stamp: Timestamp) -> list[SceneEntityDeletion]:
    return [SceneEntityDeletion(timestamp=stamp, type=SceneEntityDeletionType.All)]


def _number(v: object) -> float | None:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None


def _id_text(ident: EntityId) -> str:
    return ident if isinstance(ident, str) else " ".join(ident)


def _instance(item: TraceItem) -> str:
    return f"({' '.join((item.name, *item.args))})"


def _shown(v: object) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def distance_to_path(x: float, y: float, path: Sequence[tuple[float, float]]) -> float | None:
    """The distance from (x, y) to the polyline ``path`` (None for an empty path)."""
    if not path:
        return None
    best = math.hypot(x - path[0][0], y - path[0][1])
    for (ax, ay), (bx, by) in itertools.pairwise(path):
        dx, dy = bx - ax, by - ay
        n = dx * dx + dy * dy
        t = 0.0 if n == 0 else max(0.0, min(1.0, ((x - ax) * dx + (y - ay) * dy) / n))
        best = min(best, math.hypot(x - (ax + t * dx), y - (ay + t * dy)))
    return best


@dataclass(frozen=True)
class Body:
    """An entity of the world as drawn: where it is, how big, and what it is."""

    type: str
    id: EntityId
    x: float
    y: float
    radius: float
    heading: float = 0.0
    kind: str = ""  # an object's ^type


def bodies(msg: WorldMsg) -> list[Body]:
    """The entities of a world message that have a place (``^x`` and ``^y``)."""
    out = []
    for e in msg.items:
        a = e.attributes
        x, y = _number(a.get("x")), _number(a.get("y"))
        if x is None or y is None:
            continue
        r = _number(a.get("radius"))
        h = _number(a.get("heading"))
        kind = a.get("type")
        out.append(
            Body(e.type, e.id, x, y, max(0.0, r or 0.0), h or 0.0, kind if isinstance(kind, str) else "")
        )
    return out


class SceneView:
    """The view's state for one robot, and the Foxglove messages each new pug message makes."""

    def __init__(self, robot: str) -> None:
        self.robot = check_chunk(robot, "a robot id")
        self.topics = {name: topic(robot, name) for name in NAMES}
        self.poses: OrderedDict[int, Pose2] = OrderedDict()  # ground truth by world seq
        self.pose: Pose2 | None = None  # the newest
        self.time = -math.inf  # simulated time of the newest world message
        self.drawn_at = -math.inf  # simulated time of the last scene drawn
        self.observed: list[tuple[float, float]] = []
        self.predicted: list[tuple[float, float]] = []
        self.plan_version = 0
        self.hit: set[str] = set()  # objects the simulator reported a collision with
        self.unplaced = 0  # trajectories whose poses could not be recovered
        self.messages = 0  # Foxglove messages made

    def feed(self, kind: str, msg: object) -> list[Output]:
        """The Foxglove messages that the decoded message ``msg`` of codec kind ``kind`` makes."""
        if kind == "world" and isinstance(msg, WorldMsg):
            out = self._world(msg)
        elif kind == "trace" and isinstance(msg, TraceMsg):
            out = self._trace(msg)
        elif kind == "events" and isinstance(msg, EventMsg):
            out = self._event(msg)
        else:
            out = []
        self.messages += len(out)
        return out

    def _out(self, name: str, message: Any, stamp: float) -> Output:
        data = (
            json.dumps(message, allow_nan=False).encode() if isinstance(message, dict) else message.encode()
        )
        return Output(self.topics[name], data, int(stamp * 1e9))

    # ------------------------------------------------------------------ world

    def _world(self, msg: WorldMsg) -> list[Output]:
        if msg.time < self.time:  # the simulator started again: a new run
            self.observed.clear()
            self.hit.clear()
            self.poses.clear()
            self.drawn_at = -math.inf
        self.time = msg.time
        found = bodies(msg)
        robot = next((b for b in found if b.type == ROBOT), None)
        if robot is not None:
            self.pose = (robot.x, robot.y, robot.heading)
            self.poses[msg.seq] = self.pose
            while len(self.poses) > POSES_KEPT:
                self.poses.popitem(last=False)
            self._observe(robot.x, robot.y)
        if msg.time - self.drawn_at < SCENE_PERIOD - 1e-9:  # (sums of a float step fall short)
            return []
        self.drawn_at = msg.time
        stamp = Timestamp.from_epoch_secs(msg.stamp)
        entities = [self._body(b, stamp) for b in found]
        if len(self.observed) > 1:
            entities.append(
                SceneEntity(
                    timestamp=stamp, frame_id=FRAME, id="observed", lines=[_line(self.observed, BLUE, 0.0)]
                )
            )
        out = [self._out("scene", SceneUpdate(deletions=_clear(stamp), entities=entities), msg.stamp)]
        if robot is not None:
            out.append(
                self._out("tf", FrameTransforms(transforms=[self._transform(robot, stamp)]), msg.stamp)
            )
        out.append(self._out("path", self._path(), msg.stamp))
        return out

    def _observe(self, x: float, y: float) -> None:
        path = self.observed
        if path and math.hypot(x - path[-1][0], y - path[-1][1]) < OBSERVED_STEP:
            return
        path.append((x, y))
        if len(path) > OBSERVED_MAX:
            half = len(path) // 2
            path[:half] = path[:half:2]  # keep the start, thin the oldest half

    def _body(self, b: Body, stamp: Timestamp) -> SceneEntity:
        name = _id_text(b.id)
        eid = f"{b.type}/{name}"
        if b.type == ROBOT:
            r = b.radius
            a = max(r, MIN_ARROW)  # the heading arrow, as long as the disc is wide
            arrow = ArrowPrimitive(
                pose=_pose(b.x, b.y, DISC, b.heading), shaft_length=1.4 * a, shaft_diameter=a / 4,
                head_length=0.6 * a, head_diameter=0.6 * a, color=_colour(BLUE),
            )  # fmt: skip
            return SceneEntity(
                timestamp=stamp, frame_id=FRAME, id=eid, cylinders=[_disc(b.x, b.y, r, BLUE, 0.8)],
                arrows=[arrow], texts=[_label(name, b.x, b.y, r)],
            )  # fmt: skip
        if b.kind == TARGET:
            rgb = GREEN
        elif name in self.hit:
            rgb = RED
        else:
            rgb = GREY
        shape = (
            {"cylinders": [_disc(b.x, b.y, b.radius, rgb, 0.6)]}
            if b.radius > 0
            else {"spheres": [SpherePrimitive(pose=_pose(b.x, b.y), size=Vector3(x=0.1, y=0.1, z=0.1),
                                              color=_colour(rgb))]}
        )  # fmt: skip
        return SceneEntity(
            timestamp=stamp, frame_id=FRAME, id=eid, texts=[_label(name, b.x, b.y, b.radius)], **shape
        )

    def _transform(self, b: Body, stamp: Timestamp) -> FrameTransform:
        return FrameTransform(
            timestamp=stamp, parent_frame_id=FRAME, child_frame_id=_id_text(b.id),
            translation=Vector3(x=b.x, y=b.y), rotation=_yaw(b.heading),
        )  # fmt: skip

    def _path(self) -> dict[str, Any]:
        data: dict[str, Any] = {
            "time": self.time,
            "plan_version": self.plan_version,
            "observed": len(self.observed),
            "predicted": len(self.predicted),
        }
        if self.pose is not None:
            d = distance_to_path(self.pose[0], self.pose[1], self.predicted)
            if d is not None:
                data["deviation"] = d
        return data

    # ------------------------------------------------------------------ the agent

    def _trace(self, msg: TraceMsg) -> list[Output]:
        items = msg.items
        if msg.level == "beliefs":
            rows = [
                {
                    "instance": _instance(i),
                    "veracity": _number(i.values.get("veracity")) or 0.0,
                    "utility": _number(i.values.get("utility")) or 0.0,
                    "attributes": " ".join(
                        f"{k}={_shown(v)}" for k, v in i.values.items() if k not in ("veracity", "utility")
                    ),
                }
                for i in items
                if i.kind == "belief"
            ]
            return [self._out("beliefs", {"cycle": msg.cycle, "rows": rows}, msg.stamp)]
        if msg.level == "intentions":
            stale = any(i.kind == "stale" for i in items)
            goals = [
                {
                    "instance": _instance(i),
                    "veracity": _number(i.values.get("veracity")) or 0.0,
                    "utility": _number(i.values.get("utility")) or 0.0,
                }
                for i in items
                if i.kind == "goal"
            ]
            intentions = [
                {
                    "intention": _instance(i),
                    "activation": _number(i.values.get("activation")) or 0.0,
                    "applicable": bool(i.values.get("applicable")),
                }
                for i in items
                if i.kind == "intention"
            ]
            controls = [
                {"entity": _instance(i), "control": k, "value": v}
                for i in items
                if i.kind == "control"
                for k, v in i.values.items()
                if isinstance(v, (int, float))
            ]
            return [
                self._out(name, {"cycle": msg.cycle, "stale": stale, "rows": rows}, msg.stamp)
                for name, rows in (("goals", goals), ("intentions", intentions), ("controls", controls))
            ]
        if msg.level == "trajectory":
            return self._trajectory(msg)
        return []

    def _trajectory(self, msg: TraceMsg) -> list[Output]:
        head = next((i for i in msg.items if i.kind == "trajectory"), None)
        version = _number(head.values.get("version")) if head else None
        seq = _number(head.values.get("percept_seq")) if head else None
        base = self.poses.get(int(seq)) if seq is not None else None
        base = base or self.pose
        path = predicted_path(msg.items, base) if base is not None else None
        if path is None:
            self.unplaced += 1
            return []
        self.predicted = path
        self.plan_version = int(version) if version is not None else msg.cycle
        stamp = Timestamp.from_epoch_secs(msg.stamp)
        entity = SceneEntity(
            timestamp=stamp, frame_id=FRAME, id="predicted", lines=[_line(path, ORANGE, 0.01)],
            spheres=[SpherePrimitive(pose=_pose(*path[-1], 0.01), size=Vector3(x=0.08, y=0.08, z=0.08),
                                     color=_colour(ORANGE))],
        )  # fmt: skip
        return [self._out("plan", SceneUpdate(deletions=_clear(stamp), entities=[entity]), msg.stamp)]

    # ------------------------------------------------------------------ events

    def _event(self, msg: EventMsg) -> list[Output]:
        obj = msg.data.get("object")
        if msg.kind == "collision" and isinstance(obj, str):
            self.hit.add(obj)
            self.drawn_at = -math.inf  # show it at once
        level = LogLevel.Error if msg.kind in ERROR_EVENTS else (
            LogLevel.Warning if msg.kind in WARNING_EVENTS else LogLevel.Info
        )  # fmt: skip
        text = f"{msg.kind}: {msg.text}" if msg.text else msg.kind
        log = Log(timestamp=Timestamp.from_epoch_secs(msg.stamp), level=level, message=text, name=msg.source)
        return [self._out("log", log, msg.stamp)]


def predicted_path(items: Iterable[TraceItem], base: Pose2) -> list[tuple[float, float]] | None:
    """The robot's predicted positions in the world from a trajectory's ``simulated`` items, the robot's
    frame at the plan's start placed at ``base``; None when the frames do not place it."""
    frames: dict[float, list[Entity]] = {}
    for i in items:
        if i.kind != "simulated":
            continue
        step = _number(i.values.get("step"))
        if step is None or not i.args:
            continue
        ident: EntityId = i.args[0] if len(i.args) == 1 else tuple(i.args)
        attrs = {k: v for k, v in i.values.items() if k != "step"}
        frames.setdefault(step, []).append(Entity(i.name, ident, attrs))
    if not frames:
        return None
    try:
        _, poses = world_poses([frames[k] for k in sorted(frames)])
    except (PugError, ZeroDivisionError):  # too few objects seen to place the robot
        return None
    bx, by, bh = base
    c, s = math.cos(math.radians(bh)), math.sin(math.radians(bh))
    return [(bx + c * x - s * y, by + s * x + c * y) for x, y, _ in poses]
