"""``pug run``: the simulator, the agent and the logger as three child processes on loopback.

The processes form a full mesh of Zenoh peers on ``tcp/127.0.0.1``, multicast
scouting off (:class:`pug_agent.runtime.children.Children`): each listens on its
own free port and connects to those started before it (``pug run`` itself
first, then the logger, the agent, the simulator), waiting for each one's
liveliness token before starting the next, so the logger hears everything and
the agent is ready when the world starts moving.  ``pug run`` watches the events
and the ground truth, prints progress once a second, and ends with a summary:
reached or not, collisions, simulated time, and where the log is.

Children run in their own sessions (a Ctrl-C reaches ``pug run`` only, which
stops them in order: simulator, agent, then logger), and get SIGTERM if
``pug run`` dies.  Only the PIDs started here are ever signalled.

It lives with the simulator because it reads the world file (the targets, the
robot's id): ``pug_agent`` never imports ``pug_sim``; this command joins
``pug`` through the ``pug.commands`` entry points, as ``pug sim`` does.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from pug_agent.runtime.children import ChildError, Children
from pug_agent.runtime.signal_relay import SignalRelay

log = logging.getLogger("pug.run")

SETTLE = 0.5  # seconds the robot stays at rest after every arrival before the run ends ...
SETTLE_MAX = 5.0  # ... or seconds after the last arrival, at rest or not (simulated time in lockstep)
STOP_ORDER = ("sim", "agent", "logger")  # the world first, then the controller, the recorder last


@dataclass
class Watch:
    """What ``pug run`` learns from the topics."""

    targets: set[str]
    robot: str
    arrived: set[str] = field(default_factory=set)
    collisions: list[str] = field(default_factory=list)
    sim_time: float = 0.0
    pose: tuple[float, float, float] | None = None
    still: bool = True  # the robot's controls are zero (the agent has stopped it)
    gaps: dict[str, float] = field(default_factory=dict)
    events: list[tuple[str, str, str]] = field(default_factory=list)  # (source, kind, text)
    plans: int = 0
    rejected: int = 0
    changed: threading.Condition = field(default_factory=threading.Condition)
    pending_lines: list[str] = field(default_factory=list)

    def done(self) -> bool:
        return bool(self.targets) and self.targets <= self.arrived


def _count(value: object) -> int | None:
    """A count from a status's values (numbers travel as floats there) as the integer it is."""
    if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
        return int(value)
    return None


def default_out_dir() -> Path:
    return Path("pug-runs") / time.strftime("run-%Y%m%d-%H%M%S")


