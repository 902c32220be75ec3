"""Supervision: no loop of a daemon dies silently, and a daemon that cannot go on says so by leaving.

Every loop and every handler of a daemon (``pug agent``, ``pug sim``, ``pug log``) runs its work
through a :class:`Guard`: an unexpected exception is logged (the first of a series with its traceback,
then at most one line per second), counted, kept as the guard's last error, and the loop goes on.
A guard also knows when a run started, so a run that does not return is seen as *stalled*.

A :class:`Supervisor` holds a process's guards and decides when the process cannot go on:

* a loop (not a handler) whose every run has raised for ``fatal_after`` seconds, at least
  :data:`MIN_FAILURES` runs in a row: a persistent bug, not a bad message (a bad message is a
  counted reject at the boundary and never raises here);
* a run of a loop with a ``stall_after`` limit that has not returned for longer (a deadlock, a hang);
* a supervised thread that ends, or dies, while the process is not stopping.

Then it calls ``on_fatal(reason)`` once, from the thread that saw it: the daemon withdraws its
liveliness token, makes itself safe (the agent sends a zero control) and stops; its command exits
with :data:`EXIT_FAILED`, so that compose, systemd or ``pug run`` see the failure, never a process that
looks alive and does nothing.  Handlers (Zenoh callbacks: one call per message or query) are never
fatal: whatever a message does to one, the next message is handled as usual.

``Supervisor.health()`` is the ``health`` map of a ``StatusMsg`` (``schemas/status.json``): per guard
its state (``ok``, ``failing``, ``stalled``, ``stopped``, ``failed``), errors, last error and when.

:class:`Signals` installs a daemon's signal handlers: every catchable signal whose default action
would end the process asks it to stop cleanly (so the agent always sends its final zero control);
``SIGHUP`` asks the agent to reload its knowledge instead.
"""

from __future__ import annotations

import logging
import math
import os
import signal
import threading
import time
from collections.abc import Callable
from typing import Any, TypeVar

from pug_agent.runtime.signal_relay import SignalRelay
from pug_agent.transport.codec import MAX_TEXT, LoopHealth

log = logging.getLogger("pug.supervise")

EXIT_FAILED = 3  # the exit code of a daemon that could not go on
FATAL_AFTER = 10.0  # seconds of failing on every run after which a loop cannot go on
MIN_FAILURES = 3  # ... and at least this many failed runs in a row
EXIT_GRACE = 30.0  # seconds a failed command line daemon has to exit before it is ended
LOG_INTERVAL = 1.0  # at most one error line per guard per interval (the count of the others follows)

T = TypeVar("T")
Clock = Callable[[], float]
FatalHook = Callable[[str], None]


def describe(exc: BaseException) -> str:
    """``TYPE: MESSAGE`` of an exception, bounded (a hostile value never renders in full)."""
    try:
        text = str(exc)
    except Exception as inner:  # an exception whose str() fails still gets a description
        text = f"<unprintable: {type(inner).__name__}>"
    out = f"{type(exc).__name__}: {text}" if text else type(exc).__name__
    return out if len(out) <= MAX_TEXT else out[: MAX_TEXT - 3] + "..."


