"""``pug plot`` as a figure for a paper: a legend, tight bounds, labels beside their markers, red only
where the path incurs negative utility, and PNG, PDF or SVG.  The figure's artists are read back from
matplotlib as ``pug plot`` saved them."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest

from pug_agent.cli import build_parser, main
from tests.conftest import ROBOT2D, TABLE1

pytest.importorskip("matplotlib")

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure
from matplotlib.image import imread
from matplotlib.patches import Circle

RED, GREY, GREEN = to_rgb("tab:red"), to_rgb("tab:gray"), to_rgb("tab:green")
STRAIGHT = "(move-to R1 O3)"  # through O1: the robot overlaps it on the way


def plot(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, *extra: str, name: str = "fig.png"
) -> tuple[Any, Path]:
    """Run ``pug plot`` on Table 1; the figure it saved, and the file."""
    saved: list[Figure] = []
    original = Figure.savefig

    def keep(fig: Figure, *args: Any, **kw: Any) -> Any:
        saved.append(fig)
        return original(fig, *args, **kw)

    monkeypatch.setattr(Figure, "savefig", keep)
    out = tmp_path / name
    assert main(["plot", str(ROBOT2D), "--percepts", str(TABLE1), "--out", str(out), *extra]) in (0, 1)
    (fig,) = saved
    return fig, out


def discs(fig: Any) -> dict[tuple[float, float], Circle]:
    """The filled circles (the objects), by their centre."""
    ax = fig.axes[0]
    return {
        (round(c.center[0], 2), round(c.center[1], 2)): c
        for c in ax.patches
        if isinstance(c, Circle) and c.get_fill()
    }


def test_the_figure_has_a_legend(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    fig, _ = plot(tmp_path, monkeypatch, "--intentions", STRAIGHT)
    legends = [*fig.legends, *(ax.get_legend() for ax in fig.axes if ax.get_legend() is not None)]
    assert legends
    texts = [t.get_text() for lg in legends for t in lg.get_texts()]
    assert any("path" in t for t in texts) and "goal" in texts
    assert any("negative utility" in t for t in texts) and "other object" in texts


def test_red_marks_only_what_the_path_runs_into(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    fig, _ = plot(tmp_path, monkeypatch)  # the planned path goes round O1 and O2
    colours = {xy: to_rgb(c.get_facecolor()) for xy, c in discs(fig).items()}
    assert colours[(2.0, 0.0)] == pytest.approx(GREY) and colours[(4.0, 1.0)] == pytest.approx(GREY)
    assert colours[(6.0, 0.0)] == pytest.approx(GREEN)
    legend = [t.get_text() for lg in fig.legends for t in lg.get_texts()]
    assert not any("negative utility" in t for t in legend)  # nothing red, so no red in the legend
    fig, _ = plot(tmp_path, monkeypatch, "--intentions", STRAIGHT)
    colours = {xy: to_rgb(c.get_facecolor()) for xy, c in discs(fig).items()}
    assert colours[(2.0, 0.0)] == pytest.approx(RED)  # hit
    assert colours[(4.0, 1.0)] == pytest.approx(GREY)  # passed at a distance


def test_labels_stand_beside_their_markers(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    fig, _ = plot(tmp_path, monkeypatch)
    canvas = FigureCanvasAgg(fig)  # pug plot closed it: draw it again to measure its texts
    canvas.draw()
    ax = fig.axes[0]
    renderer = canvas.get_renderer()
    by_centre = discs(fig)
    labels = {t.get_text(): t for t in ax.texts}
    assert set(labels) == {"O1", "O2", "O3"}
    centres = {"O1": (2.0, 0.0), "O2": (4.0, 1.0), "O3": (6.0, 0.0)}
    for name, (x, y) in centres.items():
        box = labels[name].get_window_extent(renderer)
        cx, cy = ax.transData.transform((x, y))
        edge = ax.transData.transform((x + by_centre[(x, y)].radius, y))[0] - cx  # the radius, in pixels
        nx, ny = min(max(cx, box.x0), box.x1), min(max(cy, box.y0), box.y1)  # the label's point nearest it
        assert math.hypot(nx - cx, ny - cy) > 0.5 * edge, f"{name}'s label is on its marker"
        assert math.hypot(nx - cx, ny - cy) < 3.0 * edge, f"{name}'s label is far from its marker"


def _white_share(image: Any) -> float:
    """The share of the picture's height and width taken by all-white rows and columns at its edges."""
    rgb = image[..., :3]
    white = (rgb > 0.99).all(axis=2)
    rows, cols = white.all(axis=1), white.all(axis=0)

    def run(flags: Any) -> int:
        n = 0
        for f in flags:
            if not f:
                break
            n += 1
        return n

    top, bottom = run(rows), run(rows[::-1])
    left, right = run(cols), run(cols[::-1])
    return max((top + bottom) / len(rows), (left + right) / len(cols))


def test_no_wide_white_bands(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    fig, out = plot(tmp_path, monkeypatch)
    assert _white_share(imread(out)) < 0.05
    ax = fig.axes[0]
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    # the axes hold the scene tightly: from the robot's first pose to the far side of O3, O1 to O2
    assert -0.8 < x0 < -0.15 and 6.4 < x1 < 7.2
    assert -1.0 < y0 < -0.4 and 1.4 < y1 < 2.0


def test_pdf_and_svg_and_nothing_else(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    _, pdf = plot(tmp_path, monkeypatch, name="fig.pdf")
    assert pdf.read_bytes()[:5] == b"%PDF-"
    _, svg = plot(tmp_path, monkeypatch, name="fig.svg")
    assert "<svg" in svg.read_text()[:1000]
    capsys.readouterr()
    assert main(["plot", str(ROBOT2D), "--percepts", str(TABLE1), "--out", str(tmp_path / "fig.jpg")]) == 2
    assert "PNG, PDF or SVG" in capsys.readouterr().err
    assert not (tmp_path / "fig.jpg").exists()


def test_the_out_help_names_the_formats() -> None:
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    text = sub.choices["plot"].format_help()  # type: ignore[attr-defined]
    assert "PNG, PDF or SVG" in " ".join(text.split())
