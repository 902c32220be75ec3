"""The command line, in-process through main(argv)."""

from __future__ import annotations

import itertools
import json

import jsonschema
import pytest

from pug_agent.cli import main

from .conftest import FIXTURES, ROBOT2D, TABLE1
from .schema_util import validate

KB = str(ROBOT2D)
P = str(TABLE1)
INTENTIONS = "(move-to R1 O3) (turn-to R1 O3)"


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_check_ok(capsys: pytest.CaptureFixture[str]) -> None:
    from pug_agent.knowledge import load

    kb = load(KB)
    code, out, _ = run(capsys, "check", KB)
    assert code == 0
    assert f"{len(kb.concepts)} concepts, {len(kb.motives)} motives, {len(kb.skills)} skills" in out


def test_check_reports_every_error_with_location(capsys: pytest.CaptureFixture[str]) -> None:
    errors = FIXTURES / "errors"
    code, _, err = run(capsys, "check", str(errors / "several.lisp"), str(errors / "unbound_variable.lisp"))
    assert code == 2
    headlines = [line for line in err.splitlines() if ": error: " in line]
    assert len(headlines) == 4
    assert headlines[0].startswith(f"{errors / 'several.lisp'}:5:17: error: unbound variable ?q")
    assert headlines[3].startswith(f"{errors / 'unbound_variable.lisp'}:4:17: error:")


