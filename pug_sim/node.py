"""The simulator process: the world on a fixed-rate loop, talking Zenoh.

``SimNode(session, state, options).run(stop)`` runs until ``stop`` is set (or ``max_time`` simulated
seconds).  Every ``1/rate`` seconds, on ``time.monotonic()`` deadlines (a late tick is counted as an
overrun and the missed deadlines are skipped, so the loop never drifts), it

1. applies the latest valid control from ``pug/<robot>/control`` for one step of ``1/rate`` simulated
   seconds, or zero controls when no valid control has arrived for ``control_timeout`` seconds (as
   diff_drive_controller's ``cmd_vel_timeout``), publishing a ``control-timeout`` event when that starts
   and a ``control-resumed`` event when valid controls come back;
2. clamps that control into the robot's limits (the world file's ``(limits ...)``), counting each
   control it clamps (the status's ``clamped_controls``) and publishing a ``control-clamped`` event when
   clamping starts (the control asked for and the one applied) and ``control-unclamped`` when the controls
   are within the limits again;
3. publishes the percepts (``pug/<robot>/percepts``), the ground truth (``pug/<robot>/world``, whose
   robot carries the control applied) and the collisions and arrivals of the step (``pug/<robot>/events``).

Control samples are decoded and validated when they arrive (a Zenoh callback); a malformed one, or one
for another robot, is counted, logged and dropped.  The process holds the liveliness token
``pug/<robot>/alive/sim`` and answers ``pug/<robot>/status/sim`` with a ``StatusMsg``.

The handlers and the step run under the guards of a
:class:`~pug_agent.runtime.supervise.Supervisor` (``status`` -> ``health``): an exception is logged
and counted and the simulator goes on.  A step that fails on every tick for 10 s, or that does not
return for 5 s, means it cannot go on: it withdraws its token, says so (a ``failed`` event) and
``run`` returns :data:`~pug_agent.runtime.supervise.EXIT_FAILED`.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass, field

import zenoh

from pug_agent.runtime.supervise import EXIT_FAILED, FATAL_AFTER, Presence, Supervisor
from pug_agent.transport.codec import (
    ControlMsg,
    EntityMsg,
    EventMsg,
    Message,
    PerceptsMsg,
    StatusMsg,
    WorldMsg,
    encode,
)
from pug_agent.transport.counters import Counters
from pug_agent.transport.order import Order, Window, new_publisher_id
from pug_agent.transport.topics import Topics
from pug_sim.env import Env
from pug_sim.world import AGENT_RATE, ZERO, Control, SimEvent, WorldState, initial_events

log = logging.getLogger("pug.sim")
PROCESS = "sim"
STALL_AFTER = 5.0  # seconds a step may take before the simulator counts as stalled


@dataclass(frozen=True)
class SimOptions:
    rate: float = 50.0  # Hz, the simulator's step and publication rate
    agent_rate: float = AGENT_RATE  # Hz: controls are per agent cycle
    control_timeout: float = 0.5  # seconds without a valid control before the robot is stopped
    noise: tuple[float, float] = (0.0, 0.0)  # sigma of distance (m) and angle (degrees)
    seed: int | None = None
    max_time: float | None = None  # simulated seconds, then the node stops
    window: Window = field(default_factory=Window)  # how far a control's stamp may be from this clock

    def __post_init__(self) -> None:
        for name in ("rate", "agent_rate", "control_timeout"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value}")


def world_entities(state: WorldState) -> tuple[EntityMsg, ...]:
    r = state.robot
    robot = EntityMsg(
        "robot",
        r.id,
        {
            "x": r.x,
            "y": r.y,
            "heading": r.heading,
            "radius": r.radius,
            "move-rate": r.move_rate,
            "turn-rate": r.turn_rate,
        },
    )
    objs = (
        EntityMsg("object", o.id, {"type": o.type, "x": o.x, "y": o.y, "radius": o.radius})
        for o in state.objects
    )
    return (robot, *objs)


class SimNode:
    def __init__(
        self,
        session: zenoh.Session,
        state: WorldState,
        options: SimOptions | None = None,
        *,
        fatal_after: float = FATAL_AFTER,
        exit_after: float | None = None,
    ) -> None:
        self.session = session
        self.options = options or SimOptions()
        self.topics = Topics(state.robot.id)
        self.env = Env(
            state, dt=1.0 / self.options.rate, agent_rate=self.options.agent_rate, noise=self.options.noise
        )
        self.counters = Counters()
        self.order = Order(self.options.window)
        self.publisher = new_publisher_id(PROCESS)  # this run's id in every message's envelope
        self._lock = threading.Lock()
        self._control: ControlMsg | None = None
        self._control_at = -math.inf  # monotonic time of the last valid control
        self._seq = {"percepts": 0, "world": 0, "events": 0, "status": 0}
        self._started = time.monotonic()
        self.ticks = 0
        self._loop_start = time.monotonic()
        self.overruns = 0
        self.max_late = 0.0
        self.timed_out = True  # no control yet: the robot stands still
        self.arrivals: list[str] = []
        self.collisions = 0
        self.clamping = False  # the last control applied was clamped into the robot's limits
        self.supervisor = Supervisor(
            PROCESS, fatal_after=fatal_after, on_fatal=self._fatal, logger=log, exit_after=exit_after
        )
        self.step_guard = self.supervisor.guard("step", stall_after=STALL_AFTER)
        self.presence = Presence(None)  # the liveliness token, once running

    # ------------------------------------------------------------------ inputs (Zenoh threads)

    def _on_control(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        topic = str(sample.key_expr)
        msg = self.counters.decode(
            "control", topic, sample.payload.to_bytes(), check=self._for_this_robot, order=self.order
        )
        if not isinstance(msg, ControlMsg):
            return  # counted and logged by the counters
        with self._lock:
            self._control = msg
            self._control_at = time.monotonic()

    def _for_this_robot(self, msg: Message) -> str | None:
        if isinstance(msg, ControlMsg) and msg.robot != self.topics.robot:
            return f"controls for robot {msg.robot}, this simulator's robot is {self.topics.robot}"
        return None

    def _on_query(self, query: zenoh.Query) -> None:
        query.reply(self.topics.status(PROCESS), encode(self.status()))

    def status(self) -> StatusMsg:
        with self._lock:
            seq = self._seq["status"]
            self._seq["status"] += 1
        elapsed = time.monotonic() - self._started
        return StatusMsg(
            seq,
            time.time(),
            PROCESS,
            elapsed,
            loops={
                "step": {
                    "rate_hz": self.options.rate,
                    "runs": self.ticks,
                    "overruns": self.overruns,
                    "max_late_ms": self.max_late * 1000.0,
                    "achieved_hz": self.ticks / max(1e-9, time.monotonic() - self._loop_start),
                }
            },
            counters=self.counters.snapshot(),
            values={
                "sim_time": self.env.state.time,
                "collisions": float(self.collisions),
                "clamped_controls": float(self.env.clamped),
                "arrived": self.arrivals[0] if self.arrivals else "none",
                "controls": "timed-out" if self.timed_out else "active",
            },
            publisher=self.publisher,
            health=self.supervisor.health(),
        )

    # ------------------------------------------------------------------ the loop

    def _next(self, kind: str) -> int:
        with self._lock:
            n = self._seq[kind]
            self._seq[kind] = n + 1
        return n

    def current_control(self, now: float) -> Control:
        """The control to apply now; handles the timeout and its events."""
        with self._lock:
            msg, at = self._control, self._control_at
        age = now - at
        if msg is None or age > self.options.control_timeout:
            if not self.timed_out:
                self.timed_out = True
                self._event(
                    "control-timeout",
                    f"no valid control for {age:.3f} s: controls zeroed",
                    {"age": age, "timeout": self.options.control_timeout},
                )
            return ZERO
        if self.timed_out:
            self.timed_out = False
            self._event("control-resumed", "valid controls arrive: applying them", {"seq": float(msg.seq)})
        return Control.of(msg.controls)

    def _event(self, kind: str, text: str, data: dict[str, float | str]) -> None:
        data = {"time": self.env.state.time, **data}
        msg = EventMsg(self._next("events"), time.time(), kind, PROCESS, text, data, publisher=self.publisher)
        self._events_pub.put(encode(msg))
        log.info("event %s: %s", kind, text)

    def _note_clamping(self, asked: Control, applied: Control, clamped: bool) -> None:
        """An event when the controls start to exceed the robot's limits, and when they stop (each one
        is counted by the env)."""
        if clamped and not self.clamping:
            self._event(
                "control-clamped",
                f"control beyond the robot's limits: move-rate {asked.move_rate:g} turn-rate "
                f"{asked.turn_rate:g} applied as {applied.move_rate:g} {applied.turn_rate:g}",
                {
                    "move-rate": asked.move_rate,
                    "turn-rate": asked.turn_rate,
                    "applied-move-rate": applied.move_rate,
                    "applied-turn-rate": applied.turn_rate,
                },
            )
        elif self.clamping and not clamped:
            self._event("control-unclamped", "controls within the robot's limits again", {})
        self.clamping = clamped

    def _sim_event(self, e: SimEvent) -> None:
        if e.kind == "collision":
            self.collisions += 1
            text = f"{self.topics.robot} collides with {e.object}"
        else:
            self.arrivals.append(e.object)
            text = f"{self.topics.robot} reaches {e.object}"
        self._event(e.kind, text, {"object": e.object, "distance": e.distance})

    def _publish(self, obs: list) -> None:
        stamp = time.time()
        pub = self.publisher
        self._percepts_pub.put(encode(PerceptsMsg.of(self._next("percepts"), stamp, obs, publisher=pub)))
        world = WorldMsg(
            self._next("world"), stamp, self.env.state.time, world_entities(self.env.state), publisher=pub
        )
        self._world_pub.put(encode(world))

    def tick(self) -> None:
        control = self.current_control(time.monotonic())
        obs, _, _, _, info = self.env.step(control)
        self._note_clamping(control, info["applied"], info["clamped"])
        self._publish(obs)
        for e in info["events"]:
            self._sim_event(e)
        self.ticks += 1

    def _fatal(self, reason: str) -> None:
        """The simulator cannot go on: leave first (the token), then say why."""
        self.presence.withdraw()
        try:
            self._event("failed", f"simulator cannot go on: {reason}"[:1024], {})
        except Exception as exc:  # the session may be gone: the token's withdrawal has said it
            log.warning("failure event not sent: %s", exc)

    @property
    def failure(self) -> str | None:
        return self.supervisor.failure

    def run(self, stop: threading.Event) -> int:
        """Run until ``stop`` (or ``max_time``); 0, or EXIT_FAILED when the simulator could not go on."""
        s, t, sup = self.session, self.topics, self.supervisor
        self._percepts_pub = s.declare_publisher(t.percepts)
        self._world_pub = s.declare_publisher(t.world)
        self._events_pub = s.declare_publisher(t.events, congestion_control=zenoh.CongestionControl.BLOCK)
        sub = s.declare_subscriber(t.control, sup.handler("on-control", self._on_control))
        queryable = s.declare_queryable(t.status(PROCESS), sup.handler("on-status", self._on_query))
        self.presence = Presence(s.liveliness().declare_token(t.alive(PROCESS)))
        halt = threading.Event()  # ends the watchdog with the loop
        sup.start_watchdog(halt)
        log.info("sim %s: %d objects, %.0f Hz, agent rate %.0f Hz", t.robot, len(self.env.state.objects),
                 self.options.rate, self.options.agent_rate)  # fmt: skip
        try:
            obs, _ = self.env.reset(seed=self.options.seed)
            self._publish(obs)
            for e in initial_events(self.env.state):
                self._sim_event(e)
            period = 1.0 / self.options.rate
            start = self._loop_start = time.monotonic()
            k = 0
            while not stop.is_set() and not sup.failed.is_set():
                max_time = self.options.max_time
                if max_time is not None and self.env.state.time >= max_time - 1e-9:
                    break
                k += 1
                deadline = start + k * period
                now = time.monotonic()
                if now > deadline:
                    late = now - deadline
                    self.overruns += 1
                    self.max_late = max(self.max_late, late)
                    k += int(late / period)  # skip the missed deadlines
                    deadline = start + k * period
                if deadline > now and stop.wait(deadline - now):
                    break
                self.step_guard.call(self.tick)
        finally:
            halt.set()
            self.step_guard.end("failed" if sup.failed.is_set() else "stopped")
            self.presence.withdraw()
            queryable.undeclare()
            sub.undeclare()
        return EXIT_FAILED if sup.failed.is_set() else 0
