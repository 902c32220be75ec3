"""The simulator and the agent's cascade in one process, on one simulated clock: a closed loop.

``run_closed_loop(kb, world, options)`` steps the pure world (:class:`pug_sim.env.Env`) at the
simulator's rate and the cascade's levels (:class:`pug_agent.runtime.cascade.Cascade`) at their own,
all on simulated time, with no network, no threads and no wall clock: the same input gives the same
run on any machine under any load.  It is what a live run does, with these idealisations:

* a control computed on a state cycle is applied from the world's next tick (no transport delay);
* planning takes no simulated time: a plan asked for is computed before the next tick;
* the levels run in a fixed order within a tick (belief, state and reactive execution, monitoring,
  task planning, motion planning), each at its deadlines: state at ``state_rate``, monitoring at
  ``monitor_rate``, motion planning at ``motion_rate`` and whenever asked, task planning when asked
  (at the first percepts, when a segment fails, when nothing is planned).

Faults (:class:`pug_sim.faults.Fault`) push or teleport the robot at given times, as ``pug sim`` does
on its fault topic.  The result (:class:`LoopResult`) has the world's arrivals and collisions, the
agent's events and traces, and the robot's poses.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from pug_agent.knowledge import KnowledgeBase
from pug_agent.runtime.board import PerceptSample
from pug_agent.runtime.cascade import Cascade, compile_levels
from pug_agent.runtime.levels.execution import Tolerance, tolerances
from pug_agent.runtime.levels.motion import Planner
from pug_agent.runtime.levels.task import TaskPlanner
from pug_agent.runtime.planners import resolve_planners
from pug_agent.runtime.trace import Item, Tracer, Value
from pug_agent.skills import Controls
from pug_sim.env import Env
from pug_sim.faults import Fault
from pug_sim.world import ZERO, Control, WorldState

if TYPE_CHECKING:  # (the planning package is optional: the levels' fallbacks stand in without it)
    from pug_agent.planning.rollout import Sampling

EPS = 1e-9


@dataclass(frozen=True)
class LoopOptions:
    sim_rate: float = 50.0  # Hz: the world's step and the percepts' rate
    state_rate: float = 20.0  # Hz: the agent's state cycle (controls are per cycle of it)
    monitor_rate: float = 10.0
    motion_rate: float = 1.0
    noise: tuple[float, float] = (0.0, 0.0)  # sigma of distance (m) and angle (degrees)
    seed: int | None = None
    max_time: float = 60.0  # simulated seconds at most
    settle: float = 0.5  # once every destination is reached: seconds at rest that end the run ...
    settle_max: float = 5.0  # ... or seconds after the last arrival, at rest or not
    confirm: int = 3
    tolerances: Mapping[str, Tolerance] | None = None  # reactive execution's (None: the defaults) ...
    declare_noise: bool = True  # ... widened by ``noise``, as ``pug agent --sensor-noise`` does
    threshold: float = 0.5
    stale_after: float = 0.5
    faults: tuple[Fault, ...] = ()
    delay: int = 0  # world ticks before a control takes effect (0: from the next tick on)
    # how the planners sample knowledge that draws (pug_agent.planning.rollout.Sampling; None: their
    # default; Sampling(samples=0): the nominal simulation only, a deterministic planner)
    sampling: Sampling | None = None


@dataclass
class Recorded:
    """The cascade's outputs, kept."""

    controls: list[tuple[float, dict[str, float], str]] = field(default_factory=list)
    events: list[tuple[float, str, str, dict[str, Value]]] = field(default_factory=list)
    traces: list[tuple[float, str, int, list[Item]]] = field(default_factory=list)


