"""The simulated world: a world file, a frozen state and a pure transition function.

Stable interface: ``load_world(path) -> WorldState``, ``parse_world(text, name)``, ``WorldState``,
``Control``, ``transition(state, control, dt, *, agent_rate=20.0) -> WorldState``,
``percepts(state) -> list[Entity]``, ``events(before, after) -> list[SimEvent]``, ``touching(state)``,
``arrived(state)``, ``push(state, ...)``, ``teleport(state, ...)``, ``Limits``.

A world file holds one form::

    (world (robot  ^id R1 ^x 0 ^y 0 ^heading 0 ^radius 0.15)
           (limits ^move-rate (-0.2 0.2) ^turn-rate (-6 6))
           (object ^id O1 ^type obstacle ^x 2 ^y 0 ^radius 0.4)
           (object ^id O3 ^type target   ^x 6 ^y 0 ^radius 0.4 ^arrival 0.25) ...)

in world coordinates: metres, heading in degrees, counter-clockwise (to the left) positive, 0 along +x.
The robot may also give ``^move-rate`` and ``^turn-rate`` (its controls at the start, default 0) and
``^cargo`` (what it carries, perceived as the robot's ``cargo``; only a robot that declares it picks
anything up).

**Arrival is declared in the world.**  An object with ``^arrival X`` (X >= 0) is a *destination*: the
robot arrives when its centre comes within robot radius + object radius + X of the object's centre.
An object of type ``target`` without ``^arrival`` is a destination with X = 0.25 (the margin of the
robot2d achievement motive; older world files say nothing).  Destinations never collide.  A robot that
declares ``^cargo`` and arrives at a destination of type ``package`` while its cargo is below 0.5 picks
the package up: its cargo becomes 1 (the errands domain).

**The robot's control limits** are declared in an optional ``(limits ...)`` form, at most one: each of
``^move-rate`` and ``^turn-rate`` may be followed by ``(LO HI)``, two numbers with LO <= 0 <= HI, in the
units of the controls (per agent cycle, below).  Every control the simulator applies is first clamped
into them (:meth:`Limits.clamp`): a robot cannot drive or turn faster than it can, whatever it is sent.
A control without limits is applied as it comes.  The simulator counts the controls it had to clamp.

Units of the controls (docs/semantics.md, "The live system"): the knowledge predicts changes *per agent
state cycle*, so ``move-rate`` is a distance per agent cycle and ``turn-rate`` degrees per agent cycle;
the robot moves at ``move-rate * agent_rate`` metres per second and turns at ``turn-rate * agent_rate``
degrees per second, whatever the simulator's own step ``dt``.  Objects do not block the robot: overlapping
one is reported (a collision) and the robot moves on.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TypeGuard

from pug_agent.errors import ErrorList, LanguageError, PugError, Span
from pug_agent.language.reader import Node, Number, SList, Symbol, brief, read_file, read_text
from pug_agent.memory import Entity

AGENT_RATE = 20.0  # Hz, the agent's state-processing loop: controls are per cycle of it
ARRIVAL_MARGIN = 0.25  # of a target without ^arrival: the achievement motive of knowledge/robot2d


UNLIMITED = (-math.inf, math.inf)


@dataclass(frozen=True, slots=True)
class Limits:
    """The robot's control limits ``(lo, hi)``, per agent cycle as the controls."""

    move_rate: tuple[float, float] = UNLIMITED
    turn_rate: tuple[float, float] = UNLIMITED

    def clamp(self, control: Control) -> Control:
        """The control the robot can apply: each attribute held within its limits."""
        (mlo, mhi), (tlo, thi) = self.move_rate, self.turn_rate
        return Control(min(max(control.move_rate, mlo), mhi), min(max(control.turn_rate, tlo), thi))


@dataclass(frozen=True, slots=True)
class Robot:
    id: str
    x: float
    y: float
    heading: float  # degrees, positive counter-clockwise, in (-180, 180]
    radius: float
    move_rate: float = 0.0  # distance per agent cycle
    turn_rate: float = 0.0  # degrees per agent cycle
    cargo: float | None = None  # what it carries, when the world declares it
    limits: Limits = Limits()  # what the robot can apply


