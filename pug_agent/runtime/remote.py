"""The agent's planning levels served by a planner process over Zenoh (``pug planner``).

:class:`RemotePlanner` is the motion level's :class:`~pug_agent.runtime.levels.motion.Planner` and the
task level's :class:`~pug_agent.runtime.levels.task.TaskPlanner`: each call is one query to
``pug/<service>/plan/motion`` (or ``.../task``) carrying the robot, the knowledge's digest and
threshold, the percepts, the ledger, the goals and the budget; the reply is decoded through the
agent's counters like every message.  When no planner answers, or it refuses (other knowledge), the
motion call raises :class:`PlannerError` and the motion level falls back as it does for any planner
failure (the goal planner's intentions, which the plan in force must beat from here); the task call
falls back to the goal agenda.  The link's state (``up``, ``down``, ``refused``) is a status value
and each change an event (``planner-up``, ``planner-down``, ``planner-refused``).

:class:`OwnPlanner` is the planner the agent starts by default: a child process (``pug planner``
with the agent's knowledge files and threshold, service = the robot's id) on a private loopback link
(a second session of the agent listens on a free port of 127.0.0.1 and the child connects to it), so
it is reached whatever the agent's own Zenoh layout.  It is started again when it exits or when it
stops answering its status queries (:data:`MISSED_PINGS` in a row), and when the agent's knowledge is
reloaded (its files are read again).

In lockstep, a request waits for the planner (up to :data:`LOCKSTEP_WAIT` seconds, the planner
restarted meanwhile if it must be) instead of falling back: planning takes no simulated time, so the
run stays the same run whatever happens to the planner process.
"""

from __future__ import annotations

import itertools
import logging
import math
import secrets
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Collection, Sequence
from pathlib import Path
from typing import Any

from pug_agent.cycle import Interpreter
from pug_agent.errors import PugError
from pug_agent.inference import InstanceKey
from pug_agent.memory import Entity
from pug_agent.motives import Ledger
from pug_agent.pid import Memory
from pug_agent.runtime import plan_wire
from pug_agent.runtime.board import Segment
from pug_agent.runtime.children import Child, mesh_flags
from pug_agent.runtime.levels.task import goal_agenda
from pug_agent.skills import Intention
from pug_agent.transport.codec import PlanReplyMsg, PlanRequestMsg
from pug_agent.transport.session import endpoint, free_tcp_port, loopback_config

log = logging.getLogger("pug.agent")

MOTION_SECONDS = 2.0  # the motion planner's wall-clock budget in live runs (its own default)
TASK_SECONDS = 3.0  # the task planner's, cut to what an on-demand call may take
ANSWER_MARGIN = 5.0  # seconds beyond the budget a reply may take before the planner counts as silent
LOCKSTEP_WAIT = 60.0  # seconds a request waits for a planner in lockstep
ROUND_TRIPS = 256  # the recent answered requests whose round trips status shows (median, p99)
PING_PERIOD = 1.0  # seconds between two status queries to the agent's own planner
MISSED_PINGS = 3  # unanswered status queries in a row: the planner hangs, it is started again
Say = Callable[[str, str, dict[str, float | str]], None]  # (kind, text, data): an event


class PlannerError(PugError):
    """No plan from the planner service: ``code`` ``down`` (nobody serves it), ``silent`` (no answer in
    time), or a reply's code (``knowledge``, ``request``, ``busy``, ``failed``), with the reason."""

    def __init__(self, code: str, reason: str) -> None:
        super().__init__(reason)
        self.code = code
        self.reason = reason