@dataclass
class LoopResult:
    reached: bool
    arrived: list[tuple[float, str]]  # (time, destination), as the world says
    collisions: list[tuple[float, str]]
    time: float
    events: list[tuple[float, str, str, dict[str, Value]]]  # (time, kind, text, data): the agent's
    poses: list[tuple[float, float, float, float]]  # (time, x, y, heading) on every tick
    traces: list[tuple[float, str, int, list[Item]]]
    cascade: Cascade = field(repr=False)

    def kinds(self) -> list[str]:
        return [e[1] for e in self.events]

    def first(self, kind: str) -> tuple[float, str, str, dict[str, Value]] | None:
        return next((e for e in self.events if e[1] == kind), None)


class _Outputs:
    """What the cascade publishes, recorded at the loop's simulated time."""

    def __init__(self, robot: str, clock: list[float]) -> None:
        self.robot = robot
        self.clock = clock
        self.rec = Recorded()
        self.control_now: Control = ZERO

    def control(self, controls: Controls, sample: PerceptSample | None, note: str) -> None:
        values: dict[str, float] = {}
        for (_, ident), attrs in controls.items():
            if ident == self.robot:
                for k, v in attrs.items():
                    values[k] = values.get(k, 0.0) + v
        self.rec.controls.append((self.clock[0], values, note))
        self.control_now = Control.of(values)

    def event(self, kind: str, text: str, data: dict[str, Value]) -> None:
        self.rec.events.append((self.clock[0], kind, text, data))

    def trace(self, level: str, cycle: int, items: list[Item]) -> None:
        self.rec.traces.append((self.clock[0], level, cycle, items))


class _Due:
    """A level's next deadline, and whether it was asked to run sooner."""

    def __init__(self, period: float) -> None:
        self.period = period
        self.next = 0.0
        self.woken = False

    def ready(self, t: float) -> bool:
        return self.woken or t >= self.next - EPS

    def ran(self, t: float) -> None:
        """Deadlines follow one another a period apart (the missed ones skipped); a run asked for
        early starts them again from itself, as the daemon's loops do."""
        early = t < self.next - EPS
        self.woken = False
        if self.period <= 0:
            self.next = math.inf
        elif early:
            self.next = t + self.period
        else:
            while self.next <= t + EPS:
                self.next += self.period


