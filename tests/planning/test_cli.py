"""``pug plan`` and ``pug plot`` in-process, with JSON checked against schemas/cli/."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from pug_agent.cli import main

from ..conftest import KNOWLEDGE, ROBOT2D, TABLE1
from ..schema_util import validate

ERRANDS = [
    "plan",
    str(ROBOT2D),
    str(KNOWLEDGE / "errands"),
    "--percepts",
    str(KNOWLEDGE / "errands" / "scenes" / "deliver.percepts.lisp"),
]


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str]:
    code = main(list(argv))
    return code, capsys.readouterr().out


def test_plan_json_follows_its_schema(capsys: pytest.CaptureFixture[str]) -> None:
    code, out = _run(capsys, "plan", str(ROBOT2D), "--percepts", str(TABLE1), "--json", "--explain")
    assert code == 0
    data = json.loads(out)
    validate(data, "cli/plan.json")
    assert {(i["skill"], *i["args"]) for i in data["intentions"]} >= {
        ("move-to", "R1", "O3"),
        ("turn-to", "R1", "O3"),
        ("avoid-on-left", "R1", "O1"),
        ("avoid-on-right", "R1", "O2"),
    }
    assert data["utility"] == 10.0 and data["reached"] is True
    assert len(data["trajectory"]) == data["steps"]
    assert data["trajectory"][-1]["total_utility"] == 10.0
    assert data["candidates_considered"] == sum(len(r["candidates"]) for r in data["trace"]["rounds"])


def test_plan_task_json_follows_its_schema(capsys: pytest.CaptureFixture[str]) -> None:
    code, out = _run(capsys, *ERRANDS, "--task", "--max-length", "2", "--plans", "5", "--json", "--explain")
    assert code == 0
    data = json.loads(out)
    validate(data, "cli/plan-task.json")
    assert [p["utility"] for p in data["plans"]] == sorted(
        (p["utility"] for p in data["plans"]), reverse=True
    )
    assert data["plans"][0]["goals"][0]["id"] == ["R1", "P"]
    assert all(len(p["motion_plans"]) <= 2 for p in data["plans"])


def test_explain_prints_a_readable_trace(capsys: pytest.CaptureFixture[str]) -> None:
    code, out = _run(capsys, "plan", str(ROBOT2D), "--percepts", str(TABLE1), "--explain")
    assert code == 0
    assert "Round 1 (repair)" in out
    assert re.search(r"\* add \(avoid-on-left R1 O1\) to remove \(approaching \(R1 O1\)\)", out)
    assert "Chose (move-to R1 O3)" in out


def test_unreached_goal_exits_1(capsys: pytest.CaptureFixture[str]) -> None:
    code, out = _run(capsys, "plan", str(ROBOT2D), "--percepts", str(TABLE1), "--horizon", "20")
    assert code == 1
    assert "not reached" in out


def test_bad_parameter_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plan", str(ROBOT2D), "--percepts", str(TABLE1), "--horizon", "0"]) == 2
    assert "horizon" in capsys.readouterr().err


def test_plot_writes_a_png(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("matplotlib")
    out = tmp_path / "figure1.png"
    code, text = _run(capsys, "plot", str(ROBOT2D), "--percepts", str(TABLE1), "--out", str(out))
    assert code == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "16 poses" in text


def test_world_poses_recover_the_path() -> None:
    from pug_agent.cycle import Interpreter
    from pug_agent.knowledge import load, read_percepts
    from pug_agent.planning.plot import world_poses
    from pug_agent.simulation import simulate
    from pug_agent.skills import parse_intentions

    from .scenes import path

    interp = Interpreter(load(ROBOT2D))
    plan = "(move-to R1 O3) (turn-to R1 O3) (avoid-on-left R1 O1) (avoid-on-right R1 O2)"
    traj = simulate(interp, read_percepts(TABLE1), parse_intentions(plan), 200)
    world, poses = world_poses([s.percepts for s in traj.steps] + [traj.final_percepts])
    assert world[("object", "O2")] == pytest.approx((4.0, 1.0), abs=1e-3)
    for (x, y, th), (x2, y2, th2) in zip(poses, path(traj), strict=False):
        assert (x, y) == pytest.approx((x2, y2), abs=1e-3)
        assert th == pytest.approx(th2, abs=0.05)


PLANNER = Path(__file__).resolve().parents[2] / "pug_agent" / "planning"


def test_planner_code_has_no_domain_words() -> None:
    # ``:target`` is the language's name for a skill's target concept (the paper's term),
    # reached as ``skill.target``; every other use of the three words is a domain word.
    files = [*sorted(PLANNER.glob("*.py")), PLANNER.parent / "simulation.py"]
    assert len(files) >= 7
    for f in files:
        text = re.sub(r"(\.|``:)target\b", "", f.read_text())
        for word in ("robot", "obstacle", "target"):
            hits = [n for n, line in enumerate(text.splitlines(), 1) if word in line.lower()]
            assert not hits, f"{f.name}:{hits[0]}: domain word {word!r}"


def test_plan_with_the_interpreter_gives_the_same_plan(capsys: pytest.CaptureFixture[str]) -> None:
    _, a = _run(capsys, "plan", str(ROBOT2D), "--percepts", str(TABLE1), "--json")
    _, b = _run(capsys, "plan", str(ROBOT2D), "--percepts", str(TABLE1), "--json", "--interpreter")
    assert json.loads(a)["intentions"] == json.loads(b)["intentions"]
    assert json.loads(a)["utility"] == json.loads(b)["utility"]


def test_plot_a_task_plan(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("matplotlib")
    out = tmp_path / "errands.png"
    code, text = _run(capsys, "plot", *ERRANDS[1:], "--task", "--max-length", "2", "--out", str(out))
    assert code == 0
    assert out.read_bytes()[:4] == b"\x89PNG"
    assert "utility +25.00" in text


def test_plot_without_matplotlib_says_how_to_get_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import sys

    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib now raises ImportError
    code = main(["plot", str(ROBOT2D), "--percepts", str(TABLE1), "--out", str(tmp_path / "x.png")])
    assert code == 2
    assert "pip install 'pug-agent[plot]'" in capsys.readouterr().err
    assert not (tmp_path / "x.png").exists()


def test_a_colliding_plan_exits_1_and_says_why(capsys: pytest.CaptureFixture[str]) -> None:
    # without repairs the robot drives through O1: it still reaches O3, at a utility of -192
    code, out = _run(capsys, "plan", str(ROBOT2D), "--percepts", str(TABLE1), "--patience", "0")
    assert code == 1
    assert "utility -192.00" in out
    assert (
        out.splitlines()[-1] == "not acceptable: the goals are reached, but the utility -192.00 is negative"
    )
    code, out = _run(capsys, "plan", str(ROBOT2D), "--percepts", str(TABLE1), "--patience", "0", "--json")
    data = json.loads(out)
    validate(data, "cli/plan.json")
    assert code == 1 and data["reached"] is True and data["acceptable"] is False


def test_a_task_plan_cut_at_the_length_limit_exits_1_and_says_why(capsys: pytest.CaptureFixture[str]) -> None:
    code, out = _run(capsys, *ERRANDS, "--task", "--max-length", "1")
    assert code == 1
    assert "partial: cut at the length limit 1" in out
    assert out.splitlines()[-1] == "not acceptable: no complete plan within the length limit 1 (--max-length)"
    code, out = _run(capsys, *ERRANDS, "--task", "--max-length", "1", "--json")
    data = json.loads(out)
    validate(data, "cli/plan-task.json")
    assert code == 1 and data["acceptable"] is False and data["found"] == 0
    assert [p["complete"] for p in data["plans"]] == [False, False]
def _clearance_and_sides(data: dict) -> tuple[float, dict[str, float]]:  # type: ignore[type-arg]
    """From ``pug plan --json``'s trajectory: the smallest gap between robot and obstacle edges, and
    each obstacle's angle where it came nearest (negative: on the robot's right, passed on its left)."""
    nearest: dict[str, tuple[float, float]] = {}
    for step in data["trajectory"]:
        ents = {e["id"]: e["attributes"] for e in step["percepts"]}
        rr = ents["R1"]["radius"]
        for ident, a in ents.items():
            if a.get("type") == "obstacle":
                gap = a["distance"] - rr - a["radius"]
                if ident not in nearest or gap < nearest[ident][0]:
                    nearest[ident] = (gap, a["angle"])
    return min(g for g, _ in nearest.values()), {k: a for k, (_, a) in nearest.items()}


def test_pug_plan_keeps_the_safety_margin_and_figure1s_sides(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    from pug_agent.language.printer import number
    from pug_sim.world import load_world, percepts

    # the repository's scenes: Table 1's percepts, and Figure 1's world as the robot first sees it
    world = load_world(ROBOT2D / "scenes" / "figure1.world.lisp")
    seen = tmp_path / "figure1.percepts.lisp"
    lines = []
    for e in percepts(world):
        attrs = " ".join(f"^{k} {v if isinstance(v, str) else number(v)}" for k, v in e.attrs.items())
        lines.append(f"({e.type} ^id {e.id} {attrs})")
    seen.write_text("\n".join(lines) + "\n")
    for scene in (TABLE1, seen):
        code, out = _run(capsys, "plan", str(ROBOT2D), "--percepts", str(scene), "--json")
        assert code == 0
        data = json.loads(out)
        gap, sides = _clearance_and_sides(data)
        assert gap >= 0.1, (scene.name, gap)
        assert sides["O1"] < 0 < sides["O2"]  # left of O1, right of O2
