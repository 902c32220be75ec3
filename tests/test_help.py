"""Every command's ``--help``: a description, each default shown, each repeatable option saying so."""

from __future__ import annotations

import argparse

import pytest

from pug_agent import cli
from pug_agent.settings import Parser, nodes, own_options

COMMANDS = [n for n in nodes(cli.build_parser()) if n.path]


def _shown(default: object) -> list[str]:
    if isinstance(default, float):
        return [f"{default:g}", str(default)]
    if isinstance(default, (list, tuple)):
        return [" ".join(_shown(d)[0] for d in default)]
    return [str(default)]


def test_every_command_is_looked_at() -> None:
    names = {" ".join(n.path) for n in COMMANDS}
    assert {"agent", "sim", "log record", "status", "watch", "router", "plan", "secure init", "run"} <= names


@pytest.mark.parametrize("node", COMMANDS, ids=[" ".join(n.path) for n in COMMANDS])
def test_every_command_has_a_description(node: Parser) -> None:
    assert node.description and len(node.description) > 40, f"pug {' '.join(node.path)}"


@pytest.mark.parametrize("node", COMMANDS, ids=[" ".join(n.path) for n in COMMANDS])
def test_every_option_s_help_says_its_default_and_whether_it_repeats(node: Parser) -> None:
    for action in own_options(node):
        _, default = node.kept[action.dest]
        text = action.help or ""
        assert text, action.option_strings
        if isinstance(action, argparse._AppendAction):
            assert "repeatable" in text, action.option_strings
        if default in (None, False, [], "", argparse.SUPPRESS) or isinstance(
            action, argparse._StoreTrueAction
        ):
            continue
        assert any(s in text for s in _shown(default)) or "default" in text, (action.option_strings, text)


def test_plan_max_rounds_says_what_it_bounds(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        cli.main(["plan", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--max-rounds N rounds of repair" in text
    assert "--threshold X veracity at which a belief is held (0.5)" in text