def run_closed_loop(
    kb: KnowledgeBase,
    world: WorldState,
    options: LoopOptions | None = None,
    *,
    planner: Planner | None = None,
    task_planner: TaskPlanner | None = None,
    trace_period: float = 0.2,
) -> LoopResult:
    """Run the agent on ``kb`` in ``world`` until every destination is reached (and ``settle`` more
    seconds), or ``max_time``."""
    o = options or LoopOptions()
    # planning takes no simulated time: the planners' budgets count it, so only their machine-
    # independent budgets end a search, whatever the machine's load (as in lockstep)
    motion_default, motion_name, task_default, _ = resolve_planners(simulated_time=True, sampling=o.sampling)
    clock = [0.0]
    outs = _Outputs(world.robot.id, clock)
    due = {
        "state": _Due(1.0 / o.state_rate),
        "monitor": _Due(1.0 / o.monitor_rate),
        "motion": _Due(1.0 / o.motion_rate),
        "task": _Due(0.0),
    }
    due["task"].next = math.inf

    def request_plan(reason: str) -> None:
        cascade.motion.request(reason)
        due["motion"].woken = True
        if reason.startswith("no-plan"):
            due["task"].woken = True

    def wake(level: str) -> None:
        due[level].woken = True

    def on_restart(reason: str) -> None:
        request_plan(f"restart: {reason}")
        due["task"].woken = True

    cascade = Cascade(
        compile_levels(kb, o.threshold),
        world.robot.id,
        outs.control,
        planner=planner or motion_default,
        planner_name=motion_name if planner is None else "planner",
        task_planner=task_planner or task_default,
        stale_after=o.stale_after,
        on_restart=on_restart,
        request_plan=request_plan,
        wake=wake,
        visitors=[Tracer(outs, trace_period)],
        confirm=o.confirm,
        tolerances=tolerances(
            o.tolerances, {"distance": o.noise[0], "angle": o.noise[1]} if o.declare_noise else None
        ),
        cycle_period=1.0 / o.state_rate,
    )
    env = Env(world, dt=1.0 / o.sim_rate, agent_rate=o.state_rate, noise=o.noise)
    obs, _ = env.reset(seed=o.seed)
    destinations = {d.id for d in world.destinations}
    arrived: list[tuple[float, str]] = []
    collisions: list[tuple[float, str]] = []
    poses: list[tuple[float, float, float, float]] = []
    faults = sorted(o.faults, key=lambda f: f.time)
    done_at: float | None = None  # when every destination had been reached
    rest_since: float | None = None  # since when the robot has been still (zero controls applied)
    tick = 0
    sent: list[Control] = []  # the controls of the last ticks, the oldest applied first
    while True:
        t = clock[0] = tick / o.sim_rate
        sample = PerceptSample(obs, tick, t, t, "sim")
        cascade.perceive(sample, t)
        if tick == 0:
            cascade.motion.request("first percepts")
            due["motion"].woken = due["task"].woken = True
        _levels(cascade, due, t)
        r = env.state.robot
        poses.append((t, r.x, r.y, r.heading))
        still = r.move_rate == 0.0 and r.turn_rate == 0.0
        rest_since = (t if rest_since is None else rest_since) if still else None
        if done_at is not None and (
            (rest_since is not None and t - max(rest_since, done_at) >= o.settle - EPS)
            or t - done_at >= o.settle_max - EPS
        ):
            break
        if t >= o.max_time - EPS:
            break
        while faults and faults[0].time <= t + EPS:
            env.state = faults.pop(0).apply(env.state)
        sent.append(outs.control_now)
        applied = sent.pop(0) if len(sent) > o.delay else ZERO
        obs, _, _, _, info = env.step(applied)
        tick += 1
        for e in info["events"]:
            (arrived if e.kind == "arrival" else collisions).append((e.time, e.object))
        if done_at is None and destinations and destinations <= {a for _, a in arrived}:
            done_at = env.state.time
    reached = bool(destinations) and destinations <= {a for _, a in arrived}
    return LoopResult(
        reached, arrived, collisions, clock[0], outs.rec.events, poses, outs.rec.traces, cascade
    )


def _levels(cascade: Cascade, due: dict[str, _Due], t: float) -> None:
    """Run every level that is due at ``t``, in the cascade's order."""
    if due["state"].ready(t):
        due["state"].ran(t)
        cascade.control(t)
    if due["monitor"].ready(t):
        due["monitor"].ran(t)
        cascade.check(t)
    if due["task"].ready(t):
        due["task"].ran(t)
        cascade.agenda(t)
    if due["motion"].ready(t):
        due["motion"].ran(t)
        cascade.plan(t, lambda: t)


def summary(result: LoopResult) -> dict[str, Any]:
    """What a benchmark or a person wants to see of a run."""
    return {
        "reached": result.reached,
        "arrived": [a for _, a in result.arrived],
        "collisions": [c for _, c in result.collisions],
        "time": round(result.time, 3),
        "plans": result.kinds().count("new-plan"),
        "divergences": result.kinds().count("diverging"),
        "achieved": [e[2] for e in result.events if e[1] == "achieved"],
    }


def clearance(result: LoopResult, world: WorldState) -> dict[str, float]:
    """The least gap between the robot's edge and each object it can collide with (every object but
    the destinations) over the run's poses, per object: negative while they overlapped."""
    r = world.robot.radius
    return {
        o.id: min(math.hypot(x - o.x, y - o.y) - r - o.radius for _, x, y, _ in result.poses)
        for o in world.objects
        if o.margin is None
    }


def seeds(
    kb: KnowledgeBase, world: WorldState, options: LoopOptions, count: Sequence[int]
) -> list[LoopResult]:
    """One run per seed of ``count``."""
    from dataclasses import replace

    return [run_closed_loop(kb, world, replace(options, seed=s)) for s in count]
