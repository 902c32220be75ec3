from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from pug_agent.transport.session import endpoint, free_tcp_port, loopback_config

from .mesh import Mesh


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers",
        "live: starts pug daemons as child processes on loopback Zenoh (bounded, a few seconds each)",
    )


@pytest.fixture
def sessions() -> Iterator[tuple[zenoh.Session, zenoh.Session]]:
    """Two loopback peers: (the agent's session, the test's session)."""
    port = free_tcp_port()
    with (
        zenoh.open(loopback_config([endpoint(port)], [])) as agent_session,
        zenoh.open(loopback_config([], [endpoint(port)])) as test_session,
    ):
        yield agent_session, test_session


@pytest.fixture
def mesh(tmp_path: Path) -> Iterator[Mesh]:
    """Daemons as child processes on a loopback mesh, stopped by PID at the end."""
    m = Mesh(tmp_path)
    try:
        yield m
    finally:
        m.close()
