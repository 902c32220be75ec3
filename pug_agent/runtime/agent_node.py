"""The agent daemon, ``pug agent``: the cascade on its loops, over Zenoh.

Threads (each level on its own, so none waits for a slower one):

=============  ============================  ===============================================
thread         when                          what
=============  ============================  ===============================================
``belief``     every new percept sample      decode the newest sample (older ones are
                                             dropped unread), infer beliefs
``state``      each new belief state, at     utilities, controls; publish ``control``;
               most and at least 20 Hz       reactive execution (predictions, segments)
``control``    20 Hz deadlines               the newest control again (``held``), on time
``monitor``    10 Hz deadlines               is the plan failing?  wake ``motion``
``motion``     1 Hz, or woken by monitor     ask the planner (by default a planner process,
                                             :mod:`pug_agent.runtime.remote`); install the plan
``task``       on demand / slow rate         ask the task planner; start the task plan
``planner``    2 Hz (a planner process)      started again when it exits or hangs
``reload``     on request                    load the knowledge again, install it
``watch``      2 Hz, with ``--watch``        have the knowledge files changed?
``watchdog``   4 Hz                          has a loop stopped returning?
=============  ============================  ===============================================

The percept subscriber's callback only stores the newest payload in a
one-slot mailbox and sets an event (what ``RingChannel(1)`` does, but the
belief thread can wait on it with a timeout and stop cleanly).  Decoding
happens on the belief thread through :class:`Counters`, so a malformed
payload is dropped, counted and logged, and never reaches the cycle.

Every loop and handler runs under a guard of the node's
:class:`~pug_agent.runtime.supervise.Supervisor`: an exception is counted
(``status`` -> ``health``) and the loop goes on; when the node cannot go on it
withdraws its liveliness token, sends a zero control and stops, and ``pug
agent`` exits with code 3.  The knowledge is reloaded on ``SIGHUP``, on a query
of ``pug/<robot>/reload/agent`` (``pug reload``) and, with ``--watch``, when its
files change; see ``docs/runtime.md``.
"""

from __future__ import annotations

import argparse
import logging
import math
import queue
import sys
import threading
import time
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import zenoh

from pug_agent.cycle import DEFAULT_THRESHOLD
from pug_agent.errors import PugError
from pug_agent.knowledge import KnowledgeBase
from pug_agent.runtime.board import PerceptSample
from pug_agent.runtime.cascade import Cascade, Interpreters, compile_levels
from pug_agent.runtime.collector import Collector
from pug_agent.runtime.confirm import DEFAULT_CYCLES
from pug_agent.runtime.control_clock import (
    DEFAULT_NICE,
    DEFAULT_REALTIME,
    ControlClock,
    raise_priority,
    realtime_priority,
)
from pug_agent.runtime.levels.execution import Tolerance, parse_noise, parse_tolerance, tolerances
from pug_agent.runtime.levels.motion import Planner
from pug_agent.runtime.levels.task import TaskPlanner
from pug_agent.runtime.lockstep import Lockstep
from pug_agent.runtime.loops import Clock, LoopStats, MonotonicClock, PeriodicLoop, ReactiveLoop
from pug_agent.runtime.outputs import ZenohOutputs
from pug_agent.runtime.planners import resolve_planners
from pug_agent.runtime.reload import (
    MAX_ERRORS,
    FileWatch,
    Knowledge,
    PathLike,
    describe_kb,
    error_lines,
    load_knowledge,
)
from pug_agent.runtime.remote import OwnPlanner, PlannerLink, RemotePlanner
from pug_agent.runtime.supervise import (
    EXIT_FAILED,
    EXIT_GRACE,
    FATAL_AFTER,
    Presence,
    Signals,
    Supervisor,
    describe,
)
from pug_agent.runtime.trace import Tracer, Value

if TYPE_CHECKING:
    from pug_agent.transport.order import Window

log = logging.getLogger("pug.agent")

PROCESS = "agent"
ON_DEMAND_PERIOD = 3600.0  # an on-demand loop's "period": it runs when woken
# how long a run of each loop may take before the loop counts as stalled (the process cannot go on):
# the planners have budgets of a few seconds; the control loops take milliseconds
STALL_AFTER = {"belief": 5.0, "state": 5.0, "control": 5.0, "monitor": 5.0, "motion": 60.0, "task": 60.0}
WATCH_INTERVAL = 0.5  # seconds between looks at the knowledge files with --watch
DEFAULT_SWITCH_MS = 0.2  # sys.setswitchinterval of the daemon, in ms (docs/runtime.md, "The control loop")
RELOAD_REPLY_TIMEOUT = 30.0  # what `pug reload` waits for the agent's answer
LOCKSTEP_MAILBOX = 256  # payloads kept unread in lockstep (beyond that the oldest go, counted)
PLANNER_CHECK = 0.5  # seconds between two looks at the planner process
PLANNER_START_WAIT = 10.0  # seconds an agent waits for its planner before it declares its token
LOCKSTEP_PLANNER_WAIT = 60.0  # the same in lockstep


@dataclass
class Rates:
    """Loop rates in Hz; ``task`` 0 means on demand only (at start, and when planning finds nothing)."""

    state: float = 20.0
    monitor: float = 10.0
    motion: float = 1.0
    task: float = 0.0
    trace: float = 5.0  # most trace messages per second per level

    def check(self) -> None:
        for name in ("state", "monitor", "motion"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"--{name}-rate must be a positive number of Hz, got {v}")
        for name in ("task", "trace"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"--{name}-rate must be 0 or more Hz, got {v}")