class Runner:
    def __init__(self, args: argparse.Namespace, out: TextIO) -> None:
        self.args = args
        self.out = out
        self.stop = threading.Event()
        self.children: Children | None = None
        self.failed: ChildError | None = None
        self.interrupted: signal.Signals | None = None  # the signal that stopped the run, if one did

    def say(self, text: str) -> None:
        if not self.args.json and not self.args.quiet:
            print(text, file=self.out, flush=True)

    # ------------------------------------------------------------------ checks

    def prepare(self) -> tuple[Path, list[str], Any]:
        from pug_agent.errors import PugError
        from pug_agent.knowledge import load
        from pug_agent.runtime.defaults import figure1_world, knowledge_dir
        from pug_sim.world import load_world

        world_path = Path(self.args.world) if self.args.world else figure1_world()
        kb_paths = [str(p) for p in (self.args.knowledge or [knowledge_dir("robot2d")])]
        load(kb_paths)  # fail here, with the knowledge's own error text, not inside a child
        try:
            world = load_world(world_path)
        except OSError as exc:
            raise PugError(f"--world {world_path}: {exc.strerror or exc}") from None
        if not (math.isfinite(self.args.timeout) and self.args.timeout > 0):
            raise PugError(f"--timeout must be a positive number of seconds, got {self.args.timeout}")
        return world_path, kb_paths, world

    # ------------------------------------------------------------------ topics

    def _subscribe(self, session: Any, watch: Watch) -> list[Any]:
        import zenoh

        from pug_agent.transport.codec import EventMsg, WorldMsg
        from pug_agent.transport.counters import Counters
        from pug_agent.transport.topics import Topics

        topics = Topics(watch.robot)
        counters = Counters()

        def on_event(sample: zenoh.Sample) -> None:
            msg = counters.decode("events", str(sample.key_expr), sample.payload.to_bytes())
            if not isinstance(msg, EventMsg):
                return
            with watch.changed:
                watch.events.append((msg.source, msg.kind, msg.text))
                obj = msg.data.get("object")
                if msg.kind == "arrival" and isinstance(obj, str):
                    watch.arrived.add(obj)
                    watch.pending_lines.append(f"  {msg.source}: {msg.text}")
                elif msg.kind == "collision" and isinstance(obj, str):
                    watch.collisions.append(obj)
                    watch.pending_lines.append(f"  {msg.source}: {msg.text}")
                elif msg.kind == "new-plan":
                    watch.plans += 1
                    watch.pending_lines.append(f"  {msg.source}: {msg.text}")
                elif msg.kind in ("achieved", "segment", "task-plan", "pushed", "teleported"):
                    watch.pending_lines.append(f"  {msg.source}: {msg.text}")
                elif msg.kind in (
                    "control-timeout",
                    "stale-percepts",
                    "planner-error",
                    "plan-failing",
                    "diverging",
                ):
                    watch.pending_lines.append(f"  {msg.source}: {msg.kind}: {msg.text}")
                watch.changed.notify_all()

        def on_world(sample: zenoh.Sample) -> None:
            msg = counters.decode("world", str(sample.key_expr), sample.payload.to_bytes())
            if not isinstance(msg, WorldMsg):
                return

            def nums(e: Any, names: tuple[str, ...]) -> tuple[float, ...] | None:
                vals = [e.attributes.get(n) for n in names]
                return tuple(vals) if all(isinstance(v, float) for v in vals) else None

            robot: tuple[float, ...] | None = None
            rates: tuple[float, ...] | None = None
            objects: dict[str, tuple[float, ...] | None] = {}
            for e in msg.items:
                if e.type == "robot":
                    robot = nums(e, ("x", "y", "heading", "radius"))
                    rates = nums(e, ("move-rate", "turn-rate"))
                else:
                    objects[str(e.id)] = nums(e, ("x", "y", "radius"))
            with watch.changed:
                watch.sim_time = msg.time
                watch.still = rates is None or all(v == 0.0 for v in rates)
                if robot is not None:
                    rx, ry, rh, rr = robot
                    watch.pose = (rx, ry, rh)
                    for oid in watch.targets:
                        o = objects.get(oid)
                        if o is not None:
                            watch.gaps[oid] = math.hypot(o[0] - rx, o[1] - ry) - o[2] - rr

        return [
            session.declare_subscriber(topics.events, on_event),
            session.declare_subscriber(topics.world, on_world),
        ]

    def _query_status(self, session: Any, robot: str, process: str) -> dict[str, Any] | None:
        from pug_agent.transport.codec import StatusMsg, decode, to_wire
        from pug_agent.transport.topics import Topics

        try:
            for reply in session.get(Topics(robot).status(process), timeout=2.0):
                if reply.ok is not None:
                    msg = decode("status", reply.ok.payload.to_bytes())
                    if isinstance(msg, StatusMsg):
                        return to_wire(msg)
        except Exception as exc:  # a child that is gone answers nothing
            log.debug("status of %s: %s", process, exc)
        return None

    # ------------------------------------------------------------------ the run

    def run(self) -> int:
        import zenoh

        from pug_agent.logs.paths import next_free
        from pug_agent.transport.security import init_profile
        from pug_agent.transport.session import endpoint, free_tcp_port, loopback_config
        from pug_agent.transport.topics import Topics

        world_path, kb_paths, world = self.prepare()
        robot = self.args.robot or world.robot.id
        targets = {o.id for o in world.destinations}
        out_dir = Path(self.args.out) if self.args.out else default_out_dir()
        out_dir.mkdir(parents=True, exist_ok=True)
        log_path = next_free(out_dir / "run.mcap")  # never the log of an earlier run in this folder
        # --secure: a new authority and role certificates for this run only, mutual TLS on loopback
        profile = init_profile(out_dir / "secure", force=True) if self.args.secure else None
        roles = {"run": "tools", "logger": "log", "agent": "agent", "sim": "sim"}
        configs = {k: profile.config(r) if profile else None for k, r in roles.items()}
        scheme = "tls" if profile else "tcp"
        own_ep = endpoint(free_tcp_port(), scheme)
        py = [sys.executable, "-m", "pug_agent.cli"]
        logger_argv = [*py, "log", "record", "--robot", robot, "--out", str(log_path)]
        lockstep = ["--lockstep"] if self.args.lockstep else []
        agent_argv = [*py, "agent", "--robot", robot, *kb_paths, *lockstep, *self.args.agent_arg]
        sim_argv = [*py, "sim", "--world", str(world_path), "--robot", robot, *lockstep, *self.args.sim_arg]
        plan = [  # (child, its liveliness token's process name, argv), each meshed with those before
            ("logger", "log", logger_argv),
            ("agent", "agent", agent_argv),
            ("sim", "sim", sim_argv),
        ]
        if self.args.no_log:
            plan = plan[1:]
        watch = Watch(targets, robot)
        started = time.monotonic()
        own = configs["run"]
        with zenoh.open(loopback_config([own_ep], [], str(own) if own else None)) as session:
            children = self.children = Children(session, own_ep, out_dir, scheme=scheme)
            subs = self._subscribe(session, watch)
            statuses: dict[str, dict[str, Any] | None] = {}
            ok = False
            view = self._view(session, robot) if self.args.view else None
            try:
                try:
                    names = " ".join(sorted(targets)) or "none"
                    self.say(f"pug run: world {world_path}, robot {robot}, targets {names}")
                    if profile is not None:
                        self.say(f"  secured: mutual TLS, access control per role ({profile.folder})")
                    for name, token, argv in plan:
                        if self.stop.is_set():  # interrupted while the view waited for Foxglove
                            break
                        child = children.spawn(name, argv, config=configs[name])
                        self.say(f"  started {name} (pid {child.pid})")
                        log.info("started %s (pid %s)", name, child.pid)
                        if not children.started(child, Topics(robot).alive(token), cancel=self.stop):
                            if self.stop.is_set():
                                break
                            raise ChildError(child, "did not start (no liveliness token)")
                    ok = not self.stop.is_set() and self._progress(watch, started)
                except ChildError as exc:  # summarised like any other ending, then reported
                    self.failed = exc
                statuses = {n: self._query_status(session, robot, n) for n in ("agent", "sim", "log")}
            finally:
                codes = children.close(STOP_ORDER)
                if view is not None:
                    view.stop()
                for s in subs:
                    with contextlib.suppress(Exception):
                        s.undeclare()
        result = self._summary(watch, started, log_path, statuses, codes, ok)
        if self.interrupted is not None:
            result["interrupted"] = self.interrupted.name
        if self.failed is not None:
            result["error"] = str(self.failed)
        self._print_summary(result)
        if self.failed is not None:
            raise self.failed
        return 0 if result["reached"] and not result["collisions"] else 1

    def _view(self, session: Any, robot: str) -> Any:
        """``--view``: serve the live view from this session, and wait for a Foxglove client to subscribe
        (or a signal) before anything starts, so the run is seen from its start."""
        from pug_agent.view.node import ViewNode

        view = ViewNode(session, robot, self.args.view_host, self.args.view_port)
        view.start()
        print(f"pug run: the view is on {view.address}; waiting for Foxglove to connect", file=sys.stderr)
        while not view.listener.subscribed.wait(0.2) and not self.stop.is_set():
            pass
        return view

    def _progress(self, watch: Watch, started: float) -> bool:
        """Wait for every arrival and the robot at rest after it (``SETTLE``; at most ``SETTLE_MAX``),
        the timeout, a signal or a child's death; print progress meanwhile."""
        deadline = started + self.args.timeout
        next_line = time.monotonic()
        arrived_at: float | None = None  # wall-clock; simulated time in lockstep
        rest_since: float | None = None
        while not self.stop.is_set():
            now = time.monotonic()
            gone = self.children.exited() if self.children is not None else None
            if gone is not None:
                raise ChildError(gone, f"exited with code {gone.returncode}")
            with watch.changed:
                lines, watch.pending_lines = watch.pending_lines, []
                done, still = watch.done(), watch.still
                clock = watch.sim_time if self.args.lockstep else now  # lockstep: the run's own time
            for line in lines:
                self.say(line)
            if done and arrived_at is None:
                arrived_at = clock
            rest_since = (clock if rest_since is None else rest_since) if still else None
            if arrived_at is not None and (
                (rest_since is not None and clock - max(rest_since, arrived_at) >= SETTLE)
                or clock - arrived_at >= SETTLE_MAX
            ):
                return True
            if now >= deadline:
                self.say(f"  timeout after {self.args.timeout:.0f} s")
                return False
            if now >= next_line:
                next_line += 1.0
                self.say(self._progress_line(watch))
            with watch.changed:
                watch.changed.wait(0.1)
        return False

    def _progress_line(self, watch: Watch) -> str:
        with watch.changed:
            pose, gaps, t = watch.pose, dict(watch.gaps), watch.sim_time
        where = (
            "robot not seen yet"
            if pose is None
            else f"x {pose[0]:6.2f}  y {pose[1]:6.2f}  heading {pose[2]:7.1f}"
        )
        gap = "  ".join(f"gap to {k} {v:5.2f}" for k, v in sorted(gaps.items()))
        return f"  t {t:6.2f} s  {where}  {gap}"

    def _summary(
        self,
        watch: Watch,
        started: float,
        log_path: Path,
        statuses: dict[str, dict[str, Any] | None],
        codes: dict[str, int | None],
        ok: bool,
    ) -> dict[str, Any]:
        agent = statuses.get("agent") or {}
        sim = statuses.get("sim") or {}
        loops = agent.get("loops") or {}
        state_loop = loops.get("state", {})
        clock = loops.get("control")  # none in lockstep: every sample is answered, on simulated time
        rejected = {}
        for name, st in statuses.items():
            for topic, c in ((st or {}).get("counters") or {}).items():
                if c.get("rejected"):
                    rejected[f"{name}:{topic}"] = c["rejected"]
        return {
            "reached": watch.done(),
            "targets": sorted(watch.targets),
            "arrived": sorted(watch.arrived),
            "collisions": watch.collisions,
            "sim_time": round(watch.sim_time, 3),
            "wall_time": round(time.monotonic() - started, 3),
            "log": str(log_path) if log_path.exists() else None,
            "log_bytes": log_path.stat().st_size if log_path.exists() else 0,
            "plans": watch.plans,
            "control_loop": {
                k: state_loop.get(k)
                for k in ("rate_hz", "overruns", "jitter_median_ms", "jitter_p99_ms", "step_p99_ms")
            },
            "control_clock": None
            if clock is None
            else {k: clock.get(k) for k in ("rate_hz", "jitter_median_ms", "jitter_p99_ms")},
            "rejected": rejected,
            "sim_collisions": _count(sim.get("values", {}).get("collisions")),
            "sim_clamped": _count(sim.get("values", {}).get("clamped_controls")),
            "exit_codes": codes,
            "finished": ok,
            "lockstep": bool(self.args.lockstep),
        }

    def _line(self, text: str) -> None:
        print(text, file=self.out, flush=True)

    def _print_summary(self, r: dict[str, Any]) -> None:
        if self.args.json:
            json.dump(r, self.out, indent=2, allow_nan=False)
            self.out.write("\n")
            return
        verdict = "reached" if r["reached"] else "NOT reached"
        if r.get("interrupted"):
            verdict = f"interrupted by {r['interrupted']}, {verdict}"
        cl = r["control_loop"]
        arrived = ", ".join(r["arrived"]) or "nothing"
        of = ", ".join(r["targets"]) or "no targets"
        hit = f" ({', '.join(r['collisions'])})" if r["collisions"] else ""
        self._line(
            f"{verdict}: {arrived} of {of}; collisions {len(r['collisions'])}{hit}; "
            f"simulated {r['sim_time']:.2f} s in {r['wall_time']:.2f} s; {r['plans']} plans"
        )
        if r["lockstep"]:
            self._line("in lockstep: simulated time advanced with the agent's answers, planning took none")
        else:
            self._line(
                f"state loop: {cl['rate_hz']} Hz, {cl['overruns']} overruns, jitter median "
                f"{cl['jitter_median_ms']} ms, p99 {cl['jitter_p99_ms']} ms (its period follows the percepts)"
            )
            cc = r["control_clock"]
            if cc is not None:
                self._line(
                    f"control clock: {cc['rate_hz']} Hz, jitter median {cc['jitter_median_ms']} ms, "
                    f"p99 {cc['jitter_p99_ms']} ms (controls sent on deadlines of its own)"
                )
        if r["sim_clamped"]:
            self._line(f"clamped into the robot's limits by the simulator: {r['sim_clamped']} steps")
        if r["rejected"]:
            self._line("rejected messages: " + ", ".join(f"{k} {v}" for k, v in r["rejected"].items()))
        self._line(f"log: {r['log'] or '(none)'}")


