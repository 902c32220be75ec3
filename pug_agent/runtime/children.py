"""Child processes on a loopback Zenoh mesh: started in order, waited on by liveliness token, stopped
by PID.

What ``pug run`` does with the simulator, the agent and the logger, what the live tests and the
benchmarks do with the daemons they need: the starting process opens a session that listens first;
each child listens on a free port of its own and connects to every endpoint before it (so the mesh is
complete without multicast scouting), and is *started* once its liveliness token
``pug/<robot>/alive/<process>`` is seen, or failed when it exits first.  Children run in their own
sessions (a Ctrl-C reaches the starting process only, which stops them in its own order) and get
SIGTERM if the starting process dies.  Only the PIDs started here are ever signalled: SIGINT, then
SIGTERM, then SIGKILL, each after a bounded wait.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from pug_agent.errors import PugError

log = logging.getLogger("pug.children")

START_TIMEOUT = 20.0  # seconds for a child to declare its liveliness token
STOP_TIMEOUT = 5.0  # seconds for a child to exit after each signal, before the next one
ALIVE_KEYS = "pug/*/alive/*"


def mesh_flags(listen: str, connect: Sequence[str], config: Path | None = None) -> list[str]:
    """The Zenoh flags of a child: a peer listening on ``listen``, connecting to ``connect``."""
    flags = ["--mode", "peer", "--no-multicast-scouting", "--listen", listen]
    for c in connect:
        flags += ["--connect", c]
    # always a --config, empty for none: the parent's Zenoh settings (a PUG_CONFIG, a pug.toml) are not
    # the child's, whose place in the mesh is given here
    return [*flags, "--config", "" if config is None else str(config)]


def _pdeathsig() -> None:  # runs in the child between fork and exec
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


@dataclass
class Child:
    """One child process, its output in a file (None: the starting process's stdout and stderr)."""

    name: str
    argv: list[str]
    output: Path | None
    proc: subprocess.Popen[bytes] | None = None
    _file: IO[bytes] | None = field(default=None, repr=False)

    def start(self) -> None:
        self._file = None if self.output is None else self.output.open("wb")
        self.proc = subprocess.Popen(
            self.argv,
            stdin=subprocess.DEVNULL,
            stdout=self._file,
            stderr=None if self._file is None else subprocess.STDOUT,
            start_new_session=True,
            preexec_fn=_pdeathsig if sys.platform.startswith("linux") else None,
        )

    @property
    def pid(self) -> int | None:
        return None if self.proc is None else self.proc.pid

    @property
    def returncode(self) -> int | None:
        return None if self.proc is None else self.proc.poll()

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self, timeout: float = STOP_TIMEOUT) -> int | None:
        """SIGINT, then SIGTERM, then SIGKILL, to this child's PID only; its exit code."""
        p = self.proc
        if p is None:
            return None
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if p.poll() is not None:
                break
            with contextlib.suppress(ProcessLookupError):
                p.send_signal(sig)
            try:
                p.wait(timeout)
            except subprocess.TimeoutExpired:
                log.warning("%s (pid %d) ignored %s", self.name, p.pid, sig.name)
        if self._file is not None:
            self._file.close()
        return p.returncode

    def tail(self, lines: int = 15) -> str:
        if self.output is None:
            return ""
        try:
            text = self.output.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])


class ChildError(PugError):
    """A child that did not start, or exited while it should have run."""

    def __init__(self, child: Child, what: str) -> None:
        super().__init__(f"{child.name} (pid {child.pid}) {what}")
        self.child = child