class Mailbox:
    """The newest ``capacity`` payloads (by default the newest only): a put when full replaces the
    oldest not taken yet (and counts it); ``take`` gives the oldest.

    In lockstep the simulator waits for the answer to each of its samples, so none may be replaced
    unread (by a flood of other payloads on the topic, say): the mailbox then holds many.
    """

    def __init__(self, capacity: int = 1) -> None:
        self._lock = threading.Lock()
        self._items: deque[tuple[bytes, float]] = deque()
        self.capacity = capacity
        self.ready = threading.Event()
        self.replaced = 0

    def put(self, payload: bytes, received: float) -> None:
        with self._lock:
            if len(self._items) >= self.capacity:
                self._items.popleft()
                self.replaced += 1
            self._items.append((payload, received))
            self.ready.set()

    def take(self) -> tuple[bytes, float] | None:
        with self._lock:
            item = self._items.popleft() if self._items else None
            if not self._items:
                self.ready.clear()
            return item


@dataclass(frozen=True)
class ReloadResult:
    """What a reload did: ``outcome`` is ``loaded``, ``unchanged`` or ``failed``; ``knowledge`` is what
    runs now; ``errors`` every error of a failed load (``FILE:LINE:COL: error: ...``); ``events`` the
    event messages sent about it (also the replies to a reload query)."""

    outcome: str
    knowledge: Knowledge
    errors: tuple[str, ...] = ()
    events: tuple[Any, ...] = ()


