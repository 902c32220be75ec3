"""Signal handlers that cannot deadlock the thread they interrupt.

A Python signal handler runs on the main thread between two of its bytecodes, wherever that thread
is: possibly inside ``Event.wait`` or ``Event.clear``, holding the event's own lock.  A handler that
sets that event then waits for a lock its own thread holds, and the process hangs for good; its
next stop signals only stack more handlers on the same wait (seen under a storm of ``SIGHUP``).

So a :class:`SignalRelay` handler takes no lock: it appends the signal to a deque (atomic) and
writes one byte to a non-blocking pipe.  The relay's own thread reads the pipe and calls the action
given for each signal, in the order they came; an action may take locks, set events and log.  The
relay is installed from the main thread only (Python's rule for ``signal.signal``) and restores the
previous handlers when it is closed.
"""

from __future__ import annotations

import logging
import os
import signal
import threading
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from types import TracebackType
from typing import Any

log = logging.getLogger("pug.signals")

Action = Callable[[signal.Signals], None]


class SignalRelay:
    """Route signals to ``actions`` (one per signal) through a thread of its own."""

    def __init__(self, actions: Mapping[signal.Signals, Action]) -> None:
        self.actions = dict(actions)
        self.failures = 0  # actions that raised (logged)
        self._pending: deque[int] = deque()
        self._previous: dict[signal.Signals, Any] = {}
        self._pipe: tuple[int, int] | None = None
        self._thread: threading.Thread | None = None
        self._closing = False

    @classmethod
    def setting(cls, signals: Iterable[signal.Signals], event: threading.Event) -> SignalRelay:
        """A relay that sets ``event`` on any of ``signals``."""
        return cls({sig: (lambda _sig: event.set()) for sig in signals})

    def install(self) -> bool:
        """Install the handlers; False (and nothing installed) off the main thread."""
        if threading.current_thread() is not threading.main_thread() or self._pipe is not None:
            return False
        read_end, write_end = os.pipe()
        os.set_blocking(write_end, False)
        self._pipe = (read_end, write_end)
        self._closing = False
        self._thread = threading.Thread(target=self._relay, name="pug-signals", daemon=True)
        self._thread.start()
        for sig in self.actions:
            self._previous[sig] = signal.signal(sig, self._on_signal)
        return True

    def restore(self) -> None:
        """Put the previous handlers back, relay what has come, stop the thread."""
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()
        if self._pipe is None:
            return
        read_end, write_end = self._pipe
        self._closing = True
        self._poke(write_end)
        if self._thread is not None:
            self._thread.join(5.0)
        if self._thread is None or not self._thread.is_alive():  # else the thread still reads it
            os.close(read_end)
        os.close(write_end)
        self._pipe = None
        self._thread = None

    def __enter__(self) -> SignalRelay:
        self.install()
        return self

    def __exit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.restore()

    # -------------------------------------------------------------- the handler and the thread

    def _on_signal(self, signum: int, frame: object) -> None:
        self._pending.append(signum)  # no lock: deque.append is atomic
        if self._pipe is not None:
            self._poke(self._pipe[1])

    @staticmethod
    def _poke(write_end: int) -> None:
        try:
            os.write(write_end, b"\x01")
        except BlockingIOError:  # the pipe is full of pokes: the thread is woken anyway
            return

    def _relay(self) -> None:
        assert self._pipe is not None
        read_end = self._pipe[0]
        while True:
            try:
                os.read(read_end, 4096)
            except OSError as exc:  # closed under the thread: nothing more can come
                log.warning("signal relay stopped: %s", exc)
                return
            while self._pending:
                signum = self._pending.popleft()
                try:
                    self.actions[signal.Signals(signum)](signal.Signals(signum))
                except Exception:
                    self.failures += 1
                    log.exception("handling signal %s", signal.Signals(signum).name)
            if self._closing:
                return