class Children:
    """The children one process starts, meshed on loopback with its ``session``.

    ``own`` is the endpoint that session listens on; ``scheme`` the children's (``tcp``, or ``tls``
    in the secured profile); ``out`` the folder of their output files (``NAME.txt``).
    """

    def __init__(self, session: Any, own: str, out: Path, *, scheme: str = "tcp") -> None:
        self.session = session
        self.out = out
        self.scheme = scheme
        self.endpoints = [own]
        self.children: list[Child] = []
        self._alive: set[str] = set()
        self._cond = threading.Condition()
        self._liveliness = session.liveliness().declare_subscriber(ALIVE_KEYS, self._on_alive, history=True)

    def __iter__(self) -> Iterator[Child]:
        return iter(list(self.children))

    def _on_alive(self, sample: Any) -> None:
        import zenoh

        key = str(sample.key_expr)
        with self._cond:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(key)
            else:
                self._alive.discard(key)
            self._cond.notify_all()

    # ------------------------------------------------------------------ starting

    def spawn(self, name: str, argv: Sequence[str], *, config: Path | None = None) -> Child:
        """Start ``argv`` as a peer of the mesh (it listens on a new free port), without waiting."""
        from pug_agent.transport.session import endpoint, free_tcp_port

        listen = endpoint(free_tcp_port(), self.scheme)
        child = Child(name, [*argv, *mesh_flags(listen, self.endpoints, config)], self.out / f"{name}.txt")
        child.start()
        self.endpoints.append(listen)
        self.children.append(child)
        return child

    def spawn_client(self, name: str, argv: Sequence[str]) -> Child:
        """Start any program, given ``--connect`` to every endpoint of the mesh (it listens on none)."""
        connect = [x for ep in self.endpoints for x in ("--connect", ep)]
        child = Child(name, [*argv, *connect], self.out / f"{name}.txt")
        child.start()
        self.children.append(child)
        return child

    def started(
        self, child: Child, token: str, timeout: float = START_TIMEOUT, cancel: threading.Event | None = None
    ) -> bool:
        """Wait until ``token`` (``pug/<robot>/alive/<process>``) is declared: True; False when the
        child exits first, ``timeout`` passes or ``cancel`` is set."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while token not in self._alive:
                left = deadline - time.monotonic()
                if left <= 0 or not child.alive() or (cancel is not None and cancel.is_set()):
                    return False
                self._cond.wait(min(left, 0.2))  # the child's exit is polled, not signalled
        return True

    def start(
        self,
        name: str,
        argv: Sequence[str],
        token: str,
        *,
        config: Path | None = None,
        timeout: float = START_TIMEOUT,
        cancel: threading.Event | None = None,
    ) -> Child:
        """:meth:`spawn` and wait for its token; :class:`ChildError` when it does not come (unless
        ``cancel`` was set meanwhile)."""
        child = self.spawn(name, argv, config=config)
        if not self.started(child, token, timeout, cancel) and not (cancel is not None and cancel.is_set()):
            raise ChildError(child, "did not start (no liveliness token)")
        return child

    # ------------------------------------------------------------------ watching

    def wait(self, pred: Callable[[set[str]], bool], timeout: float) -> bool:
        """Wait until ``pred`` holds of the declared tokens (bounded)."""
        with self._cond:
            return self._cond.wait_for(lambda: pred(self._alive), timeout)

    def alive(self) -> set[str]:
        with self._cond:
            return set(self._alive)

    def exited(self) -> Child | None:
        """The first child that has exited, or None."""
        return next((c for c in self.children if not c.alive()), None)

    # ------------------------------------------------------------------ stopping

    def stop(self, order: Sequence[str] = (), timeout: float = STOP_TIMEOUT) -> dict[str, int | None]:
        """Stop every child, those named in ``order`` first and in that order, then the others from
        the last started (each given ``timeout`` seconds per signal); their exit codes by name."""
        rank = {name: n for n, name in enumerate(order)}
        last_first = list(reversed(self.children))
        codes: dict[str, int | None] = {}
        for c in sorted(last_first, key=lambda c: rank.get(c.name, len(rank))):
            codes[c.name] = c.stop(timeout)
        return codes

    def close(self, order: Sequence[str] = ()) -> dict[str, int | None]:
        """:meth:`stop` the children, then stop watching tokens."""
        try:
            return self.stop(order)
        finally:
            with contextlib.suppress(Exception):  # the session may be closing already
                self._liveliness.undeclare()
