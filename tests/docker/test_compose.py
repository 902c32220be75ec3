"""The container files, checked without a Docker engine (``scripts/test-containers.sh`` runs them).

Every service's command must be one the `pug` command line accepts, with the Zenoh flags the
project's tests use (peer mode, multicast scouting off, explicit endpoints), and the services must
form a full mesh, since Zenoh peers do not relay for each other.  `compose.yaml` says it is not
secured (`--insecure`, which protected mode requires for its listen on 0.0.0.0); `compose.secure.yaml`
runs each daemon with its role's configuration of a profile made by its `secure` service, and needs no
`--insecure`.  Each daemon's health
check is a `pug status --check` of that daemon's process name; the daemons restart on failure; the
image copies only the built environment from its build stage.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path
from typing import Any

import pytest
import yaml

from pug_agent.cli import parse_args
from pug_agent.logger import PROCESS as LOG_PROCESS
from pug_agent.runtime.agent_node import PROCESS as AGENT_PROCESS
from pug_agent.transport.protected import UnprotectedError, is_secured
from pug_agent.transport.security import init_profile
from pug_agent.transport.session import config_from_args
from pug_sim.node import PROCESS as SIM_PROCESS

from ..conftest import ROOT

DOCKER = ROOT / "docker"
DAEMONS = ("logger", "agent", "sim")
ROLE = {"logger": "log", "agent": "agent", "sim": "sim"}


def _load(name: str) -> dict[str, Any]:
    data = yaml.safe_load((DOCKER / name).read_text())
    assert isinstance(data, dict)
    return data


@pytest.fixture(scope="module")
def compose() -> dict[str, Any]:
    return _load("compose.yaml")


@pytest.fixture(scope="module")
def secure() -> dict[str, Any]:
    return _load("compose.secure.yaml")


def parse(command: list[str]) -> argparse.Namespace:
    return parse_args([str(c) for c in command])


def test_each_daemon_command_is_a_valid_pug_command(compose: dict[str, Any]) -> None:
    for name in DAEMONS:
        args = parse(compose["services"][name]["command"])
        assert args.robot == "R1"
        assert args.mode == "peer"
        assert args.no_multicast_scouting is True
        assert args.listen == ["tcp/0.0.0.0:7447"]


def test_the_services_form_a_full_mesh(compose: dict[str, Any]) -> None:
    before: list[str] = []
    for name in DAEMONS:
        args = parse(compose["services"][name]["command"])
        connects = sorted(args.connect or [])
        assert connects == sorted(f"tcp/{b}:7447" for b in before), name
        before.append(name)


def test_the_image_takes_its_base_as_a_build_argument(compose: dict[str, Any]) -> None:
    text = (DOCKER / "Dockerfile").read_text()
    assert re.search(r"^ARG BASE=\S+", text, re.M)
    assert re.search(r"^FROM \$\{BASE\}", text, re.M)
    for name in DAEMONS:
        service = compose["services"][name]
        assert service["build"]["args"]["BASE"].startswith("${PUG_BASE")
        assert service["pull_policy"] in ("build", "never")  # no registry to pull from


def test_the_plain_file_is_insecure_on_purpose(compose: dict[str, Any]) -> None:
    for name in DAEMONS:
        command = [str(c) for c in compose["services"][name]["command"]]
        assert parse(command).insecure is True
        config_from_args(parse(command))
        without = [c for c in command if c != "--insecure"]
        with pytest.raises(UnprotectedError):  # the flag is what lets it listen on 0.0.0.0
            config_from_args(parse(without))
    assert "--insecure" in (DOCKER / "compose.yaml").read_text().split("services:")[0]  # and it says why


def test_the_secured_variant_makes_its_profile_first(secure: dict[str, Any]) -> None:
    init = secure["services"]["secure"]
    args = parse(init["command"])
    assert (args.command, args.secure_command, args.dir) == ("secure", "init", "/secure")
    assert args.keep is True  # a second `up` keeps the authority
    assert set(args.host) >= set(DAEMONS)  # peers connect by service name and check it
    assert args.ca_key is not None and not args.ca_key.startswith("/secure/")
    ca_volume = args.ca_key.rsplit("/", 1)[0]
    for name in (*DAEMONS, "tools"):
        service = secure["services"][name]
        assert "secure:/secure:ro" in service["volumes"], name
        assert not any(v.endswith(":" + ca_volume) for v in service["volumes"]), name
    for name in DAEMONS:
        after = secure["services"][name]["depends_on"]["secure"]
        assert after == {"condition": "service_completed_successfully"}


def test_the_secured_daemons_run_their_roles_over_tls(secure: dict[str, Any], tmp_path: Path) -> None:
    # the profile the `secure` service would make, in a folder of this machine instead of /secure
    init = parse(secure["services"]["secure"]["command"])
    profile = init_profile(tmp_path / "secure", hosts=init.host)
    before: list[str] = []
    for name in DAEMONS:
        command = [str(c) for c in secure["services"][name]["command"]]
        args = parse(command)
        assert args.robot == "R1" and args.mode == "peer" and args.no_multicast_scouting is True
        assert args.insecure is False
        assert args.config == f"/secure/{ROLE[name]}.json5"
        assert args.listen == ["tls/0.0.0.0:7447"]
        assert sorted(args.connect or []) == sorted(f"tls/{b}:7447" for b in before), name
        before.append(name)
        args.config = str(profile.config(ROLE[name]))
        assert is_secured(config_from_args(args))  # protected mode accepts the listen on 0.0.0.0


# --------------------------------------------------------------------------- health and restarts

PROCESS = {"logger": LOG_PROCESS, "agent": AGENT_PROCESS, "sim": SIM_PROCESS}


def seconds(duration: str) -> float:
    """A compose duration such as ``10s`` or ``1m30s``, in seconds."""
    parts = re.fullmatch(r"(?:(\d+)m)?(?:(\d+)s)?", duration)
    assert parts and duration, f"not a duration: {duration!r}"
    return 60.0 * int(parts[1] or 0) + int(parts[2] or 0)


def test_each_daemon_checks_its_own_health(compose: dict[str, Any]) -> None:
    for name in DAEMONS:
        service = compose["services"][name]
        health = service["healthcheck"]
        assert health["test"][:2] == ["CMD", "pug"], name  # exec form: no shell in between
        check = parse(health["test"][2:])
        assert check.func.__name__ == "cmd_status"
        assert check.check == PROCESS[name], name  # the name the daemon answers its status query with
        assert check.robot == parse(service["command"]).robot
        # a Zenoh client on the daemon's own endpoint, in its container: it answers from there
        (listen,) = parse(service["command"]).listen
        assert check.mode == "client" and check.no_multicast_scouting
        assert check.connect == [listen.replace("0.0.0.0", "127.0.0.1")]
        # the check gives up before the engine kills it, and tries only once the daemon had time to start
        assert check.timeout < seconds(health["timeout"])
        assert seconds(health["start_period"]) >= 10 and health["retries"] >= 1


def test_the_daemons_restart_on_failure_and_one_off_tools_do_not(compose: dict[str, Any]) -> None:
    for name in DAEMONS:
        assert compose["services"][name]["restart"] == "on-failure", name
    tools = compose["services"]["tools"]
    assert "restart" not in tools and "healthcheck" not in tools  # `run --rm` refuses a restart policy


def test_the_test_script_can_build_its_own_image_tag(compose: dict[str, Any]) -> None:
    for name in (*DAEMONS, "tools"):
        assert compose["services"][name]["image"] == "${PUG_IMAGE:-pug:local}"


# --------------------------------------------------------------------------- the image


def stages(text: str) -> list[list[str]]:
    """The Dockerfile's instructions (continuation lines joined, comments dropped), stage by stage."""
    kept = "\n".join(ln for ln in text.splitlines() if not ln.lstrip().startswith("#"))
    joined = re.sub(r"\\\n", " ", kept)
    out: list[list[str]] = []
    for line in (ln.strip() for ln in joined.splitlines()):
        if line.startswith("FROM "):
            out.append([])
        if line and out:
            out[-1].append(line)
    return out


