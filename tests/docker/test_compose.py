"""The container files, checked without a Docker engine (none runs on these machines).

Every service's command must be one the `pug` command line accepts, with the Zenoh flags the
project's tests use (peer mode, multicast scouting off, explicit endpoints), and the services must
form a full mesh, since Zenoh peers do not relay for each other.  `compose.yaml` says it is not
secured (`--insecure`, which protected mode requires for its listen on 0.0.0.0); `compose.secure.yaml`
runs each daemon with its role's configuration of a profile made by its `secure` service, and needs no
`--insecure`.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path
from typing import Any

import pytest
import yaml

from pug_agent.cli import build_parser
from pug_agent.transport.protected import UnprotectedError, is_secured
from pug_agent.transport.security import init_profile
from pug_agent.transport.session import config_from_args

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
    return build_parser().parse_args([str(c) for c in command])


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