@dataclass(frozen=True, slots=True)
class Obj:
    id: str
    type: str
    x: float
    y: float
    radius: float
    arrival: float | None = None  # a destination: reached within the radii plus this margin

    @property
    def margin(self) -> float | None:
        """The arrival margin of a destination (a target's default when it declares none), or None."""
        if self.arrival is not None:
            return self.arrival
        return ARRIVAL_MARGIN if self.type == "target" else None


@dataclass(frozen=True, slots=True)
class WorldState:
    robot: Robot
    objects: tuple[Obj, ...]
    time: float = 0.0  # simulated seconds

    @property
    def destinations(self) -> tuple[Obj, ...]:
        """The objects the robot can arrive at (``^arrival``, or of type ``target``)."""
        return tuple(o for o in self.objects if o.margin is not None)


@dataclass(frozen=True, slots=True)
class Control:
    """Controls as the knowledge sets them: per agent cycle."""

    move_rate: float = 0.0
    turn_rate: float = 0.0

    @staticmethod
    def of(values: Mapping[str, float]) -> Control:
        """From a control message's map; a missing attribute is 0, other attributes are ignored."""
        return Control(float(values.get("move-rate", 0.0)), float(values.get("turn-rate", 0.0)))


ZERO = Control()


@dataclass(frozen=True, slots=True)
class SimEvent:
    kind: str  # "collision" or "arrival"
    object: str
    time: float
    distance: float


# --------------------------------------------------------------------------- world files


_ROBOT = {"x", "y", "heading", "radius"}
_ROBOT_OPTIONAL = {"move-rate", "turn-rate", "cargo"}
_OBJECT = {"type", "x", "y", "radius"}
_OBJECT_OPTIONAL = {"arrival"}


def load_world(path: str | Path) -> WorldState:
    """Read a world file; :class:`LanguageError` (with ``file:line:col``) for anything ill-formed."""
    return _world(read_file(path), str(path))


def parse_world(text: str, name: str = "<world>") -> WorldState:
    return _world(read_text(text, name), name)


def format_world(state: WorldState) -> str:
    """A world file for a state: the inverse of :func:`parse_world` (time is not part of a file)."""
    from pug_agent.language.printer import number

    r = state.robot
    cargo = "" if r.cargo is None else f" ^cargo {number(r.cargo)}"
    lines = [
        f"(world (robot ^id {r.id} ^x {number(r.x)} ^y {number(r.y)} ^heading {number(r.heading)}"
        f" ^radius {number(r.radius)} ^move-rate {number(r.move_rate)} ^turn-rate {number(r.turn_rate)}"
        f"{cargo})"
    ]
    bounds = [(a, lim) for a, lim in (("move-rate", r.limits.move_rate), ("turn-rate", r.limits.turn_rate))
              if lim != UNLIMITED]  # fmt: skip
    if bounds:
        lines.append(
            "       (limits " + " ".join(f"^{a} ({number(lo)} {number(hi)})" for a, (lo, hi) in bounds) + ")"
        )
    for o in state.objects:
        arrival = "" if o.arrival is None else f" ^arrival {number(o.arrival)}"
        lines.append(
            f"       (object ^id {o.id} ^type {o.type} ^x {number(o.x)} ^y {number(o.y)}"
            f" ^radius {number(o.radius)}{arrival})"
        )
    return "\n".join(lines) + ")\n"


