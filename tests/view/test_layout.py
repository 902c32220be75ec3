"""The Foxglove layout in docs/ is what ``pug view --write-layout`` makes, on the view's channels."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from pug_agent.cli import main
from pug_agent.view.layout import layout_json
from pug_agent.view.scene import channels, topic
from tests.conftest import ROOT

SHIPPED = ROOT / "docs" / "foxglove-layout.json"


def test_the_shipped_layout_is_the_one_pug_view_writes() -> None:
    assert SHIPPED.read_text() == layout_json("R1")


def _panels(node: object) -> list[dict[str, object]]:
    if isinstance(node, dict):
        found = [node] if node.get("type") == "panel" else []
        return found + [p for v in node.values() for p in _panels(v)]
    if isinstance(node, list):
        return [p for v in node for p in _panels(v)]
    return []


def test_every_panel_shows_a_channel_of_the_view() -> None:
    data = json.loads(SHIPPED.read_text())
    view = {c.topic for c in channels("R1")}
    kinds = {}
    for panel in _panels(data["content"]):
        text = json.dumps(panel["config"])
        used = set(re.findall(r"/pug/R1/view/[a-z]+", text))
        assert used and used <= view, panel
        kinds[panel["panelType"]] = used
    assert kinds["ThreeDee"] == {topic("R1", "scene"), topic("R1", "plan")}
    assert {"Table", "Log", "Plot"} <= set(kinds)


def test_pug_view_writes_the_layout_for_another_robot(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "r2.json"
    assert main(["view", "--robot", "R2", "--write-layout", str(out)]) == 0
    assert "/pug/R2/view/scene" in out.read_text() and "/pug/R1/" not in out.read_text()
    assert main(["view", "--robot", "no robot", "--write-layout", str(out)]) == 2
    assert "--robot must be" in capsys.readouterr().err
