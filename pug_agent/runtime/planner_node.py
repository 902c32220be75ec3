"""``pug planner``: motion and task planning as a service over Zenoh, for any number of robots.

    pug planner [KB ...] [--service NAME] [--threshold X] [zenoh flags]

A planner holds one knowledge base (its SHA-256 is its identity) and answers two queryables:

==============================  ==========================================================
key expression                  what
==============================  ==========================================================
``pug/<service>/plan/motion``   a :class:`~pug_agent.transport.codec.PlanRequestMsg` in,
                                a :class:`~pug_agent.transport.codec.PlanReplyMsg` with the
                                motion plan's intentions out
``pug/<service>/plan/task``     the same, with the task plan's segments
``pug/<service>/status/planner``  its ``status`` (loops, counters, health, values)
``pug/<service>/alive/planner``   its liveliness token
==============================  ==========================================================

A request names the robot, the knowledge's digest and threshold it was made with, the percepts, the
ledger, the goals (the segment under way) and the wall-clock budget.  Requests are decoded through
the bounded codec like every message (a reject is counted per key and reason, and answered with code
``request``); a request whose knowledge or threshold is not the planner's is refused with code
``knowledge`` and the reason; a search that raises is answered with code ``failed``.  Nothing a
request holds is kept: a planner serves any robot, one request at a time per kind.

Each kind has its own queue (:data:`QUEUE` requests; beyond that the answer is ``busy``) and its own
supervised worker thread with its own compiled knowledge, so a long task search never delays a motion
plan, and neither runs on Zenoh's threads.  A search that has not returned for :data:`STALL_AFTER`
seconds is a stalled loop: the planner withdraws its token and exits 3, and whoever started it
starts it again (the agent does, for the planner it starts).  Exit 0 on a stop signal.
"""

from __future__ import annotations

import argparse
import logging
import math
import queue
import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

from pug_agent.cycle import DEFAULT_THRESHOLD, Interpreter
from pug_agent.errors import PugError
from pug_agent.runtime import plan_wire
from pug_agent.runtime.board import Segment
from pug_agent.runtime.reload import Knowledge, PathLike, load_knowledge
from pug_agent.transport.codec import PlanReplyMsg, PlanRequestMsg

log = logging.getLogger("pug.planner")

PROCESS = "planner"
SERVICE = "planner"  # the default service name: pug/planner/plan/motion
QUEUE = 64  # requests waiting per kind; beyond that: busy
STALL_AFTER = 60.0  # seconds a search may run before the planner counts as hung (exit 3)
TASK_SECONDS = 3.0  # the task planner's budget when a request gives none


