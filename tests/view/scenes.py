"""Messages for the view's tests, made by the real simulator and the real motion level."""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any

from foxglove.messages import FrameTransforms, Log, SceneUpdate

from pug_agent.cycle import Interpreter
from pug_agent.knowledge import read_percepts
from pug_agent.runtime.board import Board, PerceptSample
from pug_agent.runtime.levels.belief import BeliefLevel
from pug_agent.runtime.levels.motion import MotionLevel
from pug_agent.runtime.trace import Tracer, tick
from pug_agent.skills import parse_intentions
from pug_agent.transport.codec import EventMsg, TraceItem, TraceMsg, WorldMsg, decode, encode
from pug_sim.node import world_entities
from pug_sim.world import WorldState, load_world
from tests.conftest import ROBOT2D, TABLE1
from tests.transport.test_codec import PUB

from .foxglove_client import protobuf_decoder

FIGURE1 = ROBOT2D / "scenes" / "figure1.world.lisp"
PLAN = "(move-to R1 O3) (turn-to R1 O3)"
DECODERS = {
    cls.get_schema().name: protobuf_decoder(cls.get_schema().name, bytes(cls.get_schema().data))
    for cls in (SceneUpdate, FrameTransforms, Log)
}


def moved(state: WorldState, x: float, y: float, heading: float) -> WorldState:
    """Figure 1 turned by ``heading`` and moved so that the robot stands at (x, y): the robot sees the
    same percepts (Table 1) wherever it is."""
    c, s = math.cos(math.radians(heading)), math.sin(math.radians(heading))
    r = state.robot

    def place(px: float, py: float) -> tuple[float, float]:
        dx, dy = px - r.x, py - r.y
        return x + c * dx - s * dy, y + s * dx + c * dy

    objects = tuple(replace(o, x=place(o.x, o.y)[0], y=place(o.x, o.y)[1]) for o in state.objects)
    return replace(state, robot=replace(r, x=x, y=y, heading=r.heading + heading), objects=objects)


def world(seq: int, t: float, state: WorldState | None = None) -> WorldMsg:
    state = state or load_world(FIGURE1)
    return WorldMsg(seq, time.time(), t, world_entities(state), publisher=PUB)


def figure1() -> WorldState:
    return load_world(FIGURE1)


class Recorder:
    """The cascade's outputs, collected."""

    def __init__(self) -> None:
        self.traces: list[tuple[str, int, list[Any]]] = []
        self.events: list[tuple[str, str]] = []

    def control(self, *_: object) -> None:
        pass

    def event(self, kind: str, text: str, data: dict[str, Any]) -> None:
        self.events.append((kind, text))

    def trace(self, level: str, cycle: int, items: list[Any]) -> None:
        self.traces.append((level, cycle, items))


def wire(level: str, cycle: int, items: list[Any], seq: int = 0) -> TraceMsg:
    """A trace as a receiver gets it: encoded and decoded at the boundary."""
    msg = TraceMsg(seq, time.time(), level, cycle, tuple(TraceItem(*i) for i in items), publisher=PUB)
    out = decode("trace", encode(msg))
    assert isinstance(out, TraceMsg)
    return out


def planned(robot_kb: Any, percept_seq: int = 0, plan: str = PLAN) -> tuple[Recorder, TraceMsg]:
    """What the motion level publishes for ``plan`` made from Table 1's percepts numbered ``percept_seq``:
    the recorder, and the ``trajectory`` trace as received."""
    board, out = Board(), Recorder()
    seen = [Tracer(out)]
    interp = Interpreter(robot_kb)
    first = PerceptSample(read_percepts(TABLE1), percept_seq, 0.0, 0.0)
    tick(seen, BeliefLevel(interp, board).step, first, 0.0)
    motion = MotionLevel(lambda *_a, **_k: parse_intentions(plan), Interpreter(robot_kb), board)
    tick(seen, motion.step, 0.0, lambda: 0.0)
    level, cycle, items = next(t for t in out.traces if t[0] == "trajectory")
    return out, wire(level, cycle, items)


def event(kind: str, data: dict[str, Any], text: str = "") -> EventMsg:
    return EventMsg(0, time.time(), kind, "sim", text, data, publisher=PUB)