def test_the_image_holds_the_environment_only() -> None:
    """Wheels and sources are copied into the build stage only; the image copies the built venv."""
    build, final = stages((DOCKER / "Dockerfile").read_text())
    assert build[0] == "FROM ${BASE} AS build"
    assert any(i.startswith("COPY docker/wheels/") for i in build)
    copies = [i for i in final if i.startswith(("COPY", "ADD"))]
    assert copies == ["COPY --from=build /opt/pug /opt/pug"]
    assert any("pip uninstall" in i for i in build)  # nothing installs at run time


def test_the_build_context_holds_every_copied_path() -> None:
    """``.dockerignore`` is an allowlist: each path the Dockerfile copies from the context is in it."""
    allowed = {
        ln[1:].rstrip("/")
        for ln in (ROOT / ".dockerignore").read_text().splitlines()
        if ln.startswith("!")
    }
    assert "*" in (ROOT / ".dockerignore").read_text().splitlines()
    build, _ = stages((DOCKER / "Dockerfile").read_text())
    sources = [
        src.rstrip("/")
        for i in build
        if i.startswith("COPY ") and "--from" not in i
        for src in i.split()[1:-1]
    ]
    assert sources and set(sources) <= allowed, set(sources) - allowed


def test_the_secured_daemons_check_their_health_with_the_tools_role(secure: dict[str, Any]) -> None:
    for name in DAEMONS:
        service = secure["services"][name]
        assert service["restart"] == "on-failure", name
        health = service["healthcheck"]
        assert health["test"][:2] == ["CMD", "pug"], name
        check = parse(health["test"][2:])
        assert check.func.__name__ == "cmd_status" and check.check == PROCESS[name], name
        assert check.config == "/secure/tools.json5"  # a reader's role: it may query, never put
        assert check.connect == [f"tls/{name}:7447"]  # the name its certificate holds
        assert check.mode == "client" and check.insecure is False
        assert check.timeout < seconds(health["timeout"])


def test_the_fleet_reaches_its_planner_service_through_the_router() -> None:
    fleet = _load("compose.fleet.yaml")["services"]
    router = parse(fleet["router"]["command"])
    assert router.listen == ["tcp/0.0.0.0:7447"] and router.insecure is True
    services = set()
    robots = []
    for name, service in fleet.items():
        if name in ("router", "tools"):
            continue
        args = parse(service["command"])
        # a client of the router alone: it needs no endpoint of its own, nor to know where the others are
        assert (args.mode, args.connect, args.listen) == ("client", ["tcp/router:7447"], None), name
        assert "router" in service["depends_on"], name
        config_from_args(args)  # protected mode accepts it without --insecure
        if args.command == "planner":
            services.add(args.service)
        elif args.command == "agent":
            robots.append(args.robot)
            assert args.planner_at in services, name  # a planner service started before it
    assert len(robots) >= 2 and len(set(robots)) == len(robots)
    sims = sorted(parse(s["command"]).robot for n, s in fleet.items() if n.startswith("sim"))
    assert sims == sorted(robots)