def _world(nodes: list[Node], name: str) -> WorldState:
    if len(nodes) != 1 or not _is_form(nodes[0], "world"):
        span = nodes[1].span if len(nodes) > 1 else (nodes[0].span if nodes else None)
        raise LanguageError(f"{name}: expected one (world (robot ...) (object ...) ...) form", span)
    form = nodes[0]
    robot: Robot | None = None
    limits: Limits | None = None
    objects: list[Obj] = []
    seen: dict[str, Span | None] = {}
    errors: list[PugError] = []
    for item in form.items[1:]:
        try:
            if _is_form(item, "robot"):
                if robot is not None:
                    raise LanguageError("a world has one robot; this is a second", item.span)
                robot = _robot(item)
                ident, span = robot.id, item.span
            elif _is_form(item, "object"):
                obj = _object(item)
                objects.append(obj)
                ident, span = obj.id, item.span
            elif _is_form(item, "limits"):
                if limits is not None:
                    raise LanguageError("a world has one (limits ...) form; this is a second", item.span)
                limits = _limits(item)
                continue
            else:
                raise LanguageError(
                    f"expected (robot ...), (limits ...) or (object ...), got {brief(item)}", item.span
                )
            if ident in seen:
                raise LanguageError(f"id {ident} is given twice", span)
            seen[ident] = span
        except LanguageError as exc:
            errors.append(exc)
    if robot is None and not errors:
        errors.append(LanguageError("the world has no (robot ^id ... ) form", form.span))
    if errors:
        raise errors[0] if len(errors) == 1 else ErrorList(errors)
    assert robot is not None
    if limits is not None:
        robot = replace(robot, limits=limits)
    return WorldState(robot, tuple(objects))


def _is_form(node: Node, head: str) -> TypeGuard[SList]:
    return (
        isinstance(node, SList)
        and len(node.items) > 0
        and isinstance(node.items[0], Symbol)
        and node.items[0].name == head
    )


def _attrs(form: SList) -> tuple[dict[str, float | str], dict[str, Span | None]]:
    kind = str(form.items[0])
    items = form.items[1:]
    values: dict[str, float | str] = {}
    spans: dict[str, Span | None] = {}
    i = 0
    while i < len(items):
        key = items[i]
        if not isinstance(key, Symbol) or not key.name.startswith("^") or len(key.name) < 2:
            raise LanguageError(f"{kind}: expected an attribute such as ^x, got {brief(key)}", key.span)
        if i + 1 >= len(items):
            raise LanguageError(f"{kind}: attribute {key.name} has no value", key.span)
        value = items[i + 1]
        attr = key.name[1:]
        if attr in values:
            raise LanguageError(f"{kind}: attribute {key.name} is given twice", key.span)
        if isinstance(value, Number):
            values[attr] = value.value
        elif isinstance(value, Symbol) and not value.name.startswith("^"):
            values[attr] = value.name
        else:
            raise LanguageError(
                f"{kind}: {key.name} expects a number or a name, got {brief(value)}", value.span
            )
        spans[attr] = value.span
        spans["^" + attr] = key.span
        i += 2
    return values, spans


def _check(
    form: SList, values: dict[str, float | str], spans: dict[str, Span | None], need: set[str], opt: set[str]
) -> None:
    kind = str(form.items[0])
    for attr in values:
        if attr != "id" and attr not in need | opt:
            allowed = " ".join(f"^{a}" for a in sorted(need | opt | {"id"}))
            raise LanguageError(f"{kind}: unknown attribute ^{attr} (expected {allowed})", spans["^" + attr])
    for attr in sorted(need | {"id"}):
        if attr not in values:
            raise LanguageError(f"{kind}: missing ^{attr}", form.span)
    if not isinstance(values["id"], str):
        raise LanguageError(f"{kind}: ^id expects a name, got {values['id']}", spans["id"])
    for attr in (need | opt) - {"type"}:
        if attr in values and not isinstance(values[attr], float):
            raise LanguageError(f"{kind}: ^{attr} expects a number, got {values[attr]}", spans[attr])
    if "type" in values and not isinstance(values["type"], str):
        raise LanguageError(f"{kind}: ^type expects a name, got {values['type']}", spans["type"])
    radius = values["radius"]
    assert isinstance(radius, float)
    if radius <= 0:
        raise LanguageError(f"{kind}: ^radius must be positive, got {radius:g}", spans["radius"])
    for attr in ("arrival", "cargo"):
        value = values.get(attr)
        if isinstance(value, float) and value < 0:
            raise LanguageError(f"{kind}: ^{attr} must be 0 or more, got {value:g}", spans[attr])


