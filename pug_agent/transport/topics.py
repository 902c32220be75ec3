"""Key expressions of one robot, all under ``pug/<robot-id>/``.

Stable interface: ``Topics(robot_id)`` has

=================  ===============================  ==============================================
attribute          key expression                   what
=================  ===============================  ==============================================
``prefix``         ``pug/R1``
``all``            ``pug/R1/**``                    everything of the robot (the logger)
``percepts``       ``pug/R1/percepts``              sensor (sim or real) -> agent, ``PerceptsMsg``
``control``        ``pug/R1/control``               agent -> robot, ``ControlMsg``
``world``          ``pug/R1/world``                 simulator's ground truth, ``WorldMsg``
``events``         ``pug/R1/events``                anyone, ``EventMsg``
``fault``          ``pug/R1/fault``                 a tool -> ``pug sim``: a push or teleport, ``EventMsg``
``trace_all``      ``pug/R1/trace/*``               ``trace(level)`` is ``pug/R1/trace/<level>``
``status_all``     ``pug/R1/status/*``              ``status(process)``: a queryable per process
``alive_all``      ``pug/R1/alive/*``               ``alive(process)``: a liveliness token
(none)             ``pug/R1/reload/<process>``      ``reload(process)``: a queryable (``pug reload``)
=================  ===============================  ==============================================

``kind_of(key)`` tells which codec kind (``"percepts"``, ``"trace"``, ...) a concrete key carries, so a
subscriber of ``all`` knows how to decode each sample.  Robot ids and the process and level names are
single key chunks: letters, digits, ``_ . -``, at most 64 characters.
"""

from __future__ import annotations

import re

_CHUNK = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}")
ROOT = "pug"


def check_chunk(value: str, what: str) -> str:
    """``value`` if it is a valid single key chunk, else ``ValueError`` saying what was expected."""
    if not isinstance(value, str) or not _CHUNK.fullmatch(value):
        raise ValueError(
            f"{what} must be 1 to 64 letters, digits, '_', '.' or '-' (starting with a letter or digit), "
            f"got {value!r}"
        )
    return value


class Topics:
    """The key expressions of robot ``robot_id``."""

    __slots__ = (
        "alive_all",
        "all",
        "control",
        "events",
        "fault",
        "percepts",
        "prefix",
        "robot",
        "status_all",
        "trace_all",
        "world",
    )

    def __init__(self, robot_id: str) -> None:
        self.robot = check_chunk(robot_id, "a robot id")
        self.prefix = f"{ROOT}/{robot_id}"
        self.all = f"{self.prefix}/**"
        self.percepts = f"{self.prefix}/percepts"
        self.control = f"{self.prefix}/control"
        self.world = f"{self.prefix}/world"
        self.events = f"{self.prefix}/events"
        self.fault = f"{self.prefix}/fault"
        self.trace_all = f"{self.prefix}/trace/*"
        self.status_all = f"{self.prefix}/status/*"
        self.alive_all = f"{self.prefix}/alive/*"

    def trace(self, level: str) -> str:
        return f"{self.prefix}/trace/{check_chunk(level, 'a trace level')}"

    def status(self, process: str) -> str:
        return f"{self.prefix}/status/{check_chunk(process, 'a process name')}"

    def alive(self, process: str) -> str:
        return f"{self.prefix}/alive/{check_chunk(process, 'a process name')}"

    def reload(self, process: str) -> str:
        """The queryable that makes ``process`` reload its knowledge (``pug reload``)."""
        return f"{self.prefix}/reload/{check_chunk(process, 'a process name')}"

    def kind_of(self, key: str) -> str | None:
        """The codec kind of a concrete key of this robot, or None if the key is not one of ours."""
        if not key.startswith(self.prefix + "/"):
            return None
        rest = key[len(self.prefix) + 1 :].split("/")
        if len(rest) == 1 and rest[0] in ("percepts", "control", "world", "events"):
            return rest[0]
        if rest == ["fault"]:  # faults to inject are events that a tool asks the simulator to make happen
            return "events"
        if len(rest) == 2 and rest[0] in ("trace", "status", "alive") and _CHUNK.fullmatch(rest[1]):
            return rest[0]
        return None

    def __repr__(self) -> str:
        return f"Topics({self.robot!r})"
