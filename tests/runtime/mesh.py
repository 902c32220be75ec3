"""Daemons as child processes on a loopback Zenoh mesh, for the live tests.

The test's own session listens first; every child listens on its own port and
connects to all the endpoints before it, so the mesh is complete without
multicast (:class:`pug_agent.runtime.children.Children`, as ``pug run`` does).
Children are stopped by their PIDs only (SIGINT, then SIGTERM, then SIGKILL),
whatever the test's outcome.  Waits are on liveliness tokens and conditions,
with bounds, never sleeps.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh

from pug_agent.runtime.children import Child, Children
from pug_agent.transport.session import endpoint, free_tcp_port, loopback_config
from tests import routes

PUG = [sys.executable, "-m", "pug_agent.cli"]


class Mesh:
    def __init__(self, out: Path) -> None:
        self.out = out
        own = endpoint(free_tcp_port())
        self.session = zenoh.open(loopback_config([own], []))
        self.processes = Children(self.session, own, out)

    @property
    def children(self) -> list[Child]:
        return self.processes.children

    def spawn(
        self, name: str, args: list[str], *, wait_for: str | None = None, timeout: float = 20.0
    ) -> Child:
        """Start ``pug ARGS`` meshed with everything before it; wait for its token ``pug/R/alive/P``."""
        child = self.processes.spawn(name, [*PUG, *args])
        if wait_for is not None:
            assert self.processes.started(child, wait_for, timeout), f"{name} did not start:\n{child.tail()}"
        return child

    def spawn_argv(self, name: str, argv: list[str]) -> Child:
        """Start any program; it is given ``--connect`` to every endpoint of the mesh."""
        return self.processes.spawn_client(name, argv)

    def wait(self, pred: Callable[[set[str]], bool], timeout: float) -> bool:
        return self.processes.wait(pred, timeout)

    def alive(self) -> set[str]:
        return self.processes.alive()

    def status(self, robot: str, process: str) -> dict[str, Any]:
        """The process's status, the query retried until it answers (bounded)."""
        return routes.wire_status(self.session, robot, process)

    def close(self) -> None:
        self.processes.close()
        self.session.close()