def _robot(form: SList) -> Robot:
    values, spans = _attrs(form)
    _check(form, values, spans, _ROBOT, _ROBOT_OPTIONAL)
    num = {k: v for k, v in values.items() if isinstance(v, float)}
    return Robot(
        str(values["id"]),
        num["x"],
        num["y"],
        wrap180(num["heading"]),
        num["radius"],
        num.get("move-rate", 0.0),
        num.get("turn-rate", 0.0),
        num.get("cargo"),
    )


def _limits(form: SList) -> Limits:
    """``(limits ^move-rate (LO HI) ^turn-rate (LO HI))``: either or both, LO <= 0 <= HI."""
    found: dict[str, tuple[float, float]] = {}
    items = form.items[1:]
    for i in range(0, len(items), 2):
        key = items[i]
        if not isinstance(key, Symbol) or key.name not in ("^move-rate", "^turn-rate"):
            raise LanguageError(f"limits: expected ^move-rate or ^turn-rate, got {brief(key)}", key.span)
        attr = key.name[1:]
        if attr in found:
            raise LanguageError(f"limits: {key.name} is given twice", key.span)
        if i + 1 >= len(items):
            raise LanguageError(f"limits: {key.name} has no (LO HI)", key.span)
        value = items[i + 1]
        pair = value.items if isinstance(value, SList) else []
        if len(pair) != 2 or not all(isinstance(v, Number) for v in pair):
            raise LanguageError(
                f"limits: {key.name} expects (LO HI), two numbers, got {brief(value)}", value.span
            )
        lo, hi = (float(v.value) for v in pair if isinstance(v, Number))
        if not lo <= 0.0 <= hi:
            raise LanguageError(
                f"limits: {key.name} ({lo:g} {hi:g}) must have LO <= 0 <= HI (a stop is within them)",
                value.span,
            )
        found[attr] = (lo, hi)
    return Limits(found.get("move-rate", UNLIMITED), found.get("turn-rate", UNLIMITED))


def _object(form: SList) -> Obj:
    values, spans = _attrs(form)
    _check(form, values, spans, _OBJECT, _OBJECT_OPTIONAL)
    num = {k: v for k, v in values.items() if isinstance(v, float)}
    return Obj(str(values["id"]), str(values["type"]), num["x"], num["y"], num["radius"], num.get("arrival"))


# --------------------------------------------------------------------------- dynamics


def wrap180(angle: float) -> float:
    """An angle in degrees wrapped into (-180, 180]."""
    a = math.fmod(angle, 360.0)
    if a > 180.0:
        a -= 360.0
    elif a <= -180.0:
        a += 360.0
    return a


def transition(
    state: WorldState, control: Control, dt: float, *, agent_rate: float = AGENT_RATE
) -> WorldState:
    """The state ``dt`` seconds later with ``control``, clamped into the robot's limits, held throughout
    (exact unicycle integration), a package picked up at its end (:func:`pick_up`).

    Pure: no clock, no randomness, the input is not changed.
    """
    if not (math.isfinite(dt) and dt >= 0):
        raise ValueError(f"dt must be a finite number >= 0, got {dt}")
    if not (math.isfinite(control.move_rate) and math.isfinite(control.turn_rate)):
        raise ValueError(f"controls must be finite, got {control}")
    r = state.robot
    control = r.limits.clamp(control)
    v = control.move_rate * agent_rate  # metres per second
    w = math.radians(control.turn_rate * agent_rate)  # radians per second
    th = math.radians(r.heading)
    if abs(w * dt) < 1e-9:
        x = r.x + v * dt * math.cos(th + w * dt / 2)
        y = r.y + v * dt * math.sin(th + w * dt / 2)
    else:
        x = r.x + v / w * (math.sin(th + w * dt) - math.sin(th))
        y = r.y - v / w * (math.cos(th + w * dt) - math.cos(th))
    heading = wrap180(r.heading + math.degrees(w * dt))
    robot = replace(r, x=x, y=y, heading=heading, move_rate=control.move_rate, turn_rate=control.turn_rate)
    return pick_up(WorldState(robot, state.objects, state.time + dt))