class PlannerNode:
    """The planner's queryables, workers, status and token on one Zenoh session."""

    def __init__(
        self,
        knowledge: Knowledge,
        service: str,
        session: Any,
        *,
        threshold: float = DEFAULT_THRESHOLD,
        exit_after: float | None = None,
        sampling: Any = None,
    ) -> None:
        from pug_agent.runtime.loops import LoopStats
        from pug_agent.runtime.supervise import Presence, Supervisor
        from pug_agent.transport.counters import Counters
        from pug_agent.transport.topics import Topics

        if not math.isfinite(threshold):
            raise ValueError(f"--threshold must be a finite number, got {threshold}")
        self.knowledge = knowledge
        self.threshold = threshold
        self.sampling = sampling  # for knowledge that draws (None: the planners' default)
        self.session = session
        self.topics = Topics(service)
        self.service = self.topics.robot
        self.counters = Counters()
        self.stop_event = threading.Event()
        self.started = time.monotonic()
        self.supervisor = Supervisor(PROCESS, on_fatal=self._fatal, logger=log, exit_after=exit_after)
        self.queues: dict[str, queue.Queue[tuple[Any, bytes, float]]] = {
            k: queue.Queue(QUEUE) for k in plan_wire.KINDS
        }
        self.guards = {k: self.supervisor.guard(k, stall_after=STALL_AFTER) for k in plan_wire.KINDS}
        self.stats = {k: LoopStats(k, 0.0) for k in plan_wire.KINDS}
        self.counts = {name: 0 for name in ("answered", "refused", "failed", "busy", "bad")}
        self.ms_last = {k: 0.0 for k in plan_wire.KINDS}
        self.ms_max = {k: 0.0 for k in plan_wire.KINDS}
        self.robots: set[str] = set()
        self._seq = 0
        self._lock = threading.Lock()
        self.publisher = f"planner-{session.info.zid()}"[:64]
        self.presence = Presence(None)
        self._declared: list[Any] = []
        self.threads: list[threading.Thread] = []

    # ------------------------------------------------------------------ life cycle

    def start(self) -> None:
        s, sup = self.session, self.supervisor
        for kind in plan_wire.KINDS:
            self._declared.append(
                s.declare_queryable(self.key(kind), sup.handler(f"on-{kind}", self._on_query(kind)))
            )
        self._declared.append(
            s.declare_queryable(self.topics.status(PROCESS), sup.handler("on-status", self._on_status))
        )
        from pug_agent.runtime.supervise import Presence

        self.presence = Presence(s.liveliness().declare_token(self.topics.alive(PROCESS)))
        self.threads = [sup.thread(k, self._worker_of(k), self.stop_event) for k in plan_wire.KINDS]
        for t in self.threads:
            t.start()
        sup.start_watchdog(self.stop_event)
        log.info(
            "planner %s: knowledge %s, threshold %g, serving %s",
            self.service,
            self.knowledge.short,
            self.threshold,
            " ".join(self.key(k) for k in plan_wire.KINDS),
        )

    def stop(self, timeout: float = 5.0) -> None:
        self.stop_event.set()
        self.presence.withdraw()
        deadline = time.monotonic() + timeout
        for t in self.threads:
            t.join(max(0.0, deadline - time.monotonic()))
        for d in reversed(self._declared):
            try:
                d.undeclare()
            except Exception as exc:  # the session may be closing already
                log.debug("undeclare: %s", exc)

    def _fatal(self, reason: str) -> None:
        self.stop_event.set()
        self.presence.withdraw()  # whoever started it sees it go, and starts it again

    def key(self, kind: str) -> str:
        return f"{self.topics.prefix}/plan/{kind}"

    # ------------------------------------------------------------------ requests

    def _on_query(self, kind: str) -> Any:
        def on_query(query: Any) -> None:  # Zenoh's thread: queue it, the worker answers
            payload = query.payload.to_bytes() if query.payload is not None else b""
            try:
                self.queues[kind].put_nowait((query, payload, time.monotonic()))
            except queue.Full:
                with self._lock:
                    self.counts["busy"] += 1
                self._reply(query, kind, "unknown", 0.0, code="busy", error=f"{QUEUE} {kind} requests queued")

        return on_query

    def _worker_of(self, kind: str) -> Callable[[], None]:
        return lambda: self._worker(kind)

    def _worker(self, kind: str) -> None:
        q, guard = self.queues[kind], self.guards[kind]
        interp = Interpreter(self.knowledge.kb, self.threshold)  # this worker's own
        while not self.stop_event.is_set():
            try:
                query, payload, received = q.get(timeout=0.1)
            except queue.Empty:
                continue
            start = time.monotonic()
            try:
                guard.call(self._serve, kind, interp, query, payload, received)
            finally:
                self.stats[kind].record(start, time.monotonic())

    def _serve(self, kind: str, interp: Interpreter, query: Any, payload: bytes, received: float) -> None:
        from pug_agent.transport.codec import Reject

        topic = self.key(kind)
        got = self.counters.admit("plan-request", topic, payload)
        if isinstance(got, Reject):
            with self._lock:
                self.counts["bad"] += 1
            self._reply(query, kind, "unknown", received, code="request", error=f"{got.code}: {got.reason}")
            return
        if not isinstance(got, PlanRequestMsg):  # admit("plan-request") gives nothing else
            raise TypeError(f"not a plan request: {type(got).__name__}")
        msg = got
        with self._lock:
            if len(self.robots) < 1024:
                self.robots.add(msg.robot)
        why = self.refusal(msg)
        if why:
            with self._lock:
                self.counts["refused"] += 1
            log.warning("refused %s for %s: %s", kind, msg.robot, why)
            self._reply(query, kind, msg.robot, received, code="knowledge", error=why)
            return
        try:
            reply = self.plan(kind, interp, msg)
        except Exception as exc:  # a search that raised: the asker falls back, the worker goes on
            with self._lock:
                self.counts["failed"] += 1
            log.warning("%s planning for %s failed: %s: %s", kind, msg.robot, type(exc).__name__, exc)
            self._reply(query, kind, msg.robot, received, code="failed", error=f"{type(exc).__name__}: {exc}")
            return
        with self._lock:  # counted before the reply goes: an asker that has it reads the count with it
            self.counts["answered"] += 1
        self._reply(query, kind, msg.robot, received, **reply)

    def refusal(self, msg: PlanRequestMsg) -> str:
        """Why this planner must not plan for ``msg`` ("" when it may)."""
        k = self.knowledge
        if msg.knowledge != k.digest:
            return (
                f"other knowledge: this planner ({self.service}) runs {k.short} ({len(k.files)} files), "
                f"the request was made with {msg.knowledge[:12]}; start the planner on the same files"
            )
        if msg.threshold != self.threshold:
            return (
                f"other threshold: this planner reads the knowledge at {self.threshold:g}, the request "
                f"at {msg.threshold:g}"
            )
        return ""

    def plan(self, kind: str, interp: Interpreter, msg: PlanRequestMsg) -> dict[str, Any]:
        """The search: the reply's ``intentions`` or ``segments``."""
        percepts = [e.entity() for e in msg.items]
        ledger, goals, memory = plan_wire.ledger_of(msg), plan_wire.goals_of(msg), plan_wire.memory_of(msg)
        seconds = msg.seconds if msg.seconds > 0 else math.inf
        if kind == "motion":
            from pug_agent.planning.motion import MotionParams, Sampling, plan_motion

            params = MotionParams(seconds=seconds, sampling=self.sampling or Sampling())
            found = plan_motion(interp, percepts, ledger, params, goals=goals, memory=memory)
            intentions = list(found.intentions)
            interp.execution.check(intentions)
            return {"intentions": plan_wire.intention_items(intentions)}
        from pug_agent.planning.motion import MotionParams, Sampling
        from pug_agent.planning.task import TaskParams, plan_task
        from pug_agent.runtime.levels.task import goal_agenda

        motion = MotionParams(sampling=self.sampling or Sampling())
        task_params = TaskParams(n_plans=1, seconds=seconds, motion=motion)
        result = plan_task(interp, percepts, ledger, task_params, memory=memory)
        if result.plans:
            segments = [
                Segment(s.goal, tuple(s.intentions), s.utility, s.steps) for s in result.plans[0].segments
            ]
        else:
            segments = goal_agenda(percepts, interp, ledger)
        return {"segments": plan_wire.segment_items(segments)}

    def _reply(self, query: Any, kind: str, robot: str, received: float, **fields: Any) -> None:
        from pug_agent.transport.codec import encode

        ms = max(0.0, (time.monotonic() - received) * 1000.0) if received else 0.0
        if "error" not in fields:
            with self._lock:
                self.ms_last[kind] = ms
                self.ms_max[kind] = max(self.ms_max[kind], ms)
        with self._lock:
            self._seq += 1
            seq = self._seq
        msg = PlanReplyMsg(
            seq, time.time(), robot, self.knowledge.digest, ms, publisher=self.publisher, **fields
        )
        try:
            query.reply(self.key(kind), encode(msg))
        except Exception as exc:  # the asker may have given up: its timeout says so on its side
            log.warning("reply to %s for %s failed: %s", kind, robot, exc)
        finally:
            try:
                query.drop()  # the asker's get ends now, not when this object is collected
            except Exception as exc:
                log.debug("drop: %s", exc)

    # ------------------------------------------------------------------ status

    def status(self) -> Any:
        from pug_agent.transport.codec import StatusMsg

        loops: dict[str, dict[str, float | int]] = {}
        for kind, stats in self.stats.items():
            s = stats.summary()
            loops[kind] = {
                k: v for k, v in s.items() if isinstance(v, (int, float)) and not isinstance(v, bool)
            }
            loops[kind]["queued"] = self.queues[kind].qsize()
            loops[kind]["ms_last"] = self.ms_last[kind]
            loops[kind]["ms_max"] = self.ms_max[kind]
        with self._lock:
            counts = dict(self.counts)
            robots = len(self.robots)
            self._seq += 1
            seq = self._seq
        values: dict[str, float | str] = {
            "service": self.service,
            "knowledge_sha256": self.knowledge.digest,
            "knowledge_files": float(len(self.knowledge.files)),
            "threshold": self.threshold,
            "robots": float(robots),
            **{f"requests_{k}": float(v) for k, v in counts.items()},
        }
        return StatusMsg(
            seq,
            time.time(),
            PROCESS,
            time.monotonic() - self.started,
            loops,
            self.counters.snapshot(),
            values,
            self.supervisor.health(),
            publisher=self.publisher,
        )

    def _on_status(self, query: Any) -> None:
        from pug_agent.transport.codec import encode

        try:
            query.reply(self.topics.status(PROCESS), encode(self.status()))
        except Exception as exc:  # a failed reply must not take the daemon down
            log.warning("status reply failed: %s", exc)


