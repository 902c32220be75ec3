"""The control loop of reactive execution: a control sent every period, on time, whatever the rest does.

State processing computes the controls, on each new belief state (at most and at least at the state
rate), and they go out at once: a percept is answered as soon as it is computed.  But the thread that
computes them also infers beliefs, runs reactive execution and publishes traces, and it shares the
interpreter with the planning levels' threads, the Zenoh callbacks and the collector, so a cycle now
and then starts late.  A robot's drive expects its command on a fixed period.  So the
:class:`ControlClock` keeps the newest control sent and sends it again on deadlines of its own (a
:class:`~pug_agent.runtime.loops.PeriodicLoop` at the state rate on a thread that does nothing else,
with a raised priority where the process may raise it): note ``held``, with the ``percept_seq`` it
was computed from (or the note it was sent with: ``stale-percepts``, ``awaiting-plan``, ...).

A control older than ``hold_for`` seconds (the agent's ``--stale-after``) is not sent again: the
state level has stopped computing, and the robot must not coast on it.  The clock sends zero
controls instead (note ``state-late``), and says so once, until the state level sends again.

Every control goes through :meth:`ControlClock.send`, under one lock with the ticks, so messages go
out in the order of their ``seq`` and nothing sent after a final zero control (``agent-failed``,
``agent-stopping``) can be the held one of a tick that was under way.
"""

from __future__ import annotations

import logging
import math
import os
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass

from pug_agent.runtime.board import PerceptSample
from pug_agent.runtime.levels.state import Send
from pug_agent.skills import Controls

log = logging.getLogger("pug.agent")

HELD = "held"  # the note of a control sent again on the clock's deadline
LATE = "state-late"  # the note of the zero controls sent when no control has been computed for too long
DEFAULT_NICE = -10  # the control thread's nice value, where the process may lower it
DEFAULT_REALTIME = 10  # its SCHED_FIFO priority, where the process may give it one (else the nice value)


@dataclass(frozen=True)
class Sent:
    """The newest control sent: what, from which sample, why, and when (the agent's clock)."""

    controls: Controls
    sample: PerceptSample | None
    note: str
    at: float


class ControlClock:
    """The newest control, sent at once and again on each :meth:`tick`.

    ``publish`` puts a control message on the wire; ``clock`` is the agent's; ``hold_for``: how old
    (seconds) a control may be and still be sent again; ``on_late(text)`` is called once when the
    clock starts sending zero controls for want of a new one.
    """

    def __init__(
        self,
        publish: Send,
        clock: Callable[[], float],
        hold_for: float,
        on_late: Callable[[str], None] = lambda _text: None,
    ) -> None:
        self.publish = publish
        self.clock = clock
        self.hold_for = hold_for
        self.on_late = on_late
        self._lock = threading.Lock()
        self._newest: Sent | None = None
        self.computed = 0  # controls sent by the levels
        self.held = 0  # the newest sent again on a tick
        self.late = 0  # ticks that sent zero controls: the newest was too old
        self.idle = 0  # ticks before any control was computed (nothing to send)
        self._said_late = False

    def send(self, controls: Controls, sample: PerceptSample | None, note: str) -> None:
        """Send a control now (the state level's, or a final zero control), and keep it for the ticks."""
        with self._lock:
            self.publish(controls, sample, note)
            self._newest = Sent(controls, sample, note, self.clock())
            self.computed += 1
            self._said_late = False

    def tick(self) -> None:
        """The clock's deadline: the newest control again, or zero controls if it is too old."""
        late_text = ""
        with self._lock:
            newest = self._newest
            if newest is None:
                self.idle += 1
                return
            age = self.clock() - newest.at
            if age <= self.hold_for:
                self.publish(newest.controls, newest.sample, newest.note or HELD)
                self.held += 1
                return
            zero = {key: dict.fromkeys(values, 0.0) for key, values in newest.controls.items()}
            self.publish(zero, newest.sample, LATE)
            self.late += 1
            if not self._said_late:
                self._said_late = True
                late_text = (
                    f"no control computed for {age:.3f} s (more than {self.hold_for:g} s): zero controls "
                    "on the control clock until state processing sends again"
                )
        if late_text:
            self.on_late(late_text)

    def values(self) -> dict[str, float]:
        """For ``status`` -> ``values`` (the agent adds ``held_controls``)."""
        return {"controls_computed": float(self.computed), "late_controls": float(self.late)}


def raise_priority(nice: int, realtime: int = 0) -> tuple[float, str]:
    """Give the calling thread the nice value ``nice`` (Linux, where each thread has its own) when the
    process may, or with ``realtime`` 1 to 99 the real-time policy SCHED_FIFO at that priority: the
    thread's nice value then (NaN where it cannot be read), and what was done, in words.  A process
    without the right (not root, no CAP_SYS_NICE) keeps its own priority: never an error.  (A
    SCHED_FIFO thread runs before every ordinary one whenever it is ready: the control clock sleeps
    between its deadlines, so it takes little; the interpreter lock it still waits for.)"""
    if not sys.platform.startswith("linux"):
        return math.nan, f"left as it is: a thread's own priority is Linux's ({sys.platform})"
    tid = threading.get_native_id()
    done = "left as it is"
    refused = ""
    if realtime > 0:
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(realtime))
            return float(os.getpriority(os.PRIO_PROCESS, tid)), f"SCHED_FIFO {realtime}"
        except OSError as exc:  # EPERM without the right: the nice value, then
            refused = f"SCHED_FIFO {realtime} refused ({exc.strerror}); "
            done = f"left as it is: {refused}".rstrip("; ")
    if nice != 0:
        try:
            os.setpriority(os.PRIO_PROCESS, tid, nice)
            done = f"{refused}nice {nice}"
        except OSError as exc:  # EACCES/EPERM without the right: the thread runs at the process's priority
            done = f"left as it is: {refused}nice {nice} refused ({exc.strerror})"
    return float(os.getpriority(os.PRIO_PROCESS, tid)), done


def realtime_priority() -> int:
    """The calling thread's SCHED_FIFO priority (0: another policy; Linux)."""
    if not sys.platform.startswith("linux"):
        return 0
    tid = threading.get_native_id()
    if os.sched_getscheduler(tid) != os.SCHED_FIFO:
        return 0
    return int(os.sched_getparam(tid).sched_priority)
