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


FORMATS = ("png", "pdf", "svg")  # what ``--out`` may end in
WIDTH = 7.0  # inches: the figure's width; its height follows the scene's shape
MARGIN = 0.06  # of the scene's extent, around everything drawn
GOAL, BAD, OTHER, AGENT = "tab:green", "tab:red", "tab:gray", "tab:blue"


def check_format(out: str) -> str:
    """The format ``out`` is written in, from its extension; a ``PugError`` for any other."""
    ext = out.rsplit(".", 1)[-1].lower() if "." in out else ""
    if ext not in FORMATS:
        raise PugError(
            f"--out {out}: the picture is written as PNG, PDF or SVG: end the name in .png, .pdf or .svg"
        )
    return ext


def draw(trajs: Sequence[Any], titles: Sequence[str], out: str, n_poses: int) -> tuple[int, int]:
    """Draw the trajectories one after the other into ``out`` (PNG, PDF or SVG, by its extension);
    returns (steps, poses drawn)."""
    fmt = check_format(out)
    plt = pyplot()
    fig, steps, poses = figure(trajs, titles, n_poses)
    try:
        fig.savefig(out, format=fmt, dpi=150, bbox_inches="tight", pad_inches=0.02)
    finally:
        plt.close(fig)
    return steps, poses


def figure(trajs: Sequence[Any], titles: Sequence[str], n_poses: int) -> tuple[Any, int, int]:
    """The figure of the trajectories (not saved): (figure, steps, poses drawn).

    Goals are green (starred), objects of an instance whose utility is negative on some step of the
    trajectory red (in the paper's domain: what the path runs into), other objects grey; each label
    stands beside its marker, on the side away from the path; the axes hold the scene tightly, and the
    figure has its shape, so no band of white surrounds it.
    """
    plt = pyplot()
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    steps = [s for t in trajs for s in t.steps]
    frames = [s.percepts for s in steps] + [trajs[-1].final_percepts]
    world, poses = world_poses(frames)
    goal_ids = {p for s in steps[:1] for g in _goal_keys(s) for p in _parts(g[1])}
    bad_ids = {p for s in steps for k, u in s.utilities.items() if u < 0 for p in _parts(k[1])} - goal_ids
    first = {e.key: e for e in frames[0]}
    agent = next((e for e in frames[0] if e.key not in world), None)
    xs = [p[0] for p in world.values()] + [p[0] for p in poses]
    ys = [p[1] for p in world.values()] + [p[1] for p in poses]
    extent = max(max(xs) - min(xs), max(ys) - min(ys), 1e-9)
    agent_size = size(agent) if agent is not None else None
    ar = agent_size if agent_size is not None else AGENT_SCALE * extent
    n = max(1, n_poses)
    idx = sorted({round(k * (len(poses) - 1) / max(1, n - 1)) for k in range(n)})

    # the scene's bounds: every disc and pose drawn, and a margin
    boxes = [(x, y, size(first[k]) or 0.0) for k, (x, y) in world.items()] + [(p[0], p[1], ar) for p in poses]
    x0, x1 = min(x - r for x, _, r in boxes), max(x + r for x, _, r in boxes)
    y0, y1 = min(y - r for _, y, r in boxes), max(y + r for _, y, r in boxes)
    pad = MARGIN * max(x1 - x0, y1 - y0, 1e-9)
    x0, x1, y0, y1 = x0 - pad, x1 + pad, y0 - pad, y1 + pad
    height = min(max(WIDTH * (y1 - y0) / (x1 - x0), 1.2), 2.5 * WIDTH)
    fig, ax = plt.subplots(figsize=(WIDTH, height + 1.4), layout="constrained")

    path = [(p[0], p[1]) for p in poses]
    for key, (x, y) in world.items():
        e = first[key]
        colour = GOAL if e.id in goal_ids else (BAD if e.id in bad_ids else OTHER)
        r = size(e)
        if r is not None:
            ax.add_patch(plt.Circle((x, y), r, color=colour, alpha=0.35, linewidth=0))
        else:
            ax.plot([x], [y], marker="o", color=colour, markersize=6)
        if e.id in goal_ids:
            ax.plot([x], [y], marker="*", color=GOAL, markersize=12)
        _label(ax, str(e.id), x, y, r if r is not None else 0.02 * extent, path)
    ax.plot([p[0] for p in poses], [p[1] for p in poses], color=AGENT, linewidth=0.8)
    for k in idx:
        x, y, th = poses[k]
        ax.add_patch(plt.Circle((x, y), ar, fill=False, color=AGENT, linewidth=0.8))
        ax.plot(
            [x, x + ar * 1.6 * math.cos(math.radians(th))],
            [y, y + ar * 1.6 * math.sin(math.radians(th))],
            color=AGENT,
            linewidth=1.0,
        )
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_title(" then ".join(titles), fontsize=8, wrap=True)
    ax.set_xlabel("x (start frame)")
    ax.set_ylabel("y (start frame)")
    ax.grid(True, alpha=0.3)
    handles: list[Any] = [
        Line2D(
            [],
            [],
            color=AGENT,
            linewidth=0.8,
            marker="o",
            markerfacecolor="none",
            label="simulated path, poses",
        ),
        Line2D([], [], color=GOAL, marker="*", linestyle="none", markersize=10, label="goal"),
    ]
    if bad_ids:
        handles.append(Patch(color=BAD, alpha=0.35, label="negative utility on the path"))
    if set(world) - {k for k in world if first[k].id in goal_ids | bad_ids}:
        handles.append(Patch(color=OTHER, alpha=0.35, label="other object"))
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=8, frameon=False)
    return fig, len(steps), len(idx)


def _label(ax: Any, text: str, x: float, y: float, r: float, path: Sequence[tuple[float, float]]) -> None:
    """The label beside its marker: at one of its four diagonals, the one farthest from the path."""
    d = r / math.sqrt(2.0)
    sides = [(1, 1), (1, -1), (-1, 1), (-1, -1)]

    def room(side: tuple[int, int]) -> float:
        px, py = x + side[0] * d, y + side[1] * d
        return min((math.hypot(px - qx, py - qy) for qx, qy in path), default=math.inf)

    sx, sy = max(sides, key=room)
    ax.annotate(
        text,
        (x + sx * d, y + sy * d),
        xytext=(3 * sx, 3 * sy),
        textcoords="offset points",
        ha="left" if sx > 0 else "right",
        va="bottom" if sy > 0 else "top",
        fontsize=9,
    )


def _goal_keys(step: Any) -> list[Any]:
    from pug_agent.simulation import outstanding

    return [g.key for g in outstanding(step.result)]


def _parts(ident: Any) -> tuple[str, ...]:
    return (ident,) if isinstance(ident, str) else tuple(ident)