class Guard:
    """One supervised loop or handler: its errors, its last error, whether a run is in progress.

    ``fatal`` says whether its persistent failure or stall ends the process (loops) or is only
    reported (handlers, and loops that may legitimately take long, such as reloading knowledge).
    """

    def __init__(
        self,
        name: str,
        *,
        supervisor: Supervisor | None = None,
        fatal: bool = True,
        stall_after: float | None = None,
        clock: Clock = time.monotonic,
        logger: logging.Logger | None = None,
    ) -> None:
        self.name = name
        self.supervisor = supervisor
        self.fatal = fatal
        self.stall_after = stall_after
        self.clock = clock
        self.log = logger or log
        self._lock = threading.Lock()
        self.runs = 0
        self.errors = 0
        self.consecutive = 0  # failed runs in a row
        self.failing_since: float | None = None  # the first failure of the current series
        self.last_error = ""
        self.last_error_stamp = 0.0
        self.busy_since: float | None = None  # a run in progress started then
        self.ended: str | None = None  # "stopped" or "failed" once the loop is over
        self._logged_at = -math.inf
        self._unlogged = 0

    # ------------------------------------------------------------------ runs

    def begin(self) -> None:
        with self._lock:
            self.busy_since = self.clock()

    def ok(self) -> None:
        with self._lock:
            self.busy_since = None
            self.runs += 1
            self.consecutive = 0
            self.failing_since = None

    def failed(self, exc: BaseException) -> None:
        """Count, keep and log an exception of a run; tell the supervisor if the loop cannot go on."""
        now = self.clock()
        text = describe(exc)
        with self._lock:
            self.busy_since = None
            self.runs += 1
            self.errors += 1
            self.consecutive += 1
            if self.failing_since is None:
                self.failing_since = now
            self.last_error = text
            self.last_error_stamp = time.time()
            first = self.consecutive == 1 and self.errors == 1
            quiet = now - self._logged_at >= LOG_INTERVAL
            if quiet:
                self._logged_at = now
                skipped, self._unlogged = self._unlogged, 0
            else:
                self._unlogged += 1
            series = now - self.failing_since
            consecutive = self.consecutive
        if quiet:
            more = f" ({skipped} more not logged)" if skipped else ""
            self.log.error("%s: %s%s", self.name, text, more, exc_info=exc if first else None)
        sup = self.supervisor
        if (
            self.fatal
            and sup is not None
            and consecutive >= MIN_FAILURES
            and series >= sup.fatal_after
        ):
            sup.fail(f"{self.name} has failed on every run for {series:.1f} s ({consecutive} runs): {text}")

    def call(self, fn: Callable[..., T], *args: Any) -> T | None:
        """``fn(*args)`` as one supervised run: its result, or None after counting its exception."""
        self.begin()
        try:
            out = fn(*args)
        except Exception as exc:  # counted, logged and kept: the loop goes on
            self.failed(exc)
            return None
        self.ok()
        return out

    def wrap(self, fn: Callable[..., object]) -> Callable[..., None]:
        """``fn`` as a supervised handler (for Zenoh callbacks)."""

        def handler(*args: Any) -> None:
            self.call(fn, *args)

        return handler

    def end(self, how: str) -> None:
        with self._lock:
            self.busy_since = None
            self.ended = how

    # ------------------------------------------------------------------ state

    def stalled_for(self, now: float) -> float:
        """Seconds the run in progress has gone past its limit (0 when none is past it)."""
        with self._lock:
            since, limit = self.busy_since, self.stall_after
        if since is None or limit is None:
            return 0.0
        return max(0.0, now - since - limit)

    def state(self) -> str:
        if self.ended is not None:
            return self.ended
        if self.stalled_for(self.clock()) > 0:
            return "stalled"
        return "failing" if self.consecutive else "ok"

    def snapshot(self) -> LoopHealth:
        with self._lock:
            errors, text, stamp = self.errors, self.last_error, self.last_error_stamp
        return LoopHealth(self.state(), errors, text, stamp)


class Supervisor:
    """A process's guards, its supervised threads, and the one decision that it cannot go on."""

    def __init__(
        self,
        process: str,
        *,
        fatal_after: float = FATAL_AFTER,
        on_fatal: FatalHook | None = None,
        clock: Clock = time.monotonic,
        logger: logging.Logger | None = None,
        exit_after: float | None = None,
    ) -> None:
        if not (fatal_after > 0):
            raise ValueError(f"fatal_after must be a positive number of seconds, got {fatal_after}")
        self.process = process
        self.fatal_after = fatal_after
        self.on_fatal = on_fatal
        # a command line daemon: if it has not exited this long after failing (its main thread is the
        # stalled one), end it with EXIT_FAILED; None in-process, where the caller decides
        self.exit_after = exit_after
        self.clock = clock
        self.log = logger or log
        self.guards: dict[str, Guard] = {}
        self.failure: str | None = None
        self.failed = threading.Event()
        self._lock = threading.Lock()
        self._watchdog: threading.Thread | None = None
        self._exit_timer: threading.Timer | None = None

    def guard(self, name: str, *, fatal: bool = True, stall_after: float | None = None) -> Guard:
        g = Guard(
            name, supervisor=self, fatal=fatal, stall_after=stall_after, clock=self.clock, logger=self.log
        )
        self.guards[name] = g
        return g

    def handler(self, name: str, fn: Callable[..., object]) -> Callable[..., None]:
        """``fn`` wrapped as a supervised, never fatal handler named ``name``."""
        return self.guard(name, fatal=False).wrap(fn)

    def fail(self, reason: str) -> None:
        """The process cannot go on: say why, once, and hand over to ``on_fatal``."""
        with self._lock:
            if self.failure is not None:
                return
            self.failure = reason
        self.log.critical("%s cannot go on: %s", self.process, reason)
        self.failed.set()
        if self.exit_after is not None:
            self._exit_timer = threading.Timer(self.exit_after, self._hard_exit)
            self._exit_timer.daemon = True
            self._exit_timer.start()
        if self.on_fatal is not None:
            try:
                self.on_fatal(reason)
            except Exception:  # the process is going down anyway; say how far it got
                self.log.exception("while making %s safe", self.process)

    def exited(self) -> None:
        """The daemon got out of its loops by itself: no need to end it the hard way."""
        timer = self._exit_timer
        if timer is not None:
            timer.cancel()
            timer.join()

    @property
    def hard_exit_armed(self) -> bool:
        """True while a hard exit is counting down (after a failure, before :meth:`exited`)."""
        timer = self._exit_timer
        return timer is not None and timer.is_alive()

    def _hard_exit(self) -> None:
        self.log.critical("%s did not exit %s s after failing: exiting now", self.process, self.exit_after)
        logging.shutdown()
        os._exit(EXIT_FAILED)

    # ------------------------------------------------------------------ threads

    def thread(self, name: str, target: Callable[[], object], stop: threading.Event) -> threading.Thread:
        """A daemon thread running ``target``; its ending while ``stop`` is not set is fatal."""
        guard = self.guards.get(name) or self.guard(name)

        def run() -> None:
            try:
                target()
            except BaseException as exc:  # nothing may end a loop unseen, not even a BaseException
                guard.failed(exc)
                guard.end("failed")
                self.fail(f"thread {name} died: {describe(exc)}")
                return
            if stop.is_set():
                guard.end("stopped")
            else:
                guard.end("failed")
                self.fail(f"thread {name} ended while the process was running")

        return threading.Thread(target=run, name=name, daemon=True)

    def check(self) -> str | None:
        """Look for a stalled loop; fail the process if a fatal one is stalled.  The reason, or None."""
        now = self.clock()
        for g in list(self.guards.values()):
            over = g.stalled_for(now)
            if over > 0 and g.fatal and g.ended is None:
                limit = g.stall_after or 0.0
                reason = f"{g.name} has not returned for {limit + over:.1f} s (limit {limit:g} s)"
                self.fail(reason)
                return reason
        return None

    def start_watchdog(self, stop: threading.Event, interval: float = 0.25) -> None:
        """Check for stalls every ``interval`` seconds on a thread of its own, until ``stop``."""

        def watch() -> None:
            while not stop.wait(interval) and self.failure is None:
                self.check()

        self._watchdog = threading.Thread(target=watch, name="watchdog", daemon=True)
        self._watchdog.start()

    def health(self) -> dict[str, LoopHealth]:
        return {name: g.snapshot() for name, g in list(self.guards.items())}


