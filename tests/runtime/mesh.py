"""Daemons as child processes on a loopback Zenoh mesh, for the live tests.

The test's own session listens first; every child listens on its own port and
connects to all the endpoints before it, so the mesh is complete without
multicast.  Children are stopped by their PIDs only (SIGINT, then SIGTERM,
then SIGKILL), whatever the test's outcome.  Waits are on liveliness tokens
and conditions, with bounds, never sleeps.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh

from pug_agent.runtime.run import Child, _zenoh_flags
from pug_agent.transport.session import endpoint, free_tcp_port, loopback_config
from tests import routes

PUG = [sys.executable, "-m", "pug_agent.cli"]


class Mesh:
    def __init__(self, out: Path) -> None:
        self.out = out
        own = endpoint(free_tcp_port())
        self.endpoints = [own]
        self.session = zenoh.open(loopback_config([own], []))
        self.children: list[Child] = []
        self._alive: set[str] = set()
        self._cond = threading.Condition()
        self._liveliness = self.session.liveliness().declare_subscriber(
            "pug/*/alive/*", self._on_alive, history=True
        )

    def _on_alive(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        with self._cond:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(key)
            else:
                self._alive.discard(key)
            self._cond.notify_all()

    def spawn(
        self, name: str, args: list[str], *, wait_for: str | None = None, timeout: float = 20.0
    ) -> Child:
        """Start ``pug ARGS`` meshed with everything before it; wait for its token ``pug/R/alive/P``."""
        listen = endpoint(free_tcp_port())
        child = Child(name, [*PUG, *args, *_zenoh_flags(listen, self.endpoints)], self.out / f"{name}.txt")
        child.start()
        self.endpoints.append(listen)
        self.children.append(child)
        if wait_for is not None:
            assert self.wait(lambda alive: wait_for in alive, timeout), (
                f"{name} did not start:\n{child.tail()}"
            )
        return child

    def spawn_argv(self, name: str, argv: list[str]) -> Child:
        """Start any program; it is given ``--connect`` to every endpoint of the mesh."""
        connect = [x for ep in self.endpoints for x in ("--connect", ep)]
        child = Child(name, [*argv, *connect], self.out / f"{name}.txt")
        child.start()
        self.children.append(child)
        return child

    def wait(self, pred: Callable[[set[str]], bool], timeout: float) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: pred(self._alive), timeout)

    def alive(self) -> set[str]:
        with self._cond:
            return set(self._alive)

    def status(self, robot: str, process: str) -> dict[str, Any]:
        """The process's status, the query retried until it answers (bounded)."""
        return routes.wire_status(self.session, robot, process)

    def close(self) -> None:
        for child in reversed(self.children):
            child.stop()
        self._liveliness.undeclare()
        self.session.close()
