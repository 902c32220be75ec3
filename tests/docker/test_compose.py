"""The container files, checked without a Docker engine (none runs on these machines).

Every service's command must be one the `pug` command line accepts, with the Zenoh flags the
project's tests use (peer mode, multicast scouting off, explicit endpoints), and the services must
form a full mesh, since Zenoh peers do not relay for each other.
"""

from __future__ import annotations

import argparse
import re
from typing import Any

import pytest
import yaml

from pug_agent.cli import build_parser

from ..conftest import ROOT

DOCKER = ROOT / "docker"
DAEMONS = ("logger", "agent", "sim")


@pytest.fixture(scope="module")
def compose() -> dict[str, Any]:
    data = yaml.safe_load((DOCKER / "compose.yaml").read_text())
    assert isinstance(data, dict)
    return data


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
