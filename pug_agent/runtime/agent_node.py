"""The agent daemon, ``pug agent``: the cascade on its loops, over Zenoh.

Threads (each level on its own, so none waits for a slower one):

=============  ============================  ===============================================
thread         when                          what
=============  ============================  ===============================================
``belief``     every new percept sample      decode the newest sample (older ones are
                                             dropped unread), infer beliefs
``state``      20 Hz deadlines               utilities, controls; publish ``control``
``monitor``    10 Hz deadlines               is the plan failing?  wake ``motion``
``motion``     1 Hz, or woken by monitor     call the planner; install the new plan
``task``       on demand / slow rate         the goal agenda
=============  ============================  ===============================================

The percept subscriber's callback only stores the newest payload in a
one-slot mailbox and sets an event (what ``RingChannel(1)`` does, but the
belief thread can wait on it with a timeout and stop cleanly).  Decoding
happens on the belief thread through :class:`Counters`, so a malformed
payload is dropped, counted and logged, and never reaches the cycle.
"""

from __future__ import annotations

import argparse
import itertools
import logging
import math
import signal
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import zenoh

from pug_agent.cycle import DEFAULT_THRESHOLD, Interpreter
from pug_agent.knowledge import KnowledgeBase
from pug_agent.runtime.cascade import (
    BeliefLevel,
    Board,
    Item,
    MonitorLevel,
    MotionLevel,
    PerceptSample,
    Planner,
    StateLevel,
    TaskLevel,
    TaskPlanner,
    Value,
)
from pug_agent.runtime.loops import Clock, LoopStats, MonotonicClock, PeriodicLoop
from pug_agent.runtime.planners import resolve_planners
from pug_agent.skills import Controls

if TYPE_CHECKING:
    from pug_agent.transport.order import Window

log = logging.getLogger("pug.agent")

