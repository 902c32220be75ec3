"""Drawing a simulated trajectory of a two-dimensional egocentric scene (``pug plot``).

This is a view of one kind of domain, not part of the interpreter: it reads the percepts as an agent
sees them in polar coordinates, every entity with ``^distance`` and ``^angle`` (degrees, positive to the
left), and draws an entity with a ``^radius`` as a disc of that size.  An entity without a radius is a
point, and an agent without one is drawn at a size relative to the scene.  Nothing else of any domain
is assumed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from pug_agent.errors import PugError

POLAR = ("distance", "angle")  # the attributes that place an entity, as the agent sees it
SIZE = "radius"  # the attribute that gives an entity's size, where it has one
AGENT_SCALE = 0.02  # an agent of unknown size is drawn at this fraction of the scene's extent


def world_poses(
    steps: Sequence[Sequence[Any]],
) -> tuple[dict[Any, tuple[float, float]], list[tuple[float, float, float]]]:
    """Object positions and the agent's poses in the frame of its first pose.

    The first step fixes the world frame (agent at the origin facing +x); each later pose is the rigid
    transform that best maps the objects seen then onto their first positions (least squares over all
    objects, so it needs at least two that stay put).
    """

    def polar(ents: Sequence[Any]) -> dict[Any, tuple[float, float]]:
        out = {}
        for e in ents:
            d, a = (e.attrs.get(name) for name in POLAR)
            if isinstance(d, (int, float)) and isinstance(a, (int, float)):
                r = math.radians(a)
                out[e.key] = (d * math.cos(r), d * math.sin(r))
        return out

    world = polar(steps[0])
    if len(world) < 2:
        raise PugError(
            f"plot needs at least two entities with ^{POLAR[0]} and ^{POLAR[1]} to place the agent"
        )
    poses = []
    for ents in steps:
        seen = polar(ents)
        keys = [k for k in seen if k in world]
        qx = sum(seen[k][0] for k in keys) / len(keys)
        qy = sum(seen[k][1] for k in keys) / len(keys)
        px = sum(world[k][0] for k in keys) / len(keys)
        py = sum(world[k][1] for k in keys) / len(keys)
        s_dot = s_cross = 0.0
        for k in keys:
            ax, ay = seen[k][0] - qx, seen[k][1] - qy
            bx, by = world[k][0] - px, world[k][1] - py
            s_dot += ax * bx + ay * by
            s_cross += ax * by - ay * bx
        th = math.atan2(s_cross, s_dot)
        c, s = math.cos(th), math.sin(th)
        poses.append((px - (c * qx - s * qy), py - (s * qx + c * qy), math.degrees(th)))
    return world, poses


def size(entity: Any) -> float | None:
    """The entity's ``^radius``, or None where it has none."""
    r = entity.attrs.get(SIZE)
    return float(r) if isinstance(r, (int, float)) and not isinstance(r, bool) and r > 0 else None


def pyplot() -> Any:
    """matplotlib's pyplot on a file backend; ImportError without the plot extra."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def draw(trajs: Sequence[Any], titles: Sequence[str], out: str, n_poses: int) -> tuple[int, int]:
    """Draw the trajectories one after the other into ``out``; returns (steps, poses drawn)."""
    plt = pyplot()
    steps = [s for t in trajs for s in t.steps]
    frames = [s.percepts for s in steps] + [trajs[-1].final_percepts]
    world, poses = world_poses(frames)
    goal_ids = {p for s in steps[:1] for g in _goal_keys(s) for p in _parts(g[1])}
    bad_ids = {p for s in steps for k, u in s.utilities.items() if u < 0 for p in _parts(k[1])}
    for s in steps:  # objects a negative-utility motive is about, held or not
        for k, entry in s.result.utilities.items():
            if any(c.motive.type == "maintenance" for c in entry.contributions) and entry.utility <= 0:
                bad_ids.update(_parts(k[1]))
    first = {e.key: e for e in frames[0]}
    agent = next((e for e in frames[0] if e.key not in world), None)
    xs = [p[0] for p in world.values()] + [p[0] for p in poses]
    ys = [p[1] for p in world.values()] + [p[1] for p in poses]
    extent = max(max(xs) - min(xs), max(ys) - min(ys), 1e-9)
    agent_size = size(agent) if agent is not None else None
    ar = agent_size if agent_size is not None else AGENT_SCALE * extent
    fig, ax = plt.subplots(figsize=(8, 5))
    for key, (x, y) in world.items():
        e = first[key]
        colour = "tab:green" if e.id in goal_ids else ("tab:red" if e.id in bad_ids else "tab:gray")
        r = size(e)
        if r is not None:
            ax.add_patch(plt.Circle((x, y), r, color=colour, alpha=0.35))
        else:
            ax.plot([x], [y], marker="o", color=colour, markersize=6)
        if e.id in goal_ids:
            ax.plot([x], [y], marker="*", color="tab:green", markersize=14)
        ax.annotate(str(e.id), (x, y), ha="center", va="center", fontsize=9)
    n = max(1, n_poses)
    idx = sorted({round(k * (len(poses) - 1) / max(1, n - 1)) for k in range(n)})
    ax.plot([p[0] for p in poses], [p[1] for p in poses], color="tab:blue", linewidth=0.8)
    for k in idx:
        x, y, th = poses[k]
        ax.add_patch(plt.Circle((x, y), ar, fill=False, color="tab:blue"))
        ax.plot(
            [x, x + ar * 1.6 * math.cos(math.radians(th))],
            [y, y + ar * 1.6 * math.sin(math.radians(th))],
            color="tab:blue",
            linewidth=1.2,
        )
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_title(" then ".join(titles), fontsize=8, wrap=True)
    ax.set_xlabel("x (start frame)")
    ax.set_ylabel("y")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return len(steps), len(idx)


def _goal_keys(step: Any) -> list[Any]:
    from pug_agent.simulation import outstanding

    return [g.key for g in outstanding(step.result)]


def _parts(ident: Any) -> tuple[str, ...]:
    return (ident,) if isinstance(ident, str) else tuple(ident)
