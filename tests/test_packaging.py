"""What a newcomer meets before running anything: the distribution's name, its licence, ignored outputs,
and output piped into a reader that stops early."""

from __future__ import annotations

import subprocess
import sys
import tomllib

import pytest

from pug_agent.cli import EXIT_PIPE

from .conftest import ROBOT2D, ROOT, TABLE1

PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_the_distribution_has_a_name_of_its_own_and_the_docs_use_it() -> None:
    # "pug" on the package index is an unrelated package; the command stays `pug`
    name = PYPROJECT["project"]["name"]
    assert name == "pug-agent"
    assert PYPROJECT["project"]["scripts"] == {"pug": "pug_agent.cli:main"}
    for path in [ROOT / "docs" / "planning.md", ROOT / "pug_agent" / "planning" / "cli.py"]:
        text = path.read_text()
        assert "'pug[" not in text and f"'{name}[plot]'" in text, path


def test_setup_brings_the_plot_extra_the_demo_and_docs_use() -> None:
    setup = (ROOT / "scripts" / "setup.sh").read_text()
    assert 'extras="${1:-plot}"' in setup
    assert "plot" in PYPROJECT["project"]["optional-dependencies"]


def test_the_licence_is_an_spdx_expression_with_its_file() -> None:
    # a table (`{ text = "MIT" }`) makes setuptools warn that it is deprecated
    assert PYPROJECT["project"]["license"] == "MIT"
    assert "setuptools>=77" in PYPROJECT["build-system"]["requires"]
    assert "MIT License" in (ROOT / "LICENSE").read_text()


def test_run_outputs_are_ignored_by_git() -> None:
    from pug_sim.run import default_out_dir

    top = default_out_dir().parts[0]
    assert f"/{top}/" in (ROOT / ".gitignore").read_text().split()


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", str(ROBOT2D), "--percepts", str(TABLE1), "--intentions", "(move-to R1 O3)",
         "--steps", "50"],
        ["plan", str(ROBOT2D), "--percepts", str(TABLE1), "--json"],
        ["check", str(ROBOT2D)],
    ],
    ids=["simulate", "plan-json", "check"],
)  # fmt: skip
def test_output_into_a_closed_pipe_stops_quietly(argv: list[str]) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "pug_agent.cli", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # the reader is gone before anything was written, as `| head` ends
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == EXIT_PIPE, err
    assert "Traceback" not in err and "BrokenPipeError" not in err, err