# --------------------------------------------------------------------------- command line


def planner_argv(
    kb: Sequence[PathLike],
    service: str,
    threshold: float,
    log_level: str = "INFO",
    sampling: Any = None,
) -> list[str]:
    """The arguments of ``pug planner`` for these knowledge files, service, threshold, log level and
    sampling (what the agent starts)."""
    flags = ["--service", service, "--threshold", repr(threshold), "--log-level", log_level]
    if sampling is not None:
        from pug_agent.planning.cli import sampling_argv

        flags += sampling_argv(sampling)
    return ["planner", *map(str, kb), *flags]


def register(sub: argparse._SubParsersAction) -> None:
    from pug_agent.transport.session import add_zenoh_args

    p = sub.add_parser(
        "planner",
        help="serve motion and task planning over Zenoh, for any number of robots",
        description="Answer plan requests on pug/<service>/plan/motion and pug/<service>/plan/task with "
        "the given knowledge (docs/runtime.md, docs/topics.md); a request made with other knowledge is "
        "refused with the reason.  Until SIGINT or SIGTERM (exit 0); exit 3 when a search hangs.",
    )
    p.add_argument("kb", nargs="*", metavar="KB", help="knowledge files or folders (default: robot2d)")
    p.add_argument(
        "--service", default=SERVICE, metavar="NAME",
        help=f"the service's name, the key chunk of pug/NAME/plan/... ({SERVICE}); agents reach it "
        "with --planner-at NAME",
    )  # fmt: skip
    p.add_argument(
        "--threshold", type=float, default=DEFAULT_THRESHOLD, metavar="X",
        help=f"veracity at which a belief is held ({DEFAULT_THRESHOLD:g}; the agents' --threshold)",
    )  # fmt: skip
    from pug_agent.planning.cli import add_sampling_args

    add_sampling_args(p)
    add_zenoh_args(p)
    p.set_defaults(func=cmd_planner, default_log_level="INFO")