@pytest.mark.parametrize("command", ["check", "infer", "step", "simulate"])
def test_help(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main([command, "--help"])
    assert info.value.code == 0
    assert "usage: pug " + command in capsys.readouterr().out


def test_infer_json(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "infer", KB, "--percepts", P, "--json")
    assert code == 0
    data = json.loads(out)
    validate(data, "cli/infer.json")
    held = {(b["predicate"], tuple(b["id"])): b["veracity"] for b in data["beliefs"]}
    assert held[("robot-at", ("R1", "O1"))] == pytest.approx(0.855)
    assert ("robot-at", ("R1", "O3")) not in held
    assert [(g["predicate"], g["id"]) for g in data["goals"]] == [("robot-at", ["R1", "O3"])]


def test_infer_threshold(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "infer", KB, "--percepts", P, "--json", "--threshold", "0.4")
    held = {(b["predicate"], tuple(b["id"])) for b in json.loads(out)["beliefs"]}
    assert code == 0 and ("robot-at", ("R1", "O3")) in held


def test_infer_table(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "infer", KB, "--percepts", P)
    assert code == 0
    assert "(robot-facing ^id (R1 O2) ^angle 14.03)" in out and "veracity 0.922" in out


def test_step_json(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "step", KB, "--percepts", P, "--intentions", INTENTIONS, "--json")
    assert code == 0
    data = json.loads(out)
    validate(data, "cli/step.json")
    assert [i["skill"] for i in data["intentions"]] == ["move-to", "turn-to"]
    assert data["intentions"][0]["activation"] == pytest.approx(0.545)
    assert data["controls"]["R1"]["move-rate"] == pytest.approx(0.3 * 0.545)
    assert data["controls"]["R1"]["turn-rate"] == 0.0
    assert data["changes"]["O1"]["distance"] == pytest.approx(-0.3 * 0.545)
    nxt = {p["id"]: p for p in data["next_percepts"]}
    assert nxt["O3"]["attributes"]["distance"] == pytest.approx(6.0 - 0.3 * 0.545)


def test_step_schema_rejects_a_wrong_shape(capsys: pytest.CaptureFixture[str]) -> None:
    _, out, _ = run(capsys, "step", KB, "--percepts", P, "--intentions", INTENTIONS, "--json")
    data = json.loads(out)
    del data["intentions"][0]["activation"]
    with pytest.raises(jsonschema.ValidationError):
        validate(data, "cli/step.json")


def test_simulate_json(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["simulate", KB, "--percepts", P, "--intentions", INTENTIONS, "--steps", "5", "--json"]
    code, out, _ = run(capsys, *argv)
    assert code == 0
    data = json.loads(out)
    validate(data, "cli/simulate.json")
    assert len(data["steps"]) == 5
    o3 = [next(p for p in s["next_percepts"] if p["id"] == "O3") for s in data["steps"]]
    d = [p["attributes"]["distance"] for p in o3]
    assert all(b < a for a, b in itertools.pairwise(d))  # the robot closes on O3 every step
    final = next(p for p in data["final_percepts"] if p["id"] == "O3")
    assert final["attributes"]["distance"] == d[-1]


def test_simulate_shows_the_integral_and_rate_of_a_pid_skill(capsys: pytest.CaptureFixture[str]) -> None:
    heating = ROBOT2D.parent / "heating"
    scene = heating / "scenes" / "cold-room.percepts.lisp"
    argv = ["simulate", str(heating), "--percepts", str(scene), "--intentions", "(heat-pid H1 lounge)"]
    code, out, _ = run(capsys, *argv, "--steps", "3", "--json")
    assert code == 0
    data = json.loads(out)
    validate(data, "cli/simulate.json")
    terms = [s["intentions"][0] for s in data["steps"]]
    mismatches = [t["activation"] for t in terms]  # a skill's activation is its target's mismatch
    assert [t["integral"] for t in terms] == pytest.approx(list(itertools.accumulate(mismatches)))
    assert terms[0]["rate"] == 0.0 and terms[1]["rate"] == pytest.approx(mismatches[1] - mismatches[0])
    code, text, _ = run(capsys, *argv, "--steps", "1")
    assert code == 0 and f"integral {terms[0]['integral']:.3f}  rate +0.000" in text
    _, out, _ = run(capsys, "step", KB, "--percepts", P, "--intentions", INTENTIONS, "--json")
    assert all("integral" not in i for i in json.loads(out)["intentions"])  # no PID skill: no terms


def test_simulate_shows_a_composite_skill_s_parts_done_and_under_way(
    capsys: pytest.CaptureFixture[str],
) -> None:
    delivery = ROBOT2D.parent / "delivery"
    scene = delivery / "scenes" / "office.percepts.lisp"
    argv = ["simulate", str(ROBOT2D), str(delivery), "--percepts", str(scene)]
    argv += ["--intentions", "(deliver R1 P S D)"]
    code, out, _ = run(capsys, *argv, "--steps", "60", "--json")
    assert code == 0
    data = json.loads(out)
    validate(data, "cli/simulate.json")
    tops = [s["intentions"][0] for s in data["steps"]]
    assert tops[0]["done"] == [] and [p["skill"] for p in tops[0]["parts"]] == ["fetch"]
    assert tops[-1]["done"] == [1] and tops[-1]["parts"][0]["skill"] == "go-to"  # fetched: off to the place
    assert tops[-1]["parts"][0]["position"] == 2 and "integral" not in tops[-1]
    code, text, _ = run(capsys, *argv, "--steps", "1")
    assert code == 0 and "(deliver R1 P S D)  [1.000]  applicable  parts done: none" in text
    assert "\n        2 (head-for R1 S)  [0.090]  not applicable" in text


def test_bad_intention_is_an_error(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(capsys, "step", KB, "--percepts", P, "--intentions", "(fly-to R1 O3)")
    assert code == 2 and "no skill named 'fly-to'" in err
    code, _, err = run(capsys, "step", KB, "--percepts", P, "--intentions", "(move-to R1)")
    assert code == 2 and "takes 2 argument(s)" in err


def test_bad_percepts_file_names_the_place(capsys: pytest.CaptureFixture[str], tmp_path) -> None:  # type: ignore[no-untyped-def]
    bad = tmp_path / "bad.percepts.lisp"
    bad.write_text("(robot ^id R1 ^radius 0.15)\n(object ^id O1 ^distance ?d)\n")
    code, _, err = run(capsys, "infer", KB, "--percepts", str(bad))
    assert code == 2
    assert f"{bad}:2:26: error: a percept holds values, not variables, found ?d" in err


def test_check_show_code_of_a_composite_skill_shows_its_parts(capsys: pytest.CaptureFixture[str]) -> None:
    delivery = ROBOT2D.parent / "delivery"
    code, out, _ = run(capsys, "check", str(ROBOT2D), str(delivery), "--show-code", "deliver")
    assert code == 0
    assert ";; composite skill deliver, " in out and ":sequence   ((fetch ?r ?p ?s) (go-to ?r ?q))" in out
    assert "def " not in out  # no generated code of its own
