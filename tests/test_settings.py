"""Settings: ``--version``; ``-v``, ``-q``, ``--log-level`` and ``PUG_LOG_LEVEL`` on every command; the
Zenoh flags from ``PUG_*`` variables; ``pug.toml``; and the precedence flags > environment > file >
defaults (docs/configuration.md)."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import pytest

import pug_agent
from pug_agent import cli
from pug_agent.settings import ENVIRONMENT, SETTINGS_VARIABLE, Sources, nodes
from pug_agent.transport.session import config_from_args

from .conftest import ROOT


def parse(argv: list[str], tmp_path: Path, env: dict[str, str] | None = None) -> argparse.Namespace:
    """``argv`` parsed with only ``env`` for environment, in an empty folder and home."""
    return cli.parse_args(argv, Sources(env=env or {}, cwd=tmp_path, home=tmp_path))


def leaf_commands() -> list[tuple[str, ...]]:
    return [n.path for n in nodes(cli.build_parser()) if n.path and n.get_default("func") is not None]


# --------------------------------------------------------------------------- version and verbosity


def test_version_is_the_distribution_s(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        cli.main(["--version"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"pug {pug_agent.__version__} (pug-agent;")
    assert pug_agent.__version__ != "0+unknown"  # the installed distribution's


def test_every_command_is_looked_at() -> None:
    assert {("agent",), ("log", "record"), ("status",), ("router",), ("run",)} <= set(leaf_commands())


@pytest.mark.parametrize("command", leaf_commands(), ids=" ".join)
def test_every_command_takes_verbosity_and_settings(
    command: tuple[str, ...], capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit):
        cli.main([*command, "--help"])
    text = capsys.readouterr().out
    for flag in ("-v, --verbose", "-q, --quiet", "--log-level LEVEL", "--settings FILE"):
        assert flag in text, (command, flag)


def test_the_log_level_in_force(tmp_path: Path) -> None:
    assert parse(["status"], tmp_path).log_level == "WARNING"  # a tool
    assert parse(["agent"], tmp_path).log_level == "INFO"  # a daemon
    assert parse(["agent", "-v"], tmp_path).log_level == "DEBUG"
    assert parse(["-v", "status"], tmp_path).log_level == "INFO"  # before the command too
    assert parse(["status", "-vv"], tmp_path).log_level == "DEBUG"
    assert parse(["agent", "-q"], tmp_path).log_level == "WARNING"
    assert parse(["status", "-qqq"], tmp_path).log_level == "ERROR"  # no further
    assert parse(["sim", "--log-level", "error"], tmp_path).log_level == "ERROR"
    env = {"PUG_LOG_LEVEL": "debug"}
    assert parse(["plan", "kb", "--percepts", "p"], tmp_path, env).log_level == "DEBUG"
    assert parse(["agent", "--log-level", "ERROR"], tmp_path, env).log_level == "ERROR"  # the flag wins
    assert parse(["agent", "-q"], tmp_path, env).log_level == "INFO"  # -q from the level in force


def test_verbose_shows_what_the_default_level_hides(caplog: pytest.LogCaptureFixture) -> None:
    # pug status logs at INFO what it asks; only -v shows it (the commands log through the "pug" loggers)
    argv = ["status", "--mode", "peer", "--timeout", "0.1"]
    assert cli.main(argv) == 1
    assert not [r for r in caplog.records if "asking" in r.getMessage()]
    assert cli.main([*argv, "-v"]) == 1
    assert [r for r in caplog.records if "asking" in r.getMessage()]


# --------------------------------------------------------------------------- environment


def test_every_zenoh_flag_has_its_variable(tmp_path: Path) -> None:
    env = {
        "PUG_MODE": "client",
        "PUG_CONNECT": "tcp/127.0.0.1:7001 tcp/127.0.0.1:7002",
        "PUG_LISTEN": "tcp/127.0.0.1:7003",
        "PUG_CONFIG": "/etc/pug/agent.json5",
        "PUG_NO_MULTICAST_SCOUTING": "yes",
        "PUG_CFG": "'transport/link/tx/lease:2000' 'timestamping/enabled:true'",
        "PUG_INSECURE": "1",
        "PUG_ROBOT": "R7",
    }
    args = parse(["agent"], tmp_path, env)
    assert args.mode == "client"
    assert args.connect == ["tcp/127.0.0.1:7001", "tcp/127.0.0.1:7002"]
    assert args.listen == ["tcp/127.0.0.1:7003"] and args.config == "/etc/pug/agent.json5"
    assert args.no_multicast_scouting is True and args.insecure is True
    assert args.cfg == ["transport/link/tx/lease:2000", "timestamping/enabled:true"]
    assert args.robot == "R7"
    agent = next(n for n in nodes(cli.build_parser()) if n.path == ("agent",))
    groups = [g for g in agent._action_groups if (g.title or "").startswith("zenoh")]
    zenoh_flags = {a.option_strings[0].lstrip("-") for g in groups for a in g._group_actions}
    documented = {v.option for v in ENVIRONMENT}
    assert zenoh_flags <= documented  # every Zenoh flag has its variable


def test_a_flag_replaces_the_variable_s_list_and_an_empty_variable_is_unset(tmp_path: Path) -> None:
    env = {"PUG_CONNECT": "tcp/127.0.0.1:7001", "PUG_CONFIG": "", "PUG_ROBOT": ""}
    args = parse(["sim", "--connect", "tcp/127.0.0.1:7009"], tmp_path, env)
    assert args.connect == ["tcp/127.0.0.1:7009"]  # not appended to the variable's
    assert args.config is None and args.robot is None


@pytest.mark.parametrize(
    ("env", "message"),
    [
        ({"PUG_MODE": "router"}, "PUG_MODE: 'router' is not one of peer, client"),
        ({"PUG_INSECURE": "maybe"}, "PUG_INSECURE: expected 1 or 0"),
        ({"PUG_LOG_LEVEL": "loud"}, "PUG_LOG_LEVEL: expected one of DEBUG, INFO, WARNING, ERROR"),
        ({"PUG_CFG": "'unterminated"}, "PUG_CFG: No closing quotation"),
    ],
)
def test_a_bad_variable_is_an_error_that_names_it(
    env: dict[str, str], message: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    assert cli.main(["status"]) == 2
    assert message in capsys.readouterr().err


# --------------------------------------------------------------------------- the settings file

SETTINGS = """\
# every command that has the option
connect = ["tcp/127.0.0.1:7101"]
log-level = "ERROR"