class RemotePlanner:
    """Motion and task planning as queries to the planner service ``service``."""

    def __init__(
        self,
        session: Any,
        service: str,
        robot: str,
        knowledge: Callable[[], str],
        threshold: float,
        counters: Any,
        *,
        lockstep: bool = False,
        wait: float = LOCKSTEP_WAIT,
    ) -> None:
        from pug_agent.transport.topics import Topics

        self.session = session
        self.topics = Topics(service)
        self.service = self.topics.robot
        self.robot = robot
        self.knowledge = knowledge
        self.threshold = threshold
        self.counters = counters
        self.lockstep = lockstep
        self.wait = wait
        self.publisher = f"agent-{robot}-{secrets.token_hex(6)}"[:64]
        self.seconds = (
            {"motion": 0.0, "task": 0.0} if lockstep else {"motion": MOTION_SECONDS, "task": TASK_SECONDS}
        )
        self.state = "starting"  # up, down, refused (starting: nothing asked yet)
        self.say: Say = lambda _kind, _text, _data: None
        self.answers = 0
        self.failures = 0
        self.last_ms = 0.0
        # per kind, ms from request to reply of the answered ones
        self.round_trips: dict[str, deque[float]] = {k: deque(maxlen=ROUND_TRIPS) for k in plan_wire.KINDS}
        self._seq = itertools.count()
        self._lock = threading.Lock()
        self._alive = threading.Condition()
        self._up = False
        self._sub = session.liveliness().declare_subscriber(
            self.topics.alive("planner"), self._on_alive, history=True
        )

    @property
    def name(self) -> str:
        return f"planner@{self.service}"

    def _on_alive(self, sample: Any) -> None:
        import zenoh

        with self._alive:
            self._up = sample.kind == zenoh.SampleKind.PUT
            self._alive.notify_all()

    def up(self) -> bool:
        """Whether the service's liveliness token is declared."""
        with self._alive:
            return self._up

    def wait_up(self, timeout: float) -> bool:
        with self._alive:
            return self._alive.wait_for(lambda: self._up, max(0.0, timeout))

    def close(self) -> None:
        try:
            self._sub.undeclare()
        except Exception as exc:  # the session may be closing already
            log.debug("undeclare: %s", exc)

    # ------------------------------------------------------------------ the levels' planners

    def motion(
        self,
        percepts: Sequence[Entity],
        interpreter: Interpreter,
        ledger: Ledger,
        goals: Collection[InstanceKey] | None = None,
        *,
        memory: Memory | None = None,
    ) -> list[Intention]:
        return plan_wire.intentions_of(self.ask("motion", percepts, ledger, goals, memory).intentions)

    def task(
        self,
        percepts: Sequence[Entity],
        interpreter: Interpreter,
        ledger: Ledger,
        *,
        memory: Memory | None = None,
    ) -> list[Segment]:
        try:
            return plan_wire.segments_of(self.ask("task", percepts, ledger, None, memory))
        except PlannerError as exc:  # said by ask(); the goal agenda stands in
            log.info("task planning by %s: %s; the goal agenda stands in", self.name, exc.reason)
            return goal_agenda(percepts, interpreter, ledger)

    # ------------------------------------------------------------------ one request

    def request(
        self,
        kind: str,
        percepts: Sequence[Entity],
        ledger: Ledger,
        goals: Collection[InstanceKey] | None,
        memory: Memory | None = None,
    ) -> PlanRequestMsg:
        return PlanRequestMsg(
            next(self._seq),
            time.time(),
            self.robot,
            self.knowledge(),
            self.threshold,
            plan_wire.entity_items(percepts),
            plan_wire.paid_items(ledger),
            plan_wire.goal_items(goals),
            self.seconds[kind],
            plan_wire.track_items(memory or {}),
            publisher=self.publisher,
        )

    def ask(
        self,
        kind: str,
        percepts: Sequence[Entity],
        ledger: Ledger,
        goals: Collection[InstanceKey] | None,
        memory: Memory | None = None,
    ) -> PlanReplyMsg:
        """The planner's reply with a plan; :class:`PlannerError` when there is none (said once per
        change of the link's state)."""
        from pug_agent.transport.codec import encode

        payload = encode(self.request(kind, percepts, ledger, goals, memory))
        key = f"{self.topics.prefix}/plan/{kind}"
        deadline = time.monotonic() + self.wait
        timeout = self.wait if self.lockstep else self.seconds[kind] + ANSWER_MARGIN
        start = time.monotonic()
        while True:
            if not self.up() and not (self.lockstep and self.wait_up(deadline - time.monotonic())):
                raise self._failed(PlannerError("down", f"no planner serves {key}"))
            reply = self._get(key, payload, timeout)
            if reply is not None:
                break
            if not self.lockstep or time.monotonic() >= deadline:
                raise self._failed(PlannerError("silent", f"{self.name} did not answer within {timeout:g} s"))
        if reply.code is not None:
            raise self._failed(PlannerError(reply.code, f"{self.name} refused ({reply.code}): {reply.error}"))
        with self._lock:
            self.answers += 1
            self.last_ms = reply.ms
            self.round_trips[kind].append((time.monotonic() - start) * 1000.0)
        self._state("up", f"{self.name} answers", {"ms": reply.ms})
        return reply

    def _get(self, key: str, payload: bytes, timeout: float) -> PlanReplyMsg | None:
        robot = self.robot

        def ours(msg: Any) -> str | None:
            return None if msg.robot == robot else f"a reply for robot {msg.robot}, not {robot}"

        for r in self.session.get(key, payload=payload, timeout=timeout):
            if r.ok is None:
                continue
            got = self.counters.decode("plan-reply", key, r.ok.payload.to_bytes(), check=ours)
            if isinstance(got, PlanReplyMsg):
                return got
        return None

    def _failed(self, exc: PlannerError) -> PlannerError:
        with self._lock:
            self.failures += 1
        state = "refused" if exc.code in ("knowledge", "request") else "down"
        self._state(state, exc.reason, {"code": exc.code})
        return exc

    def _state(self, state: str, text: str, data: dict[str, float | str]) -> None:
        with self._lock:
            changed, self.state = self.state != state, state
        if changed:
            (log.info if state == "up" else log.warning)("planner %s: %s", state, text)
            self.say(f"planner-{state}", text, {"service": self.service, **data})

    def values(self) -> dict[str, float | str]:
        with self._lock:
            trips = {k: sorted(v) for k, v in self.round_trips.items()}
            out: dict[str, float | str] = {}
            for kind, t in trips.items():
                n = len(t)
                out[f"planner_{kind}_median_ms"] = t[(n - 1) // 2] if n else 0.0
                out[f"planner_{kind}_p99_ms"] = t[min(n - 1, math.ceil(0.99 * n) - 1)] if n else 0.0
            return {
                **out,
                "planner_state": self.state,
                "planner_service": self.service,
                "planner_answers": float(self.answers),
                "planner_failures": float(self.failures),
                "planner_ms_last": self.last_ms,
            }


class OwnPlanner:
    """The planner process the agent starts, on a private loopback link; started again when it exits
    or stops answering."""

    def __init__(
        self,
        paths: Sequence[str | Path],
        robot: str,
        threshold: float,
        secured: tuple[str, str] | None = None,
        log_level: str = "INFO",
        sampling: Any = None,
    ) -> None:
        """``secured``: (the agent's role configuration, the planner's) of a secured profile, for a
        link of mutual TLS under the profile's access control; None: plain TCP on loopback.
        ``sampling``: the planner's for knowledge that draws (None: its default)."""
        import zenoh

        from pug_agent.runtime.planner_node import planner_argv
        from pug_agent.transport.topics import Topics

        self.scheme = "tcp" if secured is None else "tls"
        self.own = endpoint(free_tcp_port(), self.scheme)
        self.planner_config = None if secured is None else Path(secured[1])
        self.session = zenoh.open(loopback_config([self.own], [], None if secured is None else secured[0]))
        argv = planner_argv(paths, robot, threshold, log_level, sampling)
        self.argv = [sys.executable, "-m", "pug_agent.cli", *argv]
        self.status_key = Topics(robot).status("planner")
        self.child: Child | None = None
        self.starts = 0
        self.missed = 0
        self.pid = 0
        self.say: Say = lambda _kind, _text, _data: None
        self._next_ping = 0.0

    def start(self, why: str = "") -> None:
        """Start the planner (again: the old process stopped first, by its PID)."""
        old = self.child
        if old is not None:
            old.stop(2.0)
        flags = mesh_flags(endpoint(free_tcp_port(), self.scheme), [self.own], self.planner_config)
        child = self.child = Child("planner", [*self.argv, *flags], None)
        child.start()
        self.pid = child.pid or 0
        self.starts += 1
        self.missed = 0
        self._next_ping = time.monotonic() + 10 * PING_PERIOD  # time to start before it must answer
        if self.starts > 1:
            log.warning("planner started again (pid %d): %s", self.pid, why)
            self.say(
                "planner-restarted",
                f"planner started again (pid {self.pid}): {why}",
                {"pid": float(self.pid)},
            )

    def check(self) -> None:
        """One look (the agent's ``planner`` loop): started again when it exited or hangs."""
        child = self.child
        if child is None:
            return
        if not child.alive():
            self.start(f"it exited with code {child.returncode}")
            return
        now = time.monotonic()
        if now < self._next_ping:
            return
        self._next_ping = now + PING_PERIOD
        answered = any(r.ok is not None for r in self.session.get(self.status_key, timeout=PING_PERIOD))
        self.missed = 0 if answered else self.missed + 1
        if self.missed >= MISSED_PINGS:
            self.start(f"it did not answer {MISSED_PINGS} status queries in a row")

    def values(self) -> dict[str, float | str]:
        return {"planner_pid": float(self.pid), "planner_restarts": float(max(0, self.starts - 1))}

    def close(self) -> None:
        if self.child is not None:
            self.child.stop(2.0)
        try:
            self.session.close()
        except Exception as exc:  # closing at exit: nothing more to do
            log.debug("closing the planner link: %s", exc)


class PlannerLink:
    """What the agent holds of its planning service: the :class:`RemotePlanner`, and the
    :class:`OwnPlanner` it started (None with ``--planner-at``)."""

    def __init__(self, remote: RemotePlanner, own: OwnPlanner | None = None) -> None:
        self.remote = remote
        self.own = own

    def bind(self, say: Say, knowledge: Callable[[], str], counters: Any) -> None:
        """Where events go, the digest of the knowledge the agent runs now, and the agent's counters
        (rejected replies show in its ``status`` with the key and the reason)."""
        self.remote.say = say
        self.remote.knowledge = knowledge
        self.remote.counters = counters
        if self.own is not None:
            self.own.say = say

    def start(self) -> None:
        if self.own is not None:
            self.own.start()

    def check(self) -> None:
        if self.own is not None:
            self.own.check()

    def reloaded(self) -> None:
        """The agent's knowledge changed: its own planner reads the files again."""
        if self.own is not None:
            self.own.start("the knowledge was reloaded")

    def values(self) -> dict[str, float | str]:
        return {**self.remote.values(), **(self.own.values() if self.own is not None else {})}

    def close(self) -> None:
        self.remote.close()
        if self.own is not None:
            self.own.close()
