"""The systemd units of ``deploy/systemd/``, checked without systemd (none runs on these machines).

Each unit's ``ExecStart`` is expanded as systemd does (``${VAR}`` one word, ``$VAR`` split on spaces)
from its ``Environment=`` defaults, and must then be a command the ``pug`` command line accepts: the
daemon of the unit's name, restarted on failure, reading the secured profile's file for its role, the
three forming a full mesh on loopback.
"""

from __future__ import annotations

import argparse
import re
import shlex
from pathlib import Path

import pytest

from pug_agent.cli import parse_args
from pug_agent.logger import PROCESS as LOG_PROCESS
from pug_agent.runtime.agent_node import PROCESS as AGENT_PROCESS
from pug_agent.transport.session import config_from_args
from pug_sim.node import PROCESS as SIM_PROCESS

from ..conftest import ROOT

UNITS = ROOT / "deploy" / "systemd"
# the unit of each daemon, in the order they connect (each connects to those before it), and its role
DAEMONS = (("agent", AGENT_PROCESS), ("sim", SIM_PROCESS), ("log", LOG_PROCESS))

Unit = dict[str, dict[str, list[str]]]


def read_unit(path: Path) -> Unit:
    """Sections of ``key=value`` lines; a key may repeat (``Environment=``), so each has a list."""
    unit: Unit = {}
    section = None
    for number, line in enumerate(path.read_text().splitlines(), 1):
        line = line.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if m := re.fullmatch(r"\[(\w+)\]", line):
            section = unit.setdefault(m[1], {})
            continue
        key, sep, value = line.partition("=")
        assert section is not None and sep and re.fullmatch(r"[A-Za-z]+", key), f"{path}:{number}: {line}"
        section.setdefault(key, []).append(value)
    return unit


def environment(service: dict[str, list[str]]) -> dict[str, str]:
    env: dict[str, str] = {}
    for value in service.get("Environment", []):
        for assignment in shlex.split(value):
            name, sep, val = assignment.partition("=")
            assert sep, assignment
            env[name] = val
    return env


def expand(command: str, env: dict[str, str]) -> list[str]:
    """``command`` split into words as systemd does, its variables replaced."""
    words: list[str] = []
    for word in shlex.split(command):
        if m := re.fullmatch(r"\$(\w+)", word):
            words += env[m[1]].split()
        else:
            words.append(re.sub(r"\$\{(\w+)\}", lambda m: env[m[1]], word))
    return words


def exec_start(unit: Unit, **override: str) -> argparse.Namespace:
    service = unit["Service"]
    (command,) = service["ExecStart"]
    argv = expand(command, environment(service) | override)
    assert argv[0] == "/opt/pug/bin/pug"
    return parse_args(argv[1:])


@pytest.fixture(scope="module")
def units() -> dict[str, Unit]:
    return {name: read_unit(UNITS / f"pug-{name}.service") for name, _ in DAEMONS}


def test_there_is_one_unit_per_daemon_and_the_docs_name_each() -> None:
    assert sorted(p.name for p in UNITS.glob("*.service")) == sorted(f"pug-{n}.service" for n, _ in DAEMONS)
    docs = (ROOT / "deploy" / "README.md").read_text()
    for name, _ in DAEMONS:
        assert f"pug-{name}.service" in docs


def test_each_unit_runs_its_daemon_unprivileged_and_restarts_it_on_failure(units: dict[str, Unit]) -> None:
    for name, role in DAEMONS:
        service = units[name]["Service"]
        args = exec_start(units[name])
        assert args.command == name and args.robot == "R1"
        assert service["Restart"] == ["on-failure"], name
        assert service["User"] == ["pug"], name
        assert service["EnvironmentFile"] == [f"-/etc/pug/{role}.env"], name  # optional overrides
        assert units[name]["Install"]["WantedBy"] == ["multi-user.target"]


def test_each_unit_reads_the_secured_profile_for_its_role(units: dict[str, Unit]) -> None:
    folders = set()
    for name, role in DAEMONS:
        config = Path(exec_start(units[name]).config)
        assert config.name == f"{role}.json5", name
        folders.add(config.parent)
        for endpoint in [*exec_start(units[name]).listen, *(exec_start(units[name]).connect or [])]:
            assert endpoint.startswith("tls/127.0.0.1:"), (name, endpoint)
    assert folders == {Path("/etc/pug/secure")}  # one `pug secure init` folder for all three


def test_the_units_form_a_full_mesh_on_loopback(units: dict[str, Unit]) -> None:
    before: list[str] = []
    for name, _ in DAEMONS:
        args = exec_start(units[name])
        assert args.mode == "peer" and args.no_multicast_scouting
        assert sorted(args.connect or []) == sorted(before), name
        (listen,) = args.listen
        assert listen not in before
        before.append(listen)


def test_the_logger_writes_into_its_state_directory(units: dict[str, Unit]) -> None:
    service = units["log"]["Service"]
    (state,) = service["StateDirectory"]
    assert Path(exec_start(units["log"]).out).parent == Path("/var/lib") / state


def test_an_empty_config_setting_means_no_file(units: dict[str, Unit]) -> None:
    """What deploy/README.md says for a try without the secured profile: ``PUG_CONFIG=`` empty."""
    args = exec_start(units["agent"], PUG_CONFIG="")
    assert args.config == ""
    config_from_args(args)  # no file is read: a default configuration with the flags on top
