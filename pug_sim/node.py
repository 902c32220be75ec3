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

With ``lockstep`` the simulator and the agent share simulated time: it waits for the agent's liveliness
token before its first tick, and advances a tick only once the control computed from its last percepts
has arrived (a control whose ``percept_seq`` is theirs), as fast as that exchange goes, with no
deadlines.  When none comes within ``lockstep_timeout`` seconds (10), it steps with zero controls and
says so (``control-timeout``, then ``control-resumed``); while the agent's token is gone it waits for
the agent to come back, and sends its percepts again (a new ``seq``, the same sample) when it does.
Percepts always carry the simulated time of the sample (``time``).

Control samples are decoded and validated when they arrive (a Zenoh callback); a malformed one, or one
for another robot, is counted, logged and dropped.  A fault on ``pug/<robot>/fault`` (a push or a
teleport, :mod:`pug_sim.faults`) is applied before the next step, with a ``pushed`` or ``teleported``
event; one that is not a fault is refused and counted.  The process holds the liveliness token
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
from pug_sim.faults import DONE, Fault, fault_of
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
    lockstep: bool = False  # advance a tick only when the agent's control for it has come
    lockstep_timeout: float = 10.0  # seconds to wait for it before stepping with zero controls

    def __post_init__(self) -> None:
        for name in ("rate", "agent_rate", "control_timeout", "lockstep_timeout"):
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
            **({} if r.cargo is None else {"cargo": r.cargo}),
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
        self._arrived = threading.Condition(self._lock)  # a valid control came (lockstep waits on it)
        self._control: ControlMsg | None = None
        self._faults: list[tuple[Fault, EventMsg]] = []  # to apply before the next step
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
        self.lockstep_timeouts = 0  # ticks stepped with zero controls because no answer came in time
        self._agent = threading.Event()  # lockstep: the agent's liveliness token is declared
        self.awaiting_agent = False  # lockstep: the world waits for its agent
        self._obs: list = []  # the percepts last published (lockstep resends them)
        self._percept_seq = -1  # their seq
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
            self._arrived.notify_all()

    def _on_fault(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        topic = str(sample.key_expr)
        faults: list[Fault] = []

        def check(msg: Message) -> str | None:  # a valid event that is no fault is refused
            if not isinstance(msg, EventMsg):
                return f"not a fault: {type(msg).__name__}"
            try:
                faults.append(fault_of(msg.kind, msg.data))
            except ValueError as exc:
                return f"not a fault: {exc}"
            return None

        msg = self.counters.decode("events", topic, sample.payload.to_bytes(), check=check, order=self.order)
        if isinstance(msg, EventMsg) and faults:
            with self._lock:
                self._faults.append((faults[0], msg))

    def _apply_faults(self) -> None:
        with self._lock:
            faults, self._faults = self._faults, []
        for fault, msg in faults:
            before = self.env.state.robot
            self.env.state = fault.apply(self.env.state)
            r = self.env.state.robot
            text = (
                f"{self.topics.robot} {DONE[fault.kind]} ({fault.text()}): from x {before.x:.3f} "
                f"y {before.y:.3f} heading {before.heading:.1f} to x {r.x:.3f} y {r.y:.3f} "
                f"heading {r.heading:.1f}"
            )
            with self._lock:
                first = self._seq["percepts"]  # the first percepts that show it
            data: dict[str, float | str] = {
                "x": r.x, "y": r.y, "heading": r.heading, "by": msg.publisher, "percept_seq": float(first)
            }  # fmt: skip
            self._event(DONE[fault.kind], text, data)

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
                "controls": "awaiting-agent"
                if self.awaiting_agent
                else ("timed-out" if self.timed_out else "active"),
                "lockstep": 1.0 if self.options.lockstep else 0.0,
                "lockstep_timeouts": float(self.lockstep_timeouts),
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

    def _publish(self, obs: list, with_world: bool = True) -> None:
        stamp = time.time()
        pub, t = self.publisher, self.env.state.time
        seq = self._next("percepts")
        self._obs, self._percept_seq = obs, seq
        self._percepts_pub.put(encode(PerceptsMsg.of(seq, stamp, obs, publisher=pub, time=t)))
        if not with_world:
            return
        world = WorldMsg(
            self._next("world"), stamp, self.env.state.time, world_entities(self.env.state), publisher=pub
        )
        self._world_pub.put(encode(world))

    def tick(self, control: Control | None = None) -> None:
        """One step with ``control`` (default: the latest valid control, or zero after the timeout)."""
        self._apply_faults()
        if control is None:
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
        # in lockstep a lost sample would stall the exchange: the publishers wait rather than drop
        cc = zenoh.CongestionControl.BLOCK if self.options.lockstep else zenoh.CongestionControl.DROP
        self._percepts_pub = s.declare_publisher(t.percepts, congestion_control=cc)
        self._world_pub = s.declare_publisher(t.world, congestion_control=cc)
        self._events_pub = s.declare_publisher(t.events, congestion_control=zenoh.CongestionControl.BLOCK)
        sub = s.declare_subscriber(t.control, sup.handler("on-control", self._on_control))
        faults = s.declare_subscriber(t.fault, sup.handler("on-fault", self._on_fault))
        queryable = s.declare_queryable(t.status(PROCESS), sup.handler("on-status", self._on_query))
        self.presence = Presence(s.liveliness().declare_token(t.alive(PROCESS)))
        agent = s.liveliness().declare_subscriber(t.alive("agent"), self._on_agent, history=True)
        halt = threading.Event()  # ends the watchdog with the loop
        sup.start_watchdog(halt)
        mode = ", in lockstep with the agent" if self.options.lockstep else ""
        log.info("sim %s: %d objects, %.0f Hz, agent rate %.0f Hz%s", t.robot, len(self.env.state.objects),
                 self.options.rate, self.options.agent_rate, mode)  # fmt: skip
        try:
            if self.options.lockstep and not self._await_agent(stop):
                return 0
            obs, _ = self.env.reset(seed=self.options.seed)
            self._publish(obs)
            for e in initial_events(self.env.state):
                self._sim_event(e)
            if self.options.lockstep:
                self._lockstep(stop)
                return EXIT_FAILED if sup.failed.is_set() else 0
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
            agent.undeclare()
            queryable.undeclare()
            faults.undeclare()
            sub.undeclare()
        return EXIT_FAILED if sup.failed.is_set() else 0

    # ------------------------------------------------------------------ lockstep

    def _on_agent(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self._agent.set()
        else:
            self._agent.clear()
        with self._lock:
            self._arrived.notify_all()

    def _await_agent(self, stop: threading.Event) -> bool:
        """Wait for the agent's token (until ``stop``: False)."""
        if not self._agent.is_set():
            log.info("lockstep: waiting for the agent (%s)", self.topics.alive("agent"))
        self.awaiting_agent = True
        try:
            while not self._agent.wait(0.1):
                if stop.is_set() or self.supervisor.failed.is_set():
                    return False
            return True
        finally:
            self.awaiting_agent = False

    def _answer(self, stop: threading.Event) -> Control | None:
        """The control computed from the percepts last published: waited for at most the lockstep
        timeout (zero controls then), and for the agent while it is gone; None to stop."""
        timeout = self.options.lockstep_timeout
        deadline = time.monotonic() + timeout
        while True:
            with self._lock:
                msg, seq = self._control, self._percept_seq
                if msg is not None and msg.percept_seq is not None and msg.percept_seq >= seq:
                    answered = msg
                else:
                    answered = None
                    self._arrived.wait(min(0.1, max(0.0, deadline - time.monotonic())))
            if answered is not None:
                if self.timed_out:
                    self.timed_out = False
                    self._event("control-resumed", "the agent answers: stepping in lockstep", {})
                return Control.of(answered.controls)
            if stop.is_set() or self.supervisor.failed.is_set():
                return None
            if not self._agent.is_set():  # the agent left: the world waits for it, then shows itself again
                if not self._await_agent(stop):
                    return None
                self._publish(self._obs, with_world=False)
                deadline = time.monotonic() + timeout
                continue
            if time.monotonic() >= deadline:
                self.lockstep_timeouts += 1
                if not self.timed_out:
                    self.timed_out = True
                    self._event(
                        "control-timeout",
                        f"lockstep: no control for percepts {seq} within {timeout:g} s: a step with zero "
                        "controls",
                        {"age": timeout, "timeout": timeout},
                    )
                return ZERO

    def _lockstep(self, stop: threading.Event) -> None:
        """Tick on each answer of the agent, until ``stop``, a failure or ``max_time``."""
        self._loop_start = time.monotonic()
        while not stop.is_set() and not self.supervisor.failed.is_set():
            max_time = self.options.max_time
            if max_time is not None and self.env.state.time >= max_time - 1e-9:
                return
            control = self._answer(stop)
            if control is None:
                return
            self.step_guard.call(self.tick, control)