PROCESS = "agent"
ON_DEMAND_PERIOD = 3600.0  # an on-demand loop's "period": it runs when woken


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
    """The newest payload only; a put replaces what was not taken yet (and counts it)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._item: tuple[bytes, float] | None = None
        self.ready = threading.Event()
        self.replaced = 0

    def put(self, payload: bytes, received: float) -> None:
        with self._lock:
            if self._item is not None:
                self.replaced += 1
            self._item = (payload, received)
            self.ready.set()

    def take(self) -> tuple[bytes, float] | None:
        with self._lock:
            item, self._item = self._item, None
            self.ready.clear()
            return item


class ZenohOutputs:
    """The cascade's outputs as messages on the robot's topics."""

    def __init__(self, session: Any, topics: Any, robot: str, trace_levels: Sequence[str]) -> None:
        from pug_agent.transport import codec
        from pug_agent.transport.order import new_publisher_id

        self.codec = codec
        self.publisher = new_publisher_id(PROCESS)  # this run's id in every message's envelope
        self.session = session
        self.topics = topics
        self.robot = robot
        self._seq: dict[str, itertools.count[int]] = {}
        self._lock = threading.Lock()
        self.control_pub = session.declare_publisher(topics.control)
        self.event_pub = session.declare_publisher(topics.events)
        self.trace_pubs = {lvl: session.declare_publisher(topics.trace(lvl)) for lvl in trace_levels}
        self.sent: dict[str, int] = {}
        self.dropped = 0
        self.last_control: dict[str, float] = {}

    def _next(self, key: str) -> int:
        with self._lock:
            counter = self._seq.setdefault(key, itertools.count())
            self.sent[key] = self.sent.get(key, 0) + 1
            return next(counter)

    def _put(self, pub: Any, msg: Any) -> None:
        pub.put(self.codec.encode(msg))

    def control(self, controls: Controls, sample: PerceptSample | None, note: str) -> None:
        values: dict[str, float] = {}
        for (_, ident), attrs in controls.items():
            if ident == self.robot:
                for k, v in attrs.items():
                    values[k] = values.get(k, 0.0) + v
        try:
            msg = self.codec.ControlMsg(
                self._next("control"),
                time.time(),
                self.robot,
                values,
                None if sample is None else sample.seq,
                note,
                publisher=self.publisher,
            )
            self._put(self.control_pub, msg)
        except self.codec.MessageError as exc:  # a bug upstream; never a crash
            self.dropped += 1
            log.error("control not sent: %s", exc)
            return
        self.last_control = values

    def event(self, kind: str, text: str, data: dict[str, Value]) -> None:
        try:
            msg = self.codec.EventMsg(
                self._next("events"),
                time.time(),
                kind,
                PROCESS,
                text[: self.codec.MAX_TEXT],
                {k: v for k, v in data.items() if not isinstance(v, float) or math.isfinite(v)},
                publisher=self.publisher,
            )
            self._put(self.event_pub, msg)
        except self.codec.MessageError as exc:
            self.dropped += 1
            log.error("event %s not sent: %s", kind, exc)
            return
        log.info("event %s: %s", kind, text)

    def trace(self, level: str, cycle: int, items: list[Item]) -> None:
        pub = self.trace_pubs.get(level)
        if pub is None:
            with self._lock:
                pub = self.trace_pubs.get(level)
                if pub is None:
                    pub = self.trace_pubs[level] = self.session.declare_publisher(self.topics.trace(level))
        c = self.codec
        try:
            msg = c.TraceMsg(
                self._next(f"trace/{level}"),
                time.time(),
                level,
                cycle,
                tuple(c.TraceItem(k, n, a, v) for k, n, a, v in items[: c.MAX_ITEMS]),
                publisher=self.publisher,
            )
            self._put(pub, msg)
        except c.MessageError as exc:
            self.dropped += 1
            log.warning("trace/%s not sent: %s", level, exc)

    def close(self) -> None:
        for pub in [self.control_pub, self.event_pub, *self.trace_pubs.values()]:
            try:
                pub.undeclare()
            except Exception as exc:  # already closed with the session
                log.debug("undeclare: %s", exc)


class AgentNode:
    """The cascade wired to a Zenoh session; :meth:`start` the threads, :meth:`stop` them."""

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
        state_on_percepts: bool = False,
        planner_kind: str = "auto",
        window: Window | None = None,
    ) -> None:
        from pug_agent.transport.counters import Counters
        from pug_agent.transport.order import Order
        from pug_agent.transport.topics import Topics

        self.rates = rates or Rates()
        self.rates.check()
        if not (math.isfinite(stale_after) and stale_after > 0):
            raise ValueError(f"--stale-after must be a positive number of seconds, got {stale_after}")
        self.kb = kb
        self.robot = robot
        self.session = session
        self.topics = Topics(robot)
        self.clock: Clock = clock or MonotonicClock()
        self.counters = Counters()
        # seq and stamp of percepts; `order.on_restart` is called when a new publisher takes over
        self.order = Order(window)
        self.stop_event = threading.Event()
        self.started = time.monotonic()
        self.mailbox = Mailbox()
        self.board = Board()
        default_motion, default_name, default_task, task_name = resolve_planners(planner_kind)
        if planner is None:
            planner, planner_name = default_motion, default_name
        self.planner_name = planner_name or "planner"
        self.task_name = task_name if task_planner is None else "task-planner"
        self.out = ZenohOutputs(
            session, self.topics, robot, ("beliefs", "intentions", "plans", "trajectory", "monitor")
        )
        trace_period = 1.0 / self.rates.trace if self.rates.trace > 0 else math.inf
        control_interp = Interpreter(kb, threshold)
        self.belief = BeliefLevel(control_interp, self.board, self.out, trace_period)
        self.state = StateLevel(control_interp, self.board, self.out, robot, stale_after, trace_period)
        self.motion_wake = threading.Event()
        self.task_wake = threading.Event()
        self.state_wake = threading.Event() if state_on_percepts else None
        self.monitor = MonitorLevel(self.board, self.out, self._request_plan)
        self.motion = MotionLevel(
            planner, Interpreter(kb, threshold), self.board, self.out, self.planner_name
        )
        self.task = TaskLevel(task_planner or default_task, Interpreter(kb, threshold), self.board, self.out)
        self.belief_stats = LoopStats("belief", 0.0)
        self.belief_errors = 0
        now = self.clock.now
        self.loops = {
            # on percepts: each new belief runs the step at once (but not sooner than 0.8 of a period
            # after the last run); deadlines two periods apart keep it going when percepts stop
            "state": PeriodicLoop(
                "state",
                (2.0 if state_on_percepts else 1.0) / self.rates.state,
                lambda: self.state.step(now()),
                self.stop_event,
                clock=self.clock,
                wake=self.state_wake,
                min_interval=0.8 / self.rates.state,
                on_error=self._loop_error,
            ),
            "monitor": PeriodicLoop(
                "monitor",
                1.0 / self.rates.monitor,
                lambda: self.monitor.step(now()),
                self.stop_event,
                clock=self.clock,
                on_error=self._loop_error,
            ),
            "motion": PeriodicLoop(
                "motion",
                1.0 / self.rates.motion,
                self._plan_step,
                self.stop_event,
                clock=self.clock,
                wake=self.motion_wake,
                min_interval=0.2 / self.rates.motion,
                on_error=self._loop_error,
            ),
            "task": PeriodicLoop(
                "task",
                1.0 / self.rates.task if self.rates.task > 0 else ON_DEMAND_PERIOD,
                lambda: self.task.step(now()),
                self.stop_event,
                clock=self.clock,
                wake=self.task_wake,
                on_error=self._loop_error,
            ),
        }
        if self.rates.task == 0:
            self.loops["task"].stats.period = 0.0  # on demand: no period to jitter around
        self.threads: list[threading.Thread] = []
        self._declared: list[Any] = []
        self._first_beliefs = True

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

    def _on_status(self, query: Any) -> None:
        from pug_agent.transport import codec

        try:
            query.reply(self.topics.status(PROCESS), codec.encode(self.status()))
        except Exception as exc:  # a failed reply must not take the daemon down
            log.warning("status reply failed: %s", exc)

    def _request_plan(self, reason: str) -> None:
        self.motion.request(reason)
        self.motion_wake.set()
        if reason.startswith("no-plan"):
            self.task_wake.set()

    def _loop_error(self, name: str, exc: BaseException) -> None:
        log.error("loop %s: %s: %s", name, type(exc).__name__, exc)

    def _plan_step(self) -> None:
        self.motion.step(self.clock.now(), self.clock.now)

    def _belief_thread(self) -> None:
        from pug_agent.transport.codec import PerceptsMsg

        topic = self.topics.percepts
        mailbox = self.mailbox
        while not self.stop_event.is_set():
            if not mailbox.ready.wait(0.1):
                continue
            item = mailbox.take()
            if item is None:
                continue
            payload, received = item
            msg = self.counters.decode("percepts", topic, payload, order=self.order)
            if msg is None:
                continue
            if not isinstance(msg, PerceptsMsg):  # decode("percepts") returns nothing else
                self.counters.reject(topic, f"not a percepts message: {type(msg).__name__}")
                continue
            start = time.monotonic()
            try:
                self.belief.step(PerceptSample(msg.entities(), msg.seq, msg.stamp, received), start)
            except Exception as exc:  # counted and logged; the next sample is processed as usual
                self.belief_errors += 1
                log.error("belief processing: %s: %s", type(exc).__name__, exc)
                continue
            self.belief_stats.record(start, time.monotonic())
            if self.state_wake is not None:
                self.state_wake.set()
            if self._first_beliefs:
                self._first_beliefs = False
                self.task_wake.set()
                self.motion.request("first percepts")
                self.motion_wake.set()

    # ------------------------------------------------------------------ life cycle

    def start(self) -> None:
        s = self.session
        self._declared.append(s.declare_subscriber(self.topics.percepts, self._on_percepts))
        self._declared.append(s.declare_queryable(self.topics.status(PROCESS), self._on_status))
        self._declared.append(s.liveliness().declare_token(self.topics.alive(PROCESS)))
        self.out.event(
            "started",
            f"agent for {self.robot}: state {self.rates.state} Hz, monitor {self.rates.monitor} Hz, "
            f"motion {self.rates.motion} Hz ({self.planner_name}), task "
            f"{self.rates.task or 'on demand'} ({self.task_name})",
            {},
        )
        self.threads = [threading.Thread(target=self._belief_thread, name="belief", daemon=True)]
        for name, loop in self.loops.items():
            self.threads.append(threading.Thread(target=loop.run, name=name, daemon=True))
        for t in self.threads:
            t.start()

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the loops; a last zero control goes out so the robot does not coast."""
        if self.stop_event.is_set():
            return
        self.stop_event.set()
        deadline = time.monotonic() + timeout
        for t in self.threads:
            t.join(max(0.0, deadline - time.monotonic()))
        try:
            self.out.control(self.state.zero_controls(), None, "agent-stopping")
            self.out.event("stopping", "agent stopping: zero control sent", {})
        except Exception as exc:  # the session may be closing already
            log.debug("final messages: %s", exc)
        for d in reversed(self._declared):
            try:
                d.undeclare()
            except Exception as exc:
                log.debug("undeclare: %s", exc)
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
        values: dict[str, float | str] = {
            "robot": self.robot,
            "planner": self.planner_name,
            "plan_version": float(plan.version),
            "plan_size": float(len(plan.intentions)),
            "plan_ms_last": self.motion.last_ms,
            "plan_ms_max": self.motion.max_ms,
            "planner_errors": float(self.motion.failures),
            "monitor_failures": float(self.monitor.failures),
            "stale": 1.0 if self.state.stale else 0.0,
            "stale_cycles": float(self.state.stale_cycles),
            "state_cycles": float(self.state.cycles),
            "percepts_replaced": float(self.mailbox.replaced),
            "belief_errors": float(self.belief_errors),
            "messages_dropped": float(self.out.dropped),
        }
        return codec.StatusMsg(
            self.out._next("status"),
            time.time(),
            PROCESS,
            time.monotonic() - self.started,
            loops,
            self.counters.snapshot(),
            values,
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
    p.add_argument("--threshold", type=float, default=DEFAULT_THRESHOLD, metavar="X", help="belief threshold")
    p.add_argument(
        "--state-on-percepts",
        action="store_true",
        help="run state processing as soon as new beliefs arrive (at most 1.25 times the state rate, "
        "at least half of it); default: on the state rate's deadlines",
    )
    p.add_argument(
        "--planner",
        choices=["auto", "goals"],
        default="auto",
        help="motion planner: auto (pug_agent.planning's when present) or goals (the skills that "
        "target each goal, no search)",
    )
    p.add_argument("--duration", type=float, default=0.0, metavar="S", help="stop after S seconds (0: never)")
    p.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    add_window_args(p)
    add_zenoh_args(p)


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "agent",
        help="run the agent daemon: percepts in, controls out, over Zenoh",
        description="Run PUG's cascade on a robot's topics (pug/<robot>/...) until SIGINT or SIGTERM.",
    )
    add_agent_args(p)
    p.set_defaults(func=cmd_agent)