class AgentNode:
    """The cascade wired to a Zenoh session; :meth:`start` the threads, :meth:`stop` them.

    ``paths`` are the knowledge files and folders ``kb`` was loaded from: what a reload loads again
    (without them a reload fails and says why).  ``watch`` polls them for changes.
    """

    def __init__(
        self,
        kb: KnowledgeBase,
        robot: str,
        session: Any,
        *,
        rates: Rates | None = None,
        threshold: float = DEFAULT_THRESHOLD,
        stale_after: float = 0.5,
        planner: Planner | None = None,
        planner_name: str = "",
        task_planner: TaskPlanner | None = None,
        clock: Clock | None = None,
        state_on_deadlines: bool = False,
        planner_kind: str = "auto",
        sampling: Any = None,
        window: Window | None = None,
        paths: Sequence[PathLike] = (),
        watch: bool = False,
        fatal_after: float = FATAL_AFTER,
        stall_after: dict[str, float] | None = None,
        exit_after: float | None = None,
        lockstep: bool = False,
        confirm: int = DEFAULT_CYCLES,
        tolerances: Mapping[str, Tolerance] | None = None,
        link: PlannerLink | None = None,
        collector: Collector | None = None,
        control_nice: int = DEFAULT_NICE,
        control_realtime: int = DEFAULT_REALTIME,
    ) -> None:
        """``link``: the planner service the planning levels ask (None: in-process planners);
        ``collector``: the process's collector, settled at start and after each reload (a daemon's
        choice; None leaves it alone); ``control_nice``: the control clock thread's nice value, where
        the process may set it (0 leaves it); ``control_realtime`` 1 to 99: that thread under
        SCHED_FIFO at this priority first, where the process may (0: not)."""
        from pug_agent.transport.counters import Counters
        from pug_agent.transport.order import Order
        from pug_agent.transport.topics import Topics

        self.rates = rates or Rates()
        self.rates.check()
        if not (math.isfinite(stale_after) and stale_after > 0):
            raise ValueError(f"--stale-after must be a positive number of seconds, got {stale_after}")
        if not fatal_after > 0:
            raise ValueError(f"--fatal-after must be a positive number of seconds, got {fatal_after}")
        if watch and not paths:
            raise ValueError("--watch needs knowledge files or folders to watch")
        self.robot = robot
        self.session = session
        self.topics = Topics(robot)
        self.clock: Clock = clock or MonotonicClock()
        self.counters = Counters()
        # seq and stamp of percepts; a new publisher taking over is seen by the belief level too
        self.order = Order(window)
        self.stop_event = threading.Event()
        self.started = time.monotonic()
        self.mailbox = Mailbox(LOCKSTEP_MAILBOX if lockstep else 1)
        self.supervisor = Supervisor(
            PROCESS,
            fatal_after=fatal_after,
            on_fatal=self._fatal,
            clock=self.clock.now,
            logger=log,
            exit_after=exit_after,
        )
        self.threshold = threshold
        self.paths = list(paths)
        self.knowledge = describe_kb(kb, self.paths)
        self.reloads = 0
        self.reload_failures = 0
        self._reload_lock = threading.Lock()
        self._reload_requests: queue.Queue[tuple[str, Any]] = queue.Queue()
        default_motion, default_name, default_task, task_name = resolve_planners(
            planner_kind, lockstep, sampling
        )
        self.link = link
        if link is not None:
            link.bind(self._say, lambda: self.knowledge.digest, self.counters)
            planner, planner_name = link.remote.motion, link.remote.name
            task_planner, task_name = link.remote.task, link.remote.name
        if planner is None:
            planner, planner_name = default_motion, default_name
        self.planner_name = planner_name or "planner"
        self.task_name = task_name if task_planner is None or link is not None else "task-planner"
        levels = ("beliefs", "intentions", "plans", "trajectory", "monitor")
        self.out = ZenohOutputs(session, self.topics, robot, levels, PROCESS, reliable=lockstep)
        trace_period = 1.0 / self.rates.trace if self.rates.trace > 0 else math.inf
        self.tracer = Tracer(self.out, trace_period)
        self.collector = collector
        self.control_nice = control_nice
        if not 0 <= control_realtime <= 99:
            raise ValueError(
                f"control_realtime must be a priority from 1 to 99 (0: none), got {control_realtime}"
            )
        self.control_realtime = control_realtime
        self.control_thread_nice = math.nan  # the control clock thread's nice value, once it runs
        self.control_thread_realtime = 0  # its SCHED_FIFO priority, once it runs (0: not)
        # every control goes out through the control clock, which sends the newest again on time
        self.controls = ControlClock(
            self.out.control, self.clock.now, stale_after, lambda text: self._say("state-late", text, {})
        )
        self.cascade = Cascade(
            compile_levels(kb, threshold),
            robot,
            self.controls.send,
            planner=planner,
            planner_name=self.planner_name,
            task_planner=task_planner or default_task,
            stale_after=stale_after,
            on_restart=self._on_restart,
            request_plan=self._request_plan,
            wake=self._wake,
            visitors=[self.tracer],
            confirm=confirm,
            tolerances=tolerances,
            cycle_period=1.0 / self.rates.state,
        )
        c = self.cascade
        self.board, self.belief, self.state, self.monitor, self.motion, self.task = (
            c.board, c.belief, c.state, c.monitor, c.motion, c.task
        )  # fmt: skip
        self.motion_wake = threading.Event()
        self.task_wake = threading.Event()
        self.belief_stats = LoopStats("belief", 0.0)
        limits = {**STALL_AFTER, **(stall_after or {})}
        if lockstep:  # the belief thread runs every level: it may take as long as planning
            limits["belief"] = max(limits["belief"], limits["motion"], limits["task"])
        sup = self.supervisor
        guards = {name: sup.guard(name, stall_after=limits.get(name)) for name in STALL_AFTER}
        self.reload_guard = sup.guard("reload", fatal=False)  # bad knowledge is never fatal
        now = self.clock.now
        control = self._control  # the state step, on its loop
        state_period = 1.0 / self.rates.state
        state_loop: PeriodicLoop | ReactiveLoop = (
            # each new belief state runs the step at once, on the belief thread that inferred it; the
            # state rate is its ceiling and its floor
            ReactiveLoop(
                "state", state_period, control, self.stop_event, self._perceive, clock=self.clock,
                guard=guards["state"],
            )
            if not state_on_deadlines
            else PeriodicLoop(  # fixed deadlines: a new belief state waits for the next one
                "state", state_period, control, self.stop_event, clock=self.clock, guard=guards["state"]
            )
        )  # fmt: skip
        self.loops: dict[str, PeriodicLoop | ReactiveLoop] = {
            "state": state_loop,
            "monitor": PeriodicLoop(
                "monitor",
                1.0 / self.rates.monitor,
                lambda: self.cascade.check(now()),
                self.stop_event,
                clock=self.clock,
                guard=guards["monitor"],
            ),
            "motion": PeriodicLoop(
                "motion",
                1.0 / self.rates.motion,
                self._plan_step,
                self.stop_event,
                clock=self.clock,
                wake=self.motion_wake,
                min_interval=0.2 / self.rates.motion,
                guard=guards["motion"],
            ),
            "task": PeriodicLoop(
                "task",
                1.0 / self.rates.task if self.rates.task > 0 else ON_DEMAND_PERIOD,
                lambda: self.cascade.agenda(now()),
                self.stop_event,
                clock=self.clock,
                wake=self.task_wake,
                guard=guards["task"],
            ),
        }
        if self.rates.task == 0:
            self.loops["task"].stats.period = 0.0  # on demand: no period to jitter around
        if not lockstep:  # in lockstep every sample is answered, on simulated time: no clock of its own
            self.loops["control"] = PeriodicLoop(
                "control", state_period, self.controls.tick, self.stop_event, clock=self.clock,
                guard=guards["control"],
            )  # fmt: skip
        if link is not None:  # the planner process: started again when it exits or hangs
            self.loops["planner"] = PeriodicLoop(
                "planner",
                PLANNER_CHECK,
                link.check,
                self.stop_event,
                clock=self.clock,
                guard=sup.guard("planner", fatal=False),
            )
        self.file_watch: FileWatch | None = None
        if watch:
            self.file_watch = FileWatch(self.paths, lambda why: self.request_reload(why))
            self.loops["watch"] = PeriodicLoop(
                "watch",
                WATCH_INTERVAL,
                self.file_watch.poll,
                self.stop_event,
                clock=self.clock,
                guard=sup.guard("watch", fatal=False),
            )
        self.lockstep: Lockstep | None = None
        if lockstep:
            r = self.rates
            self.lockstep = Lockstep(
                self.cascade,
                (r.state, r.monitor, r.motion, r.task),
                guards,
                {name: loop.stats for name, loop in self.loops.items()},
                (self.motion_wake, self.task_wake),
                self.controls.send,
            )
        self.threads: list[threading.Thread] = []
        self._declared: list[Any] = []
        self.presence = Presence(None)  # the liveliness token, once started
        self._stopped = False
        self._first_beliefs = True
        self._planners_after_control = False

    @property
    def belief_errors(self) -> int:
        return self.supervisor.guards["belief"].errors

    @property
    def failure(self) -> str | None:
        """Why the node could not go on, or None."""
        return self.supervisor.failure

    # ------------------------------------------------------------------ wiring

    def _on_percepts(self, sample: Any) -> None:
        # Zenoh's thread: keep it short; decoding happens on the belief thread
        if sample.kind != zenoh.SampleKind.PUT:
            return  # a DELETE on the key carries no percepts
        try:
            payload = sample.payload.to_bytes()
        except Exception as exc:  # a payload Zenoh cannot hand over is a reject like any other
            self.counters.reject(self.topics.percepts, f"unreadable payload: {exc}", "not-msgpack")
            return
        self.mailbox.put(payload, time.monotonic())

    def _say(self, kind: str, text: str, data: dict[str, Value]) -> None:
        self.out.event(kind, text, data)

    def _on_status(self, query: Any) -> None:
        from pug_agent.transport import codec

        try:
            query.reply(self.topics.status(PROCESS), codec.encode(self.status()))
        except Exception as exc:  # a failed reply must not take the daemon down
            log.warning("status reply failed: %s", exc)
        if "reset" in query.parameters:  # `?reset`: the figures start afresh (a benchmark's new phase)
            self.reset_figures()

    def reset_figures(self) -> None:
        """Forget the loops' recent periods and durations, and the collector's pauses, so that the
        figures of ``status`` describe what comes next; the counts (runs, overruns, ...) go on."""
        for loop in self.loops.values():
            loop.stats.reset_window()
        self.belief_stats.reset_window()
        if self.collector is not None:
            self.collector.reset_window()

    def _on_reload(self, query: Any) -> None:
        self.request_reload("reload query", query)  # answered by the reload thread

    def _request_plan(self, reason: str) -> None:
        self.motion.request(reason)
        self.motion_wake.set()
        if reason.startswith("no-plan"):
            self.task_wake.set()

    def _wake(self, level: str) -> None:
        {"motion": self.motion_wake, "task": self.task_wake}[level].set()

    def _on_restart(self, reason: str) -> None:
        self._request_plan(f"restart: {reason}")
        self.task_wake.set()

    def _plan_step(self) -> None:
        before = (self.motion.discarded, self.motion.refused)
        self.cascade.plan(self.clock.now(), self.clock.now)
        if (self.motion.discarded, self.motion.refused) != before:  # made from what changed meanwhile
            self.motion_wake.set()

    def _belief_thread(self) -> None:
        """The belief thread: belief processing on each new sample, then (by default) state processing
        on the new beliefs, as the reactive state loop paces it; else state runs on its own thread."""
        state = self.loops["state"]
        if isinstance(state, ReactiveLoop) and self.lockstep is None:
            state.run()
            return
        while not self.stop_event.is_set():
            self._perceive(0.1)

    def _perceive(self, timeout: float) -> bool:
        """Wait at most ``timeout`` seconds for percepts; decode the newest and infer beliefs.  True when
        new beliefs were inferred."""
        mailbox = self.mailbox
        if not mailbox.ready.wait(timeout):
            return False
        item = mailbox.take()
        if item is None:
            return False
        return bool(self.supervisor.guards["belief"].call(self._belief_sample, *item))

    def _belief_sample(self, payload: bytes, received: float) -> bool:
        from pug_agent.transport.codec import PerceptsMsg

        topic = self.topics.percepts
        check = self._simulated if self.lockstep is not None else None
        msg = self.counters.decode("percepts", topic, payload, check=check, order=self.order)
        if msg is None:
            return False
        if not isinstance(msg, PerceptsMsg):  # decode("percepts") returns nothing else
            self.counters.reject(topic, f"not a percepts message: {type(msg).__name__}")
            return False
        start = time.monotonic()
        if self.lockstep is not None and msg.time is not None:
            # simulated time: when the sample was taken is when it counts as arrived
            sample = PerceptSample(msg.entities(), msg.seq, msg.time, msg.time, msg.publisher)
            self.cascade.perceive(sample, msg.time)
        else:
            sample = PerceptSample(msg.entities(), msg.seq, msg.stamp, received, msg.publisher)
            self.cascade.perceive(sample, start)
            if self.board.plan.hold:  # no plan to act on: the fallback at once, until the searched plan
                self.cascade.provisional(start, 1.0 / self.rates.state)
        self.belief_stats.record(start, time.monotonic())
        if self._first_beliefs:
            self._first_beliefs = False
            self.motion.request("first percepts")
            if self.lockstep is not None:
                self._wake_planners()
            else:  # after the first state cycle: the planners' threads must not delay its control
                self._planners_after_control = True
        if self.lockstep is not None:
            self.lockstep.after(sample)
        return True

    def _control(self) -> None:
        """The state step; after the first one on beliefs, the planners start."""
        try:
            self.cascade.control(self.clock.now())
        finally:
            if self._planners_after_control:
                self._planners_after_control = False
                self._wake_planners()

    def _wake_planners(self) -> None:
        self.task_wake.set()
        self.motion_wake.set()

    @staticmethod
    def _simulated(msg: Any) -> str | None:
        if getattr(msg, "time", None) is None:
            return "lockstep: percepts without a simulated time (only a simulator in lockstep sends them)"
        return None

    # ------------------------------------------------------------------ reloading

    def request_reload(self, reason: str, query: Any = None) -> None:
        """Ask the reload thread to load the knowledge again (``query``: answer it with the events)."""
        self._reload_requests.put((reason, query))

    def _reload_thread(self) -> None:
        requests = self._reload_requests
        while not self.stop_event.is_set():
            try:
                batch = [requests.get(timeout=0.1)]
            except queue.Empty:
                continue
            while True:  # requests that came meanwhile are served by the same reload
                try:
                    batch.append(requests.get_nowait())
                except queue.Empty:
                    break
            self.reload_guard.call(self._reload_batch, batch)

    def _reload_batch(self, batch: list[tuple[str, Any]]) -> None:
        reasons = "; ".join(dict.fromkeys(reason for reason, _ in batch))
        events: tuple[Any, ...] = ()
        try:
            events = self.reload(reasons).events
        finally:  # every query is answered, even when the reload itself broke
            if not events:
                events = (self.out.event_msg("reload-failed", "the reload did not finish (see the log)", {}),)
            for _, query in batch:
                if query is not None:
                    self._reply(query, events)

    def _reply(self, query: Any, events: Sequence[Any]) -> None:
        from pug_agent.transport import codec

        try:
            for msg in events:
                if msg is not None:
                    query.reply(self.topics.reload(PROCESS), codec.encode(msg))
            query.drop()
        except Exception as exc:  # the asker may be gone; the events went out on the topic anyway
            log.warning("reload reply failed: %s", exc)

    def reload(self, reason: str = "reload") -> ReloadResult:
        """Load the knowledge from its paths again and install it between cycles; bad knowledge
        keeps the running one and is reported with every error.  Never raises for bad knowledge."""
        with self._reload_lock:
            old = self.knowledge
            try:
                if not self.paths:
                    raise PugError("no knowledge files to reload (the knowledge was given in-process)")
                new = load_knowledge(self.paths, old.generation + 1)
                if new.digest == old.digest:
                    msg = self.out.event_msg(
                        "knowledge-unchanged",
                        f"knowledge unchanged ({reason}): still {old.short}, generation {old.generation}",
                        {"sha256": old.digest, "generation": float(old.generation)},
                    )
                    return ReloadResult("unchanged", old, (), (msg,))
                interpreters = compile_levels(new.kb, self.threshold)
            except PugError as exc:
                return self._reload_failed(old, reason, error_lines(exc))
            except Exception as exc:  # a bug while loading: logged, reported, the old knowledge runs on
                log.exception("reloading the knowledge")
                return self._reload_failed(
                    old, reason, [f"error: internal error while loading the knowledge: {describe(exc)}"]
                )
            return self._install(new, interpreters, reason)

    def _install(self, new: Knowledge, interpreters: Interpreters, reason: str) -> ReloadResult:
        cycle = control_seq = 0

        def also() -> None:  # with the interpreters, between two state steps, under the board's lock
            nonlocal cycle, control_seq
            self.knowledge = new
            cycle = self.state.cycles
            control_seq = self.out.sent.get("control", 0)  # the seq the next control message gets

        dropped = self.cascade.install(interpreters, self.clock.now(), also)
        if self.collector is not None:  # the old knowledge freed, the new one frozen
            self.collector.settle(again=True)
        self.reloads += 1
        if self.link is not None:
            self.link.reloaded()
        self.task_wake.set()
        self._request_plan(f"knowledge reloaded: {reason}")
        text = (
            f"knowledge {new.short} loaded ({reason}): generation {new.generation}, {len(new.files)} files"
            + (f"; {dropped}" if dropped else "; the plan is kept")
        )
        data: dict[str, Value] = {
            "sha256": new.digest,
            "generation": float(new.generation),
            "files": float(len(new.files)),
            "state_cycle": float(cycle),
            "control_seq": float(control_seq),
        }
        msg = self.out.event_msg("knowledge-loaded", text, data)
        return ReloadResult("loaded", new, (), (msg,))

    def _reload_failed(self, old: Knowledge, reason: str, errors: list[str]) -> ReloadResult:
        self.reload_failures += 1
        events = [self.out.event_msg("knowledge-error", line, {}) for line in errors[:MAX_ERRORS]]
        more = len(errors) - MAX_ERRORS
        summary = (
            f"knowledge not reloaded ({reason}): {len(errors)} error(s)"
            + (f" ({more} not sent as events)" if more > 0 else "")
            + f"; still running {old.short}, generation {old.generation}"
        )
        events.append(
            self.out.event_msg(
                "reload-failed",
                summary,
                {"errors": float(len(errors)), "sha256": old.digest, "generation": float(old.generation)},
            )
        )
        return ReloadResult("failed", old, tuple(errors), tuple(events))

    # ------------------------------------------------------------------ life cycle

    def start(self) -> None:
        s, sup = self.session, self.supervisor
        self._declared.append(
            s.declare_subscriber(self.topics.percepts, sup.handler("on-percepts", self._on_percepts))
        )
        self._declared.append(
            s.declare_queryable(self.topics.status(PROCESS), sup.handler("on-status", self._on_status))
        )
        self._declared.append(
            s.declare_queryable(self.topics.reload(PROCESS), sup.handler("on-reload", self._on_reload))
        )
        if self.link is not None:
            self.link.start()
            # the agent is up once its planner is (bounded): whoever waits for this agent's token (pug
            # run, a simulator in lockstep) then gets searched plans at once; in lockstep a plan asked
            # for before the planner is up would be the fallback, and the run another run
            wait = LOCKSTEP_PLANNER_WAIT if self.lockstep is not None else PLANNER_START_WAIT
            if not self.link.remote.wait_up(wait):
                log.warning("no planner after %g s; planning falls back until one answers", wait)
        self.presence = Presence(s.liveliness().declare_token(self.topics.alive(PROCESS)))
        k = self.knowledge
        self.out.event(
            "started",
            f"agent for {self.robot}: state {self.rates.state} Hz, monitor {self.rates.monitor} Hz, "
            f"motion {self.rates.motion} Hz ({self.planner_name}), task "
            f"{self.rates.task or 'on demand'} ({self.task_name}); knowledge {k.short}"
            + ("; in lockstep with the simulator" if self.lockstep is not None else ""),
            {"sha256": k.digest, "generation": float(k.generation)},
        )
        stop = self.stop_event
        if self.collector is not None:  # what is loaded by now lives as long as the process
            self.collector.settle()
        self.threads = [
            sup.thread("belief", self._belief_thread, stop),
            sup.thread("reload", self._reload_thread, stop),
        ]
        for name, loop in self.loops.items():
            if isinstance(loop, ReactiveLoop):  # the reactive state loop runs on the belief thread
                continue
            if self.lockstep is not None and name in STALL_AFTER:  # the levels run on the belief thread
                continue
            run = self._control_thread if name == "control" else loop.run
            self.threads.append(sup.thread(name, run, stop))
        for t in self.threads:
            t.start()
        sup.start_watchdog(stop)

    def _control_thread(self) -> None:
        """The control clock's loop, at a raised priority where the process may raise it."""
        self.control_thread_nice, done = raise_priority(self.control_nice, self.control_realtime)
        self.control_thread_realtime = realtime_priority()
        log.info("control clock thread %d: priority %s", threading.get_native_id(), done)
        self.loops["control"].run()

    def _fatal(self, reason: str) -> None:
        """The node cannot go on: stop the loops, leave (the token first), stop the robot, say why."""
        self.stop_event.set()
        self.presence.withdraw()
        try:
            self.controls.send(self.state.zero_controls(), None, "agent-failed")
            self.out.event("failed", f"agent cannot go on: {reason}", {})
        except Exception as exc:  # the session may be gone: the token's withdrawal has said it
            log.warning("messages after the failure not sent: %s", exc)

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the loops; a last zero control goes out so the robot does not coast."""
        if self._stopped:
            return
        self._stopped = True
        self.stop_event.set()
        deadline = time.monotonic() + timeout
        for t in self.threads:
            t.join(max(0.0, deadline - time.monotonic()))
        try:
            self.controls.send(self.state.zero_controls(), None, "agent-stopping")
            self.out.event("stopping", "agent stopping: zero control sent", {})
        except Exception as exc:  # the session may be closing already
            log.debug("final messages: %s", exc)
        self.presence.withdraw()
        for d in reversed(self._declared):
            try:
                d.undeclare()
            except Exception as exc:
                log.debug("undeclare: %s", exc)
        if self.link is not None:
            self.link.close()
        if self.collector is not None:
            self.collector.close()
        self.out.close()

    # ------------------------------------------------------------------ status

    def loop_summaries(self) -> dict[str, dict[str, Any]]:
        out = {name: loop.stats.summary() for name, loop in self.loops.items()}
        out["belief"] = self.belief_stats.summary()
        return out

    def status(self) -> Any:
        from pug_agent.transport import codec

        loops: dict[str, dict[str, float | int]] = {}
        for name, s in self.loop_summaries().items():
            loops[name] = {
                k: v for k, v in s.items() if isinstance(v, (int, float)) and not isinstance(v, bool)
            }
        plan = self.board.plan
        k = self.knowledge
        values: dict[str, float | str] = {
            "robot": self.robot,
            "planner": self.planner_name,
            "plan_version": float(plan.version),
            "plan_size": float(len(plan.intentions)),
            "plan_ms_last": self.motion.last_ms,
            "plan_ms_max": self.motion.max_ms,
            "planner_errors": float(self.motion.failures),
            "plans_discarded": float(self.motion.discarded),
            "plans_refused": float(self.motion.refused),
            "provisional_plans": float(self.motion.provisional_plans),
            "monitor_failures": float(self.monitor.failures),
            "divergences": float(self.cascade.execution.divergences),
            "segments_done": float(self.cascade.execution.segments_done),
            "achievements": float(self.state.confirmation.confirmed),
            "stale": 1.0 if self.state.stale else 0.0,
            "stale_cycles": float(self.state.stale_cycles),
            "awaiting_plan_cycles": float(self.state.waiting_cycles),
            "state_cycles": float(self.state.cycles),
            "percepts_replaced": float(self.mailbox.replaced),
            "percept_restarts": float(self.board.epoch),
            "messages_dropped": float(self.out.dropped),
            "knowledge_sha256": k.digest,
            "knowledge_loaded_at": k.loaded_at,
            "knowledge_generation": float(k.generation),
            "knowledge_files": float(len(k.files)),
            "reloads": float(self.reloads),
            "reload_failures": float(self.reload_failures),
            "lockstep": 1.0 if self.lockstep is not None else 0.0,
            **self.controls.values(),
            "held_controls": float(self.lockstep.held if self.lockstep is not None else self.controls.held),
            **({"control_nice": self.control_thread_nice} if math.isfinite(self.control_thread_nice) else {}),
            **(
                {"control_realtime": float(self.control_thread_realtime)}
                if self.control_thread_realtime
                else {}
            ),
            **(self.collector.values() if self.collector is not None else {}),
            **(self.link.values() if self.link is not None else {"planner_state": "in-process"}),
        }
        return codec.StatusMsg(
            self.out._next("status"),
            time.time(),
            PROCESS,
            time.monotonic() - self.started,
            loops,
            self.counters.snapshot(),
            values,
            self.supervisor.health(),
            publisher=self.out.publisher,
        )


# --------------------------------------------------------------------------- command line


def add_agent_args(p: argparse.ArgumentParser) -> None:
    from pug_agent.transport.order import add_window_args
    from pug_agent.transport.session import add_zenoh_args

    p.add_argument("kb", nargs="*", metavar="KB", help="knowledge files or folders (default: robot2d)")
    p.add_argument("--robot", default="R1", metavar="ID", help="the robot this agent controls (R1)")
    p.add_argument("--state-rate", type=float, default=20.0, metavar="HZ", help="state processing (20)")
    p.add_argument("--monitor-rate", type=float, default=10.0, metavar="HZ", help="monitoring (10)")
    p.add_argument("--motion-rate", type=float, default=1.0, metavar="HZ", help="motion planning (1)")
    p.add_argument("--task-rate", type=float, default=0.0, metavar="HZ", help="task planning (0: on demand)")
    p.add_argument("--trace-rate", type=float, default=5.0, metavar="HZ", help="trace messages per level (5)")
    p.add_argument(
        "--stale-after",
        type=float,
        default=0.5,
        metavar="S",
        help="zero control when percepts are older (0.5)",
    )
    p.add_argument(
        "--threshold", type=float, default=DEFAULT_THRESHOLD, metavar="X",
        help=f"veracity at which a belief is held ({DEFAULT_THRESHOLD:g})",
    )  # fmt: skip
    p.add_argument(
        "--state-on-deadlines",
        action="store_true",
        help="run state processing on the state rate's deadlines only (a new belief state waits for "
        "the next); default: at once on each new belief state, at most and at least at the state rate",
    )
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="share simulated time with the simulator (pug sim --lockstep): run every level on each "
        "percept sample in turn, on the samples' simulated time, answering each with a control; planning "
        "takes no simulated time (docs/runtime.md)",
    )
    p.add_argument(
        "--planner",
        choices=["auto", "goals"],
        default="auto",
        help="motion planner: auto (pug_agent.planning's when present) or goals (the skills that "
        "target each goal, no search)",
    )
    p.add_argument(
        "--planning",
        choices=["process", "threads"],
        default="process",
        help="where motion and task planning run: process (a `pug planner` the agent starts, restarts "
        "when it exits or hangs, and asks over Zenoh) or threads (of the agent's own interpreter)",
    )
    p.add_argument(
        "--planner-at",
        metavar="SERVICE",
        help="ask the planner service SERVICE (pug/SERVICE/plan/..., a `pug planner --service SERVICE` "
        "reached through this agent's Zenoh session) instead of starting one",
    )
    p.add_argument(
        "--confirm",
        type=int,
        default=DEFAULT_CYCLES,
        metavar="N",
        help=f"pay an achievement once it holds on N new percept samples in a row ({DEFAULT_CYCLES}; 1: at "
        "once, the paper's rule)",
    )
    p.add_argument(
        "--tolerance",
        action="append",
        default=[],
        metavar="ATTR=LIMIT[:PERIOD]",
        help="how far an observed ATTR may be from its prediction before the plan is diverging "
        "(default distance=0.1 angle=6:360; repeatable)",
    )
    p.add_argument(
        "--sensor-noise",
        action="append",
        default=[],
        metavar="ATTR=SIGMA",
        help="the standard deviation of the sensor's readings of ATTR, which widens its tolerance "
        "(e.g. distance=0.05 angle=3; repeatable)",
    )
    p.add_argument(
        "--fatal-after",
        type=float,
        default=FATAL_AFTER,
        metavar="S",
        help=f"exit (code {EXIT_FAILED}, token withdrawn, zero control sent) when a loop has failed on "
        f"every run for S seconds ({FATAL_AFTER:g})",
    )
    p.add_argument(
        "--watch",
        action="store_true",
        help="reload the knowledge when its files change (also on SIGHUP and `pug reload`, always)",
    )
    p.add_argument(
        "--control-nice",
        type=int,
        default=DEFAULT_NICE,
        metavar="N",
        help=f"the nice value of the control clock's thread, which sends the newest control on time "
        f"({DEFAULT_NICE}; Linux, where the process may: root or CAP_SYS_NICE; 0 leaves it)",
    )
    p.add_argument(
        "--control-realtime",
        type=int,
        default=DEFAULT_REALTIME,
        metavar="PRIO",
        help=f"run the control clock's thread under the real-time policy SCHED_FIFO at PRIO, 1-99 "
        f"({DEFAULT_REALTIME}; Linux, root or CAP_SYS_NICE; where refused, --control-nice; 0: never; "
        'docs/runtime.md, "The control loop")',
    )
    p.add_argument(
        "--switch-interval",
        type=float,
        default=DEFAULT_SWITCH_MS,
        metavar="MS",
        help="how long a thread may hold the interpreter lock while another waits for it, in ms "
        f"({DEFAULT_SWITCH_MS:g}; Python's own is 5): shorter, the control clock waits less",
    )
    p.add_argument(
        "--gc-as-is",
        action="store_true",
        help="leave Python's garbage collector as it is (default: collect once and freeze what is loaded, "
        "at start and after each reload, so that collections stay short; docs/runtime.md)",
    )
    p.add_argument("--duration", type=float, default=0.0, metavar="S", help="stop after S seconds (0: never)")
    p.set_defaults(default_log_level="INFO")  # -v, -q and --log-level come with every command
    add_window_args(p)
    from pug_agent.planning.cli import add_sampling_args

    add_sampling_args(p)
    add_zenoh_args(p)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "agent",
        help="run the agent daemon: percepts in, controls out, over Zenoh",
        description="Run PUG's cascade on a robot's topics (pug/<robot>/...) until a stop signal (SIGINT, "
        "SIGTERM, ...: a final zero control is sent); SIGHUP reloads the knowledge.  Exit 3 when a loop "
        "could not go on.",
    )
    add_agent_args(p)
    p.set_defaults(func=cmd_agent)


def cmd_agent(args: argparse.Namespace) -> int:
    # first of all, so that no signal ends the process without its final zero control
    signals = Signals(reload=True)
    signals.install()
    try:
        return _run_agent(args, signals)
    finally:
        signals.restore()


def _run_agent(args: argparse.Namespace, signals: Signals) -> int:
    from pug_agent.planning.cli import sampling_of
    from pug_agent.runtime.defaults import knowledge_dir
    from pug_agent.transport.order import window_from_args
    from pug_agent.transport.session import config_from_args, open_session
    from pug_agent.transport.topics import check_chunk

    logging.basicConfig(
        level=getattr(logging, args.log_level),
        format="%(asctime)s agent %(levelname)s %(message)s",
        stream=sys.stderr,
    )
    paths: list[PathLike] = list(args.kb) or [knowledge_dir("robot2d")]
    knowledge = load_knowledge(paths, 1)
    sampling = sampling_of(args)  # (a PugError for a bad one)
    try:
        conf = config_from_args(args)
        rates = Rates(args.state_rate, args.monitor_rate, args.motion_rate, args.task_rate, args.trace_rate)
        rates.check()
        window = window_from_args(args)
        limits = dict(parse_tolerance(t) for t in args.tolerance)
        checked = tolerances(limits, dict(parse_noise(n) for n in args.sensor_noise))
        if not -20 <= args.control_nice <= 19:
            raise ValueError(f"--control-nice must be a nice value from -20 to 19, got {args.control_nice}")
        if not 0 <= args.control_realtime <= 99:
            raise ValueError(
                f"--control-realtime must be a priority from 1 to 99 (0: none), got {args.control_realtime}"
            )
        if not (math.isfinite(args.switch_interval) and 0.05 <= args.switch_interval <= 100.0):
            raise ValueError(f"--switch-interval must be from 0.05 to 100 ms, got {args.switch_interval}")
        if args.confirm < 1:
            raise ValueError(f"--confirm must be at least 1, got {args.confirm}")
        if args.planner_at is not None:
            check_chunk(args.planner_at, "--planner-at")
            if args.planning == "threads" or args.planner == "goals":
                raise ValueError(
                    "--planner-at asks a planner service: not with --planning threads or --planner goals"
                )
    except ValueError as exc:
        raise PugError(str(exc)) from None
    # a CPU-bound thread hands the GIL back sooner (Python's default 5 ms): the control clock waits less
    sys.setswitchinterval(args.switch_interval / 1000.0)
    with open_session(conf) as session:
        link = planner_link(args, paths, session, conf, sampling)
        try:
            node = AgentNode(
                knowledge.kb,
                args.robot,
                session,
                rates=rates,
                threshold=args.threshold,
                stale_after=args.stale_after,
                state_on_deadlines=args.state_on_deadlines,
                planner_kind=args.planner,
                sampling=sampling,
                window=window,
                paths=paths,
                watch=args.watch,
                fatal_after=args.fatal_after,
                exit_after=EXIT_GRACE,
                lockstep=args.lockstep,
                confirm=args.confirm,
                tolerances=checked,
                link=link,
                collector=Collector(freeze=not args.gc_as_is),
                control_nice=args.control_nice,
                control_realtime=args.control_realtime,
            )
        except ValueError as exc:
            if link is not None:
                link.close()
            raise PugError(str(exc)) from None
        try:
            node.start()
            k = node.knowledge.short
            log.info("agent %s running (%s), knowledge %s", args.robot, node.planner_name, k)
            serve(node, signals, args.duration)
        finally:
            node.stop()
        summary = node.loop_summaries()["state"]
        log.info(
            "agent %s stopped: state %s Hz, %d overruns, jitter p99 %s ms",
            args.robot,
            summary["rate_hz"],
            summary["overruns"],
            summary["jitter_p99_ms"],
        )
    node.supervisor.exited()  # out of its loops and its session by itself: no hard exit needed
    if node.failure is not None:
        log.error("agent %s failed: %s", args.robot, node.failure)
        return EXIT_FAILED
    return 0


def planner_link(
    args: argparse.Namespace,
    paths: Sequence[PathLike],
    session: Any,
    conf: zenoh.Config,
    sampling: Any = None,
) -> PlannerLink | None:
    """The planner service the agent asks: one named by ``--planner-at`` on the agent's session, or
    (by default) its own planner process on a private loopback link; None for in-process planning.

    In a secured profile the private link is mutual TLS too: the agent's session on it takes the agent's
    role configuration (``--config``), the planner the ``planner`` role's file beside it.  Without that
    file, the agent plans on its threads (and says why).  ``sampling``: its own planner process's, for
    knowledge that draws (None: the planner's default)."""
    from pug_agent.transport.counters import Counters
    from pug_agent.transport.protected import is_secured

    lockstep = bool(args.lockstep)
    if args.planner_at is not None:
        remote = RemotePlanner(
            session, args.planner_at, args.robot, str, args.threshold, Counters(), lockstep=lockstep
        )
        return PlannerLink(remote)
    if args.planning == "threads" or args.planner == "goals":
        return None
    secured: tuple[str, str] | None = None
    if is_secured(conf):
        planner_config = Path(args.config).parent / "planner.json5" if args.config else None
        if planner_config is None or not planner_config.is_file():
            log.warning(
                "secured, but no planner.json5 beside --config (a profile of `pug secure init` has one): "
                "planning on the agent's threads"
            )
            return None
        secured = (str(args.config), str(planner_config))
    own = OwnPlanner([str(p) for p in paths], args.robot, args.threshold, secured, args.log_level, sampling)
    remote = RemotePlanner(
        own.session, args.robot, args.robot, str, args.threshold, Counters(), lockstep=lockstep
    )
    return PlannerLink(remote, own)


def serve(node: AgentNode, signals: Signals, duration: float = 0.0) -> None:
    """Run until a stop signal, the node's failure or ``duration`` seconds (0: no limit); SIGHUP
    reloads the knowledge and never stops it."""
    end = time.monotonic() + duration if duration > 0 else math.inf
    while True:
        if signals.take_hup():
            node.request_reload("SIGHUP")
        if signals.stop.is_set() or node.failure is not None or time.monotonic() >= end:
            return
        # the safety work of a failure is done where it is detected; here only the cleanup waits
        signals.wake.wait(min(0.2, max(0.0, end - time.monotonic())))
        signals.wake.clear()