class Presence:
    """A process's liveliness token, withdrawn once, from whichever thread first says so (the failure
    path and the normal stop may race)."""

    def __init__(self, token: Any) -> None:
        self._token = token
        self._lock = threading.Lock()

    def withdraw(self) -> None:
        with self._lock:
            token, self._token = self._token, None
        if token is not None:
            try:
                token.undeclare()
            except Exception as exc:  # the session may be closing already
                log.debug("undeclare token: %s", exc)

    @property
    def declared(self) -> bool:
        return self._token is not None


# --------------------------------------------------------------------------- signals

# Catchable signals whose default action ends the process; synchronous faults (SIGSEGV, SIGBUS,
# SIGFPE, SIGILL, SIGABRT, SIGSYS, SIGTRAP) are left alone: no Python handler can go on after them.
_STOPPING = ("SIGINT", "SIGTERM", "SIGQUIT", "SIGUSR1", "SIGUSR2", "SIGALRM", "SIGVTALRM", "SIGPROF",
             "SIGXCPU", "SIGXFSZ", "SIGPWR", "SIGIO", "SIGSTKFLT")  # fmt: skip
STOP_SIGNALS: tuple[signal.Signals, ...] = tuple(
    dict.fromkeys(getattr(signal, n) for n in _STOPPING if hasattr(signal, n))
)


class Signals:
    """A daemon's signal handlers: every stop signal sets :attr:`stop`; ``SIGHUP`` sets :attr:`hup`
    when ``reload`` is true (else it stops too).  :attr:`wake` is set by both.  The events are set
    by a :class:`SignalRelay`'s thread, never in the handler itself (which must take no lock)."""

    def __init__(self, *, reload: bool = False) -> None:
        self.reload = reload
        self.stop = threading.Event()
        self.hup = threading.Event()
        self.wake = threading.Event()
        self.received: list[str] = []
        actions: dict[signal.Signals, Callable[[signal.Signals], None]] = dict.fromkeys(
            STOP_SIGNALS, self._on_stop
        )
        if hasattr(signal, "SIGHUP"):
            actions[signal.SIGHUP] = self._on_hup if reload else self._on_stop
        self.relay = SignalRelay(actions)

    def _on_stop(self, sig: signal.Signals) -> None:
        self.received.append(sig.name)
        self.stop.set()
        self.wake.set()

    def _on_hup(self, sig: signal.Signals) -> None:
        self.received.append(sig.name)
        self.hup.set()
        self.wake.set()

    def install(self) -> bool:
        """Install the handlers (only the main thread may); False when called from another thread."""
        return self.relay.install()  # in-process tests run commands from a thread: they stop them

    def restore(self) -> None:
        self.relay.restore()

    def take_hup(self) -> bool:
        """True once per batch of ``SIGHUP`` received since the last call."""
        if self.hup.is_set():
            self.hup.clear()
            return True
        return False
