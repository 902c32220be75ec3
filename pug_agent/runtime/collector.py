"""Python's garbage collector, kept out of the control loop's way, and its pauses measured.

A full collection walks every object the interpreter tracks, holding the interpreter lock: with the
agent's compiled knowledge (three interpreters), Zenoh and the rest loaded, that is 10 to 20 ms on
this kind of machine, every few seconds of a running agent, and every thread waits for it, the
control clock's too.  Nearly all of those objects live as long as the process.  :func:`settle`
collects once and then *freezes* what is left (``gc.freeze``): frozen objects are never walked
again, so a later collection looks only at what was made since, a fraction of a millisecond.  The
agent settles once before its loops start, and again after a reload has installed new knowledge
(the old knowledge is unfrozen first so that it can be freed: that reload's one full collection is
the only one).

:class:`Collector` does both for a daemon (``pug agent``), and measures every collection
(``gc.callbacks``): how many per generation, and the median, p99 and longest pause, in ``status``
-> ``values``.  It is the daemon's choice, not the node's: a process that runs agents among other
work (the tests) keeps its collector as it is.
"""

from __future__ import annotations

import gc
import threading
import time
from collections import deque
from typing import Any

from pug_agent.runtime.loops import percentile

WINDOW = 2000  # pauses kept for the figures


class Collector:
    """The process's collector settled (:meth:`settle`) and its pauses recorded until :meth:`close`."""

    def __init__(self, freeze: bool = True) -> None:
        """``freeze`` False: only measure (:meth:`settle` does nothing)."""
        self.freeze = freeze
        self._started: dict[int, float] = {}  # thread id -> when its collection started
        self.durations: deque[float] = deque(maxlen=WINDOW)
        self.collections = [0, 0, 0]  # per generation
        self.settled = 0
        self.settle_ms = 0.0  # how long the last settle took
        self._settling = False
        gc.callbacks.append(self._on_gc)

    def settle(self, again: bool = False) -> int:
        """Collect, then freeze every object left, so that later collections skip them.  ``again``:
        after new long-lived objects replaced old ones (a reload), unfreeze the old first so they can be
        freed.  The number of unreachable objects found (0 when it does not ``freeze``).  Its own
        collection is timed apart (``gc_settle_ms``), not among the pauses."""
        if not self.freeze:
            return 0
        start = time.perf_counter()
        self._settling = True
        try:
            if again:
                gc.unfreeze()
            found = gc.collect()
            gc.freeze()
        finally:
            self._settling = False
        self.settle_ms = (time.perf_counter() - start) * 1000.0
        self.settled += 1
        return found

    def _on_gc(self, phase: str, info: dict[str, Any]) -> None:
        # No lock here: a collection can start at any allocation, also one made by a thread that holds
        # a lock of this object, and the callback runs on that thread.  Callbacks of all threads run
        # one at a time (the interpreter starts no collection while one is on), under the GIL.
        if self._settling:
            return
        now = time.perf_counter()
        tid = threading.get_ident()
        if phase == "start":
            self._started[tid] = now
            return
        began = self._started.pop(tid, None)
        if began is None:  # installed during a collection
            return
        self.durations.append(now - began)
        generation = int(info.get("generation", 0))
        if 0 <= generation < len(self.collections):
            self.collections[generation] += 1

    def reset_window(self) -> None:
        """Forget the recent pauses (to measure a new phase); the counts go on."""
        self.durations.clear()

    def values(self) -> dict[str, float]:
        """For ``status`` -> ``values``: collections per generation and their pauses in ms."""
        # one C call each, under the GIL: a collection (and its callback) can start only at the
        # list's allocation, before the copying, never in the middle of it
        d = list(self.durations)
        counts = list(self.collections)
        out = {f"gc_collections_gen{g}": float(n) for g, n in enumerate(counts)}
        if d:
            out["gc_pause_median_ms"] = round(percentile(d, 50) * 1000.0, 4)
            out["gc_pause_p99_ms"] = round(percentile(d, 99) * 1000.0, 4)
            out["gc_pause_max_ms"] = round(max(d) * 1000.0, 4)
        out["gc_frozen"] = float(gc.get_freeze_count())
        if self.settled:
            out["gc_settle_ms"] = round(self.settle_ms, 4)
        return out

    def close(self) -> None:
        try:
            gc.callbacks.remove(self._on_gc)
        except ValueError:  # closed twice
            return