[agent]
state-rate = 10
robot = "R5"
no-multicast-scouting = true
cfg = ["transport/link/tx/lease:3000"]

[log.record]
out = "/var/lib/pug/R5.mcap"

[sim]
noise = [0.1, 2]
"""


def test_precedence_flags_then_environment_then_file_then_defaults(tmp_path: Path) -> None:
    (tmp_path / "pug.toml").write_text(SETTINGS)
    # the file over the defaults; the command's table over the top
    args = parse(["agent"], tmp_path)
    assert args.settings == tmp_path / "pug.toml"
    assert (args.state_rate, args.robot, args.connect) == (10.0, "R5", ["tcp/127.0.0.1:7101"])
    assert args.monitor_rate == 10.0 and args.listen is None  # defaults where the file says nothing
    assert args.no_multicast_scouting is True and args.cfg == ["transport/link/tx/lease:3000"]
    assert args.log_level == "ERROR"
    assert parse(["log", "record"], tmp_path).out == "/var/lib/pug/R5.mcap"
    assert parse(["sim"], tmp_path).noise == [0.1, 2.0]
    assert parse(["status"], tmp_path).connect == ["tcp/127.0.0.1:7101"]  # the top applies to all
    assert parse(["status"], tmp_path).robot == "R1"  # [agent] does not
    # the environment over the file
    env = {"PUG_ROBOT": "R6", "PUG_CONNECT": "tcp/127.0.0.1:7102", "PUG_LOG_LEVEL": "INFO"}
    args = parse(["agent"], tmp_path, env)
    assert (args.robot, args.connect, args.log_level, args.state_rate) == (
        "R6", ["tcp/127.0.0.1:7102"], "INFO", 10.0
    )  # fmt: skip
    # flags over both
    args = parse(
        ["agent", "--robot", "R8", "--state-rate", "30", "--connect", "tcp/127.0.0.1:7103"], tmp_path, env
    )
    assert (args.robot, args.state_rate, args.connect) == ("R8", 30.0, ["tcp/127.0.0.1:7103"])


def test_which_file_is_read(tmp_path: Path) -> None:
    home, cwd = tmp_path / "home", tmp_path / "work"
    (home / ".config" / "pug").mkdir(parents=True)
    cwd.mkdir()
    (home / ".config" / "pug" / "pug.toml").write_text('robot = "HOME"\n')
    explicit = tmp_path / "other.toml"
    explicit.write_text('robot = "EXPLICIT"\n')

    def robot(argv: list[str], env: dict[str, str]) -> str:
        return str(cli.parse_args(["status", *argv], Sources(env=env, cwd=cwd, home=home)).robot)

    assert robot([], {}) == "HOME"
    (cwd / "pug.toml").write_text('robot = "HERE"\n')
    assert robot([], {}) == "HERE"
    assert robot([], {SETTINGS_VARIABLE: str(explicit)}) == "EXPLICIT"
    assert robot(["--settings", str(explicit)], {SETTINGS_VARIABLE: str(cwd / "pug.toml")}) == "EXPLICIT"
    assert robot([], {SETTINGS_VARIABLE: ""}) == "R1"  # set and empty: no file
    xdg = tmp_path / "xdg"
    (xdg / "pug").mkdir(parents=True)
    (xdg / "pug" / "pug.toml").write_text('robot = "XDG"\n')
    (cwd / "pug.toml").unlink()
    assert robot([], {"XDG_CONFIG_HOME": str(xdg)}) == "XDG"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[agnet]\nrobot = 'R1'\n", "[agnet] is not a pug command"),
        ("[agent]\nstate-rat = 10\n", "[agent]: 'state-rat' is not an option of pug agent"),
        ("frobnicate = 1\n", "'frobnicate' is not an option of any pug command"),
        ("[agent]\nstate-rate = 'fast'\n", "[agent] state-rate: invalid value 'fast'"),
        ("[agent]\nstate-rate = true\n", "[agent] state-rate: expected a number, got True"),
        ("[agent]\nno-multicast-scouting = 'yes'\n", "expected true or false"),
        ("[sim]\nnoise = [1]\n", "[sim] noise: expected 2 values, got 1"),
        ("[agent]\nmode = 'router'\n", "[agent] mode: 'router' is not one of peer, client"),
        ("log-level = 'LOUD'\n", "log-level: expected one of DEBUG, INFO, WARNING, ERROR"),
        ("robot = \n", "not TOML"),
    ],
)
def test_a_bad_file_is_an_error_that_names_the_file_and_the_key(
    text: str, message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "pug.toml"
    path.write_text(text)
    # a command that does not read these options: the whole file is checked, whichever command runs
    assert cli.main(["check", str(ROOT / "knowledge" / "robot2d"), "--settings", str(path)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and message in err, err


def test_a_missing_settings_file_is_an_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["status", "--settings", str(tmp_path / "none.toml")]) == 2
    assert f"settings file {tmp_path / 'none.toml'}: No such file" in capsys.readouterr().err


def test_a_daemon_runs_as_its_settings_file_says(tmp_path: Path) -> None:
    """pug agent takes its robot and its endpoint from pug.toml: its token appears there."""
    import signal
    import subprocess
    import sys

    import zenoh

    from pug_agent.transport.session import endpoint, free_tcp_port, loopback_config
    from tests import routes

    port = free_tcp_port()
    path = tmp_path / "pug.toml"
    path.write_text(f'[agent]\nrobot = "R9"\nlisten = ["{endpoint(port)}"]\n')
    argv = [sys.executable, "-m", "pug_agent.cli", "agent", "--settings", str(path)]
    with zenoh.open(loopback_config([], [endpoint(port)])) as session:
        agent = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            routes.token(session, "pug/R9/alive/agent")
        finally:
            agent.send_signal(signal.SIGINT)  # its own PID
            _, err = agent.communicate(timeout=30)
    assert agent.returncode == 0, err


# --------------------------------------------------------------------------- documented


def test_the_variables_are_documented_in_one_table() -> None:
    text = (ROOT / "docs" / "configuration.md").read_text()
    rows = re.findall(r"^\| `(PUG_[A-Z_]+)` \| `--([a-z-]+)`", text, re.MULTILINE)
    assert rows == [(v.name, v.option) for v in ENVIRONMENT]
    assert "flags > environment > file > defaults" in text


def test_the_zenoh_config_applies_under_the_flags(tmp_path: Path) -> None:
    # a variable for the Zenoh configuration file, and a flag on top of what the file says
    zconf = tmp_path / "z.json5"
    zconf.write_text('{ mode: "peer", scouting: { multicast: { enabled: false } } }\n')
    args = parse(["status", "--connect", "tcp/127.0.0.1:7201"], tmp_path, {"PUG_CONFIG": str(zconf)})
    conf = config_from_args(args)
    assert conf.get_json("mode") == '"peer"'  # the file's mode, over the tools' default of client
    assert conf.get_json("connect/endpoints") == '["tcp/127.0.0.1:7201"]'
