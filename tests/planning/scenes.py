"""Scenes for the robot domain written in a world frame, and the robot's path read back.

The robot starts at the origin facing +x; percepts are egocentric (distance,
angle in degrees, positive to the left), as in the paper's Table 1(b).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

from pug_agent.knowledge import parse_percepts
from pug_agent.memory import Entity
from pug_agent.simulation import Trajectory

Obj = tuple[str, str, float, float]  # id, type, x, y


def scene(objects: Sequence[Obj], robot_radius: float = 0.15, radius: float = 0.4) -> list[Entity]:
    lines = [f"(robot ^id R1 ^radius {robot_radius} ^move-rate 0.0 ^turn-rate 0.0)"]
    for ident, kind, x, y in objects:
        d = math.hypot(x, y)
        a = math.degrees(math.atan2(y, x))
        lines.append(f"(object ^id {ident} ^type {kind} ^distance {d!r} ^angle {a!r} ^radius {radius})")
    return parse_percepts("\n".join(lines))


def mirrored(objects: Sequence[Obj]) -> list[Obj]:
    return [(i, k, x, -y) for i, k, x, y in objects]


FIGURE1: list[Obj] = [("O1", "obstacle", 2.0, 0.0), ("O2", "obstacle", 4.0, 1.0), ("O3", "target", 6.0, 0.0)]


def path(traj: Trajectory) -> list[tuple[float, float, float]]:
    """The robot's world poses (x, y, heading in degrees), by dead reckoning on its controls.

    A step moves ``move-rate`` along the heading, then turns by ``turn-rate``:
    what the processes of Table 4 predict.
    """
    x = y = th = 0.0
    out = [(x, y, th)]
    for s in traj.steps:
        c = s.result.controls[("robot", "R1")]
        m, t = c["move-rate"], c["turn-rate"]
        x += m * math.cos(math.radians(th))
        y += m * math.sin(math.radians(th))
        th += t
        out.append((x, y, th))
    return out


def y_at(poses: Sequence[tuple[float, float, float]], x0: float) -> float | None:
    """The robot's y where its path first crosses x = x0 (linear between poses)."""
    for (xa, ya, _), (xb, yb, _) in itertools.pairwise(poses):
        if xa < x0 <= xb:
            return ya + (yb - ya) * (x0 - xa) / (xb - xa)
    return None


def distances(traj: Trajectory, ident: str) -> list[float]:
    return [float(e.attrs["distance"]) for s in traj.steps for e in s.percepts if e.id == ident]