def cmd_agent(args: argparse.Namespace) -> int:
    from pug_agent.errors import PugError
    from pug_agent.knowledge import load
    from pug_agent.runtime.defaults import knowledge_dir
    from pug_agent.transport.order import window_from_args
    from pug_agent.transport.session import config_from_args

    logging.basicConfig(
        level=getattr(logging, args.log_level),
        format="%(asctime)s agent %(levelname)s %(message)s",
        stream=sys.stderr,
    )
    kb = load(args.kb or [knowledge_dir("robot2d")])
    try:
        conf = config_from_args(args)
        rates = Rates(args.state_rate, args.monitor_rate, args.motion_rate, args.task_rate, args.trace_rate)
        rates.check()
        window = window_from_args(args)
    except ValueError as exc:
        raise PugError(str(exc)) from None
    stop = threading.Event()

    def on_signal(signum: int, frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    # a CPU-bound planner thread hands the GIL back sooner (default 5 ms): the control loop waits less
    sys.setswitchinterval(0.001)
    with zenoh.open(conf) as session:
        try:
            node = AgentNode(
                kb,
                args.robot,
                session,
                rates=rates,
                threshold=args.threshold,
                stale_after=args.stale_after,
                state_on_percepts=args.state_on_percepts,
                planner_kind=args.planner,
                window=window,
            )
        except ValueError as exc:
            raise PugError(str(exc)) from None
        node.start()
        log.info("agent %s running (%s)", args.robot, node.planner_name)
        end = time.monotonic() + args.duration if args.duration > 0 else math.inf
        while not stop.wait(min(0.5, max(0.0, end - time.monotonic()))) and time.monotonic() < end:
            pass
        node.stop()
        summary = node.loop_summaries()["state"]
        log.info(
            "agent %s stopped: state %s Hz, %d overruns, jitter p99 %s ms",
            args.robot,
            summary["rate_hz"],
            summary["overruns"],
            summary["jitter_p99_ms"],
        )
    return 0