# --------------------------------------------------------------------------- command line


def register(sub: argparse._SubParsersAction) -> None:
    from pug_agent.view.cli import add_view_args

    p = sub.add_parser(
        "run",
        help="run simulator, agent and logger as three processes on the Figure 1 world",
        description="Start pug sim, pug agent and pug log as child processes on loopback Zenoh, run "
        "until the robot reaches its target (or the timeout), and print a summary (-q: the summary "
        "only).  Exit 0 when the target is reached without collision, 1 when not, 2 on bad input, 130 "
        "when interrupted by SIGINT (Ctrl-C), 143 by SIGTERM.",
    )
    p.add_argument("--world", metavar="FILE", help="a world file (default: the packaged Figure 1 world)")
    p.add_argument(
        "--knowledge",
        metavar="KB",
        action="append",
        help="a knowledge file or folder (repeatable; default: robot2d)",
    )
    p.add_argument("--robot", metavar="ID", help="the robot id (default: the world's robot)")
    p.add_argument("--timeout", type=float, default=60.0, metavar="S", help="give up after S seconds (60)")
    p.add_argument("--out", metavar="DIR", help="where the log and child outputs go (pug-runs/run-<time>)")
    p.add_argument(
        "--json", action="store_true", help="print one JSON object at the end (schemas/cli/run.json)"
    )
    p.add_argument("--no-log", action="store_true", help="do not start the logger")
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="simulator and agent share simulated time (both get --lockstep): the world advances a tick "
        "when the agent's control for it has come; a seeded run is the same run whatever the load",
    )
    p.add_argument(
        "--secure",
        action="store_true",
        help="the secured profile: a new authority and role certificates in OUT/secure, mutual TLS "
        "between the processes and access control per role (docs/security.md)",
    )
    p.add_argument(
        "--view", action="store_true", help="serve the live view for Foxglove (as pug view) and start once "
        "a Foxglove client is connected",
    )  # fmt: skip
    add_view_args(p, "view-")
    p.add_argument(
        "--agent-arg", action="append", default=[], metavar="ARG", help="pass ARG to pug agent (repeatable)"
    )
    p.add_argument(
        "--sim-arg", action="append", default=[], metavar="ARG", help="pass ARG to pug sim (repeatable)"
    )
    p.set_defaults(func=cmd_run)


def cmd_run(args: argparse.Namespace) -> int:
    runner = Runner(args, sys.stdout)

    def on_signal(sig: signal.Signals) -> None:
        runner.interrupted = runner.interrupted or sig
        runner.stop.set()

    relay = SignalRelay(dict.fromkeys((signal.SIGINT, signal.SIGTERM), on_signal))
    relay.install()
    try:
        code = runner.run()
        if runner.interrupted is not None:  # as a shell reports a command a signal stopped: 128 + its number
            print(f"pug run: interrupted by {runner.interrupted.name}", file=sys.stderr)
            return 128 + runner.interrupted.value
        return code
    except ChildError as exc:
        print(f"pug run: {exc}", file=sys.stderr)
        tail = exc.child.tail()
        if tail:
            print(f"--- last lines of {exc.child.output}:\n{tail}", file=sys.stderr)
        return 1
    finally:
        relay.restore()
        if runner.children is not None:
            runner.children.stop(STOP_ORDER)