def distance(state: WorldState, obj: Obj) -> float:
    return math.hypot(obj.x - state.robot.x, obj.y - state.robot.y)


def percepts(state: WorldState) -> list[Entity]:
    """What the robot perceives, egocentric: its own radius and controls, and per object its ``type``,
    ``distance`` (centre to centre), ``angle`` (degrees, positive left, in [-180, 180]) and ``radius``."""
    r = state.robot
    attrs: dict[str, float | str] = {"radius": r.radius, "move-rate": r.move_rate, "turn-rate": r.turn_rate}
    if r.cargo is not None:
        attrs["cargo"] = r.cargo
    out = [Entity("robot", r.id, attrs)]
    for o in state.objects:
        bearing = math.degrees(math.atan2(o.y - r.y, o.x - r.x))
        out.append(
            Entity(
                "object",
                o.id,
                {
                    "type": o.type,
                    "distance": distance(state, o),
                    "angle": wrap180(bearing - r.heading),
                    "radius": o.radius,
                },
            )
        )
    return out


def touching(state: WorldState) -> frozenset[str]:
    """Objects (other than destinations) whose circle overlaps the robot's."""
    r = state.robot
    return frozenset(
        o.id for o in state.objects if o.margin is None and distance(state, o) < r.radius + o.radius
    )


def arrived(state: WorldState) -> frozenset[str]:
    """Destinations within ``robot radius + object radius + its arrival margin`` of the robot's centre."""
    r = state.robot
    out = []
    for o in state.objects:
        margin = o.margin
        if margin is not None and distance(state, o) < r.radius + o.radius + margin:
            out.append(o.id)
    return frozenset(out)


def pick_up(state: WorldState) -> WorldState:
    """A robot that declares ``^cargo``, arriving at a ``package`` with cargo below 0.5, loads it."""
    r = state.robot
    if r.cargo is None or r.cargo >= 0.5:
        return state
    here = arrived(state)
    if any(o.type == "package" and o.id in here for o in state.objects):
        return replace(state, robot=replace(r, cargo=1.0))
    return state


def push(state: WorldState, dx: float = 0.0, dy: float = 0.0, dheading: float = 0.0) -> WorldState:
    """The robot moved by ``(dx, dy)`` metres (world frame) and turned by ``dheading`` degrees."""
    _finite(dx, dy, dheading)
    r = state.robot
    robot = replace(r, x=r.x + dx, y=r.y + dy, heading=wrap180(r.heading + dheading))
    return replace(state, robot=robot)


def teleport(
    state: WorldState, x: float | None = None, y: float | None = None, heading: float | None = None
) -> WorldState:
    """The robot put at ``(x, y)`` facing ``heading`` (each one left as it is when None)."""
    _finite(*(v for v in (x, y, heading) if v is not None))
    r = state.robot
    robot = replace(
        r,
        x=r.x if x is None else x,
        y=r.y if y is None else y,
        heading=r.heading if heading is None else wrap180(heading),
    )
    return replace(state, robot=robot)


def _finite(*values: float) -> None:
    for v in values:
        if not math.isfinite(v):
            raise ValueError(f"a fault moves the robot by finite amounts, got {v}")


def events(before: WorldState, after: WorldState) -> list[SimEvent]:
    """A collision when the robot starts to overlap an object, an arrival when it comes within reach of
    a target (each once per entry)."""
    out: list[SimEvent] = []
    by_id = {o.id: o for o in after.objects}
    for kind, now, then in (
        ("collision", touching(after), touching(before)),
        ("arrival", arrived(after), arrived(before)),
    ):
        for ident in sorted(now - then):
            out.append(SimEvent(kind, ident, after.time, distance(after, by_id[ident])))
    return out


def initial_events(state: WorldState) -> list[SimEvent]:
    """Events already true at the start (a robot placed on an obstacle or at its target)."""
    return events(replace(state, objects=()), state)