def cmd_planner(args: argparse.Namespace) -> int:
    from pug_agent.planning import cli as planning_cli
    from pug_agent.runtime.defaults import knowledge_dir
    from pug_agent.runtime.supervise import EXIT_FAILED, EXIT_GRACE, Signals
    from pug_agent.transport.session import config_from_args, open_session
    from pug_agent.transport.topics import check_chunk

    signals = Signals()
    signals.install()
    try:
        logging.basicConfig(
            level=getattr(logging, args.log_level),
            format="%(asctime)s planner %(levelname)s %(message)s",
            stream=sys.stderr,
        )
        paths: list[PathLike] = list(args.kb) or [knowledge_dir("robot2d")]
        knowledge = load_knowledge(paths, 1)
        try:
            service = check_chunk(args.service, "--service")
            conf = config_from_args(args)
        except ValueError as exc:
            raise PugError(str(exc)) from None
        with open_session(conf) as session:
            try:
                node = PlannerNode(
                    knowledge,
                    service,
                    session,
                    threshold=args.threshold,
                    exit_after=EXIT_GRACE,
                    sampling=planning_cli.sampling_of(args),
                )
            except ValueError as exc:
                raise PugError(str(exc)) from None
            node.start()
            try:
                while not signals.stop.is_set() and node.supervisor.failure is None:
                    signals.wake.wait(0.2)
                    signals.wake.clear()
            finally:
                node.stop()
        node.supervisor.exited()
        return EXIT_FAILED if node.supervisor.failure is not None else 0
    finally:
        signals.restore()
