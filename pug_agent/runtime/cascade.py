"""The cascade: PUG's levels as objects with one ``step`` each, sharing a :class:`Board`.

The levels know nothing of Zenoh or of clocks: the daemon
(:mod:`pug_agent.runtime.agent_node`) runs each on its own loop and hands them
an :class:`Outputs` to publish through.  From fast to slow:

* :class:`BeliefLevel` infers beliefs from each new percept sample;
* :class:`StateLevel` computes utilities and the summed controls of the
  current intentions on the newest beliefs, and publishes the controls (zero
  controls, said once as an event, when the percepts are stale);
* :class:`MonitorLevel` watches the state results for the plan failing:
  negative utility appearing, goals not progressing, an intention inapplicable;
* :class:`MotionLevel` asks a planner for a new intention set, and publishes it with its simulated
  trajectory (the percepts the plan predicts, step by step);
* :class:`TaskLevel` asks a task planner for the goals to pursue (optional).

Each level reads a consistent snapshot of the board under its lock and writes
its result back in one assignment, so a slow planner never holds anything the
control loop needs.

Two things replace a plan without the planner:

* a *restart* of the percepts (they resume after an outage, their publisher
  changed, their stamps jumped; :mod:`pug_agent.runtime.restarts`): the board's
  ``epoch`` goes up and the plan becomes a *hold* plan, so the state level sends
  zero controls until a plan made from percepts of the new epoch is installed;
  a plan computed from older percepts is discarded;
* a reload of the knowledge (:meth:`Board.swap`): the levels' interpreters are
  replaced under the board's lock, between their steps; the current plan is
  kept if the new knowledge accepts it, else held, and a plan computed with the
  old knowledge is discarded.
"""

from __future__ import annotations

import logging
import math
import threading
from collections import deque
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

from pug_agent import skills
from pug_agent.cycle import Interpreter
from pug_agent.errors import PugError
from pug_agent.inference import BeliefState, InstanceKey
from pug_agent.knowledge import KnowledgeBase
from pug_agent.memory import Entity, EntityId, id_key
from pug_agent.motives import Ledger, UtilityEntry, goals
from pug_agent.runtime.restarts import discontinuity
from pug_agent.simulation import DEFAULT_HORIZON, Trajectory, simulate
from pug_agent.skills import Controls, Intention, IntentionResult

log = logging.getLogger("pug.agent")

# --------------------------------------------------------------------------- planners


class Planner(Protocol):
    """``plan(percepts, interpreter, ledger, goals=None) -> intentions``: what the motion level calls.

    ``goals``, when given, are the goal instances to plan for now (the task level's agenda); None
    means every outstanding goal.
    """

    def __call__(
        self,
        percepts: Sequence[Entity],
        interpreter: Interpreter,
        ledger: Ledger,
        goals: Collection[InstanceKey] | None = None,
    ) -> list[Intention]: ...


def pending_goals(state: BeliefState, entries: dict[InstanceKey, UtilityEntry]) -> list[UtilityEntry]:
    """Goals, plus instances an achievement motive has still to pay even when already held.

    ``robot-at`` becomes held (veracity 0.5) long before the motive that pays for
    reaching the target does; the agent keeps pursuing it until it has paid.
    """
    out = {g.key: g for g in goals(state, entries)}
    for e in entries.values():
        if e.pending_achievement and e.key not in out:
            out[e.key] = e
    return sorted(out.values(), key=lambda g: (g.key[0], id_key(g.key[1])))


def intentions_for(kb: KnowledgeBase, key: InstanceKey) -> list[Intention]:
    """The skills whose ``:target`` matches an instance, with arguments bound from its id."""
    return skills.intentions_for(kb.skills, key, predicate="same")


def goal_planner(
    percepts: Sequence[Entity],
    interpreter: Interpreter,
    ledger: Ledger,
    goals: Collection[InstanceKey] | None = None,
) -> list[Intention]:
    """The fallback planner: for each pending goal (of ``goals``), the skills that target it."""
    state = interpreter.infer(percepts)
    entries, _ = interpreter.utilities.run(state, ledger)
    out: list[Intention] = []
    for g in pending_goals(state, entries):
        if goals is not None and g.key not in goals:
            continue
        for i in intentions_for(interpreter.kb, g.key):
            if i not in out:
                out.append(i)
    return out


# --------------------------------------------------------------------------- shared state


@dataclass(frozen=True)
class PerceptSample:
    """One decoded percept message and when it arrived (monotonic seconds)."""

    entities: list[Entity]
    seq: int
    stamp: float  # the sender's timestamp, as sent
    received: float
    source: str = ""  # the publisher's id when the transport tells it ("" otherwise)


@dataclass(frozen=True)
class Beliefs:
    sample: PerceptSample
    state: BeliefState
    inferred: float  # monotonic seconds
    epoch: int = 0  # the board's epoch when they were inferred
    interpreter: Interpreter | None = field(default=None, compare=False, repr=False)  # inferred by


@dataclass(frozen=True)
class Plan:
    intentions: tuple[Intention, ...]
    version: int
    source: str  # "initial", "planner", "fallback", ...
    reason: str
    made: float  # monotonic seconds
    plan_ms: float = 0.0
    epoch: int = 0  # of the percepts it was made from
    generation: int = 0  # of the knowledge it was made (or accepted) with
    hold: bool = False  # a placeholder: zero controls until the planner replaces it


@dataclass(frozen=True)
class StateOutcome:
    """What one state-processing cycle computed and published."""

    beliefs: Beliefs | None
    plan_version: int
    utilities: dict[InstanceKey, UtilityEntry]
    goals: list[UtilityEntry]
    intentions: list[IntentionResult]
    controls: Controls
    stale: bool
    at: float
    waiting: bool = False  # a hold plan, or one made before a restart: zero controls


@dataclass
class Board:
    """What the levels share.  Readers take a snapshot; writers replace whole values."""

    beliefs: Beliefs | None = None
    plan: Plan = field(default_factory=lambda: Plan((), 0, "initial", "no plan yet", 0.0, hold=True))
    ledger: Ledger = field(default_factory=Ledger)
    outcome: StateOutcome | None = None
    task_goals: tuple[InstanceKey, ...] | None = None  # from the task level, when it runs
    epoch: int = 0  # percept restarts so far
    generation: int = 0  # knowledge reloads installed so far
    lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def set_plan(
        self,
        intentions: Sequence[Intention],
        source: str,
        reason: str,
        now: float,
        ms: float,
        *,
        epoch: int | None = None,
        generation: int | None = None,
    ) -> Plan | None:
        """Install a plan; None (nothing installed) when it was made from percepts of another
        ``epoch`` or with knowledge of another ``generation`` than the board's now."""
        with self.lock:
            if (epoch is not None and epoch != self.epoch) or (
                generation is not None and generation != self.generation
            ):
                return None
            plan = Plan(
                tuple(intentions), self.plan.version + 1, source, reason, now, ms, self.epoch, self.generation
            )
            self.plan = plan
        return plan

    def restart(self, reason: str, now: float) -> Plan:
        """The percepts restarted: a new epoch, the plan dropped for a hold plan, no task agenda."""
        with self.lock:
            self.epoch += 1
            self.task_goals = None
            plan = Plan(
                (), self.plan.version + 1, "restart", reason, now, 0.0, self.epoch, self.generation, hold=True
            )
            self.plan = plan
        return plan

    def swap(
        self, assign: Callable[[], None], check: Callable[[Sequence[Intention]], None], now: float
    ) -> str:
        """Install new knowledge: ``assign()`` the levels' interpreters under the lock, then keep the
        plan if ``check`` accepts it; else hold.  Returns why the plan was dropped ("" if kept)."""
        with self.lock:
            assign()
            self.generation += 1
            plan = self.plan
            try:
                check(plan.intentions)
            except PugError as exc:
                self.plan = Plan(
                    (), plan.version + 1, "reload", f"the new knowledge refuses plan {plan.version}: {exc}",
                    now, 0.0, self.epoch, self.generation, hold=True,
                )  # fmt: skip
                return self.plan.reason
            self.plan = replace(plan, generation=self.generation)
        return ""


Value = float | str
Item = tuple[str, str, tuple[str, ...], dict[str, Value]]
"""A trace item: (kind, name, args, values), e.g. ``("belief", "robot-at", ("R1", "O3"), {...})``."""


class Outputs(Protocol):
    """Where the levels publish: the daemon sends these over Zenoh; tests collect them.

    ``note`` on a control says why it is not the cycle's own (``"stale-percepts"``).
    """

    def control(self, controls: Controls, sample: PerceptSample | None, note: str) -> None: ...

    def event(self, kind: str, text: str, data: dict[str, Value]) -> None: ...

    def trace(self, level: str, cycle: int, items: list[Item]) -> None: ...


class RateGate:
    """True at most once per ``period`` seconds (for traces, which need not go out at loop rate)."""

    def __init__(self, period: float) -> None:
        self.period = period
        self.last = -math.inf

    def __call__(self, now: float) -> bool:
        if self.period <= 0 or now - self.last >= self.period:
            self.last = now
            return True
        return False


def _args(ident: EntityId) -> tuple[str, ...]:
    return (ident,) if isinstance(ident, str) else tuple(ident)


def _values(attrs: dict[str, Any]) -> dict[str, Value]:
    return {k: (float(v) if isinstance(v, (int, float)) else str(v)) for k, v in attrs.items()}


def belief_items(state: BeliefState, utilities: dict[InstanceKey, UtilityEntry]) -> list[Item]:
    out: list[Item] = []
    for b in sorted(state.beliefs(), key=lambda b: (b.type, id_key(b.id))):
        u = utilities.get(b.key)
        values = _values(b.attrs)
        values["veracity"] = b.veracity
        values["utility"] = u.utility if u else 0.0
        out.append(("belief", b.type, _args(b.id), values))
    return out


def goal_items(state: BeliefState, entries: Sequence[UtilityEntry]) -> list[Item]:
    return [
        ("goal", g.key[0], _args(g.key[1]), {"veracity": state.veracity(g.key), "utility": g.utility})
        for g in entries
    ]


def intention_items(results: Sequence[IntentionResult]) -> list[Item]:
    return [
        (
            "intention",
            r.intention.skill,
            r.intention.args,
            {"applicable": 1.0 if r.applicable else 0.0, "activation": r.activation},
        )
        for r in results
    ]


def control_items(controls: Controls) -> list[Item]:
    return [
        ("control", t, _args(i), dict(values))
        for (t, i), values in sorted(controls.items(), key=lambda kv: (kv[0][0], id_key(kv[0][1])))
    ]


TRAJECTORY_ITEMS = 256  # simulated percepts in one trace message at most ...
TRAJECTORY_VALUES = 2048  # ... and values: about 40 KB, well under a message's 64 KiB


def trajectory_items(traj: Trajectory, plan_version: int, percept_seq: int) -> list[Item]:
    """A plan's simulated trajectory: a ``trajectory`` item (the plan's version, the percepts it was
    made from, its steps and utility), then the predicted percepts of evenly spaced steps, the first and
    the last always, as one ``simulated`` item per entity with its ``step`` among its values."""
    frames = [s.percepts for s in traj.steps] + [traj.final_percepts]
    width = max(1, len(frames[0]))
    values = max(1, sum(len(e.attrs) + 1 for e in frames[0]))
    n = max(2, min(len(frames), TRAJECTORY_ITEMS // width, TRAJECTORY_VALUES // values))
    last = len(frames) - 1
    picked = sorted({round(k * last / (n - 1)) for k in range(n)}) if last > 0 else [0]
    out: list[Item] = [
        (
            "trajectory",
            "plan",
            (),
            {
                "version": float(plan_version),
                "percept_seq": float(percept_seq),
                "steps": float(len(traj.steps)),
                "utility": traj.total_utility,
            },
        )
    ]
    for step in picked:
        for e in frames[step]:
            attrs = dict(list(_values(e.attrs).items())[:63])  # 64 values at most, with the step
            out.append(("simulated", e.type, _args(e.id), {"step": float(step), **attrs}))
    return out


# --------------------------------------------------------------------------- levels


class BeliefLevel:
    """Belief processing: infer from each new percept sample; restart the board when they restart.

    ``resume_after`` is the gap (seconds) that makes a sample a resumption after an outage (the
    state level's staleness limit); ``on_restart(reason)`` is called after each restart (the daemon
    wakes the planners).
    """

    name = "belief"

    def __init__(
        self,
        interpreter: Interpreter,
        board: Board,
        out: Outputs,
        trace_period: float = 0.2,
        *,
        resume_after: float = 0.5,
        on_restart: Callable[[str], None] | None = None,
    ) -> None:
        self.interpreter = interpreter
        self.board = board
        self.out = out
        self.gate = RateGate(trace_period)
        self.resume_after = resume_after
        self.on_restart = on_restart
        self.count = 0
        self.restarts = 0

    def step(self, sample: PerceptSample, now: float) -> Beliefs:
        interp = self.interpreter  # one interpreter for the whole step, even if a reload swaps it
        previous = self.board.beliefs
        reason = discontinuity(None if previous is None else previous.sample, sample, self.resume_after)
        if reason is not None:
            self.restart(reason, now)
        state = interp.infer(sample.entities)
        beliefs = Beliefs(sample, state, now, self.board.epoch, interp)
        self.board.beliefs = beliefs  # one assignment: readers see the old or the new, never half
        self.count += 1
        if self.gate(now):
            items = belief_items(state, {})
            items.append(
                ("percepts", "sample", (), {"seq": float(sample.seq), "count": float(len(sample.entities))})
            )
            self.out.trace("beliefs", self.count, items)
        for d in state.diagnostics[:1]:
            self.out.event("diagnostic", f"{d.where}: {d.message}", {})
        return beliefs

    def restart(self, reason: str, now: float) -> Plan:
        """Drop the plan for a hold plan of a new epoch, say so, and ask for a plan at once."""
        plan = self.board.restart(reason, now)
        self.restarts += 1
        self.out.event(
            "percepts-restarted",
            f"{reason}: plan dropped, zero controls until a plan from the new percepts",
            {"epoch": float(plan.epoch)},
        )
        if self.on_restart is not None:
            self.on_restart(reason)
        return plan


class StateLevel:
    """State processing: utilities and controls of the current intentions, published every step.

    Zero controls go out instead of the plan's when the percepts are stale (``note``
    ``stale-percepts``), when the plan is a hold plan or was made before the percepts restarted
    (``awaiting-plan``), and when the step itself fails (``state-error``, then the error is raised
    for the loop's guard to count).
    """

    name = "state"

    def __init__(
        self,
        interpreter: Interpreter,
        board: Board,
        out: Outputs,
        robot_id: EntityId,
        stale_after: float = 0.5,
        trace_period: float = 0.2,
    ) -> None:
        self.interpreter = interpreter
        self.board = board
        self.out = out
        self.robot_id = robot_id
        self.stale_after = stale_after
        self.gate = RateGate(trace_period)
        self.stale = True
        self.said_stale = False
        self.said_waiting = -1  # the plan version an awaiting-plan event was sent for
        self.checked: tuple[int, int] = (-1, -1)  # (plan version, id of the interpreter) checked
        self.cycles = 0
        self.stale_cycles = 0
        self.waiting_cycles = 0

    def zero_controls(self, interpreter: Interpreter | None = None) -> Controls:
        out: Controls = {}
        for t, attrs in (interpreter or self.interpreter).kb.control_attrs().items():
            out[(t, self.robot_id)] = dict.fromkeys(attrs, 0.0)
        return out

    def step(self, now: float) -> StateOutcome:
        try:
            return self._step(now)
        except Exception:
            self._fail_safe()
            raise

    def _fail_safe(self) -> None:
        """A failed step stops the robot rather than let it coast on the last control."""
        try:
            self.out.control(self.zero_controls(), None, "state-error")
        except Exception as exc:  # the step's own error is what the guard counts; this one is logged
            log.warning("zero control after a failed state step not sent: %s", exc)

    def _step(self, now: float) -> StateOutcome:
        board = self.board
        with board.lock:  # the interpreter and the plan as one reload installed them
            interp = self.interpreter
            plan = board.plan
            beliefs = board.beliefs
        age = math.inf if beliefs is None else now - beliefs.sample.received
        if age > self.stale_after:
            return self._stale(now, beliefs, plan, age, interp)
        if self.stale:
            self.stale = False
            if self.said_stale:
                self.out.event("percepts-resumed", "percepts are fresh again", {"age_s": age})
                self.said_stale = False
        assert beliefs is not None
        if beliefs.interpreter is not None and beliefs.interpreter is not interp:
            # inferred with the knowledge before a reload: this cycle runs wholly on the new one
            beliefs = replace(beliefs, state=interp.infer(beliefs.sample.entities), interpreter=interp)
        state = beliefs.state
        entries, ledger = interp.utilities.run(state, board.ledger)
        board.ledger = ledger
        gs = goals(state, entries)
        if plan.hold or plan.epoch != beliefs.epoch:
            return self._waiting(now, beliefs, plan, entries, gs, interp)
        if (plan.version, id(interp)) != self.checked:
            interp.execution.check(plan.intentions)  # the motion level validated it; a bug otherwise
            self.checked = (plan.version, id(interp))
        results, controls = interp.execution.run(state, plan.intentions)
        for values in controls.values():
            for k, v in values.items():
                if not math.isfinite(v):  # never send a non-finite control: zero it and say so
                    values[k] = 0.0
                    self.out.event("bad-control", f"control ^{k} was {v!r}; sent 0", {})
        self.out.control(controls, beliefs.sample, "")
        outcome = StateOutcome(beliefs, plan.version, entries, gs, results, controls, False, now)
        board.outcome = outcome
        self.cycles += 1
        if self.gate(now):
            items = intention_items(results) + control_items(controls) + goal_items(state, gs)
            items.append(
                (
                    "cycle",
                    "state",
                    (),
                    {
                        "percept_seq": float(beliefs.sample.seq),
                        "plan_version": float(plan.version),
                        "utility": sum(e.utility for e in entries.values()),
                    },
                )
            )
            self.out.trace("intentions", self.cycles, items)
        return outcome

    def _waiting(
        self,
        now: float,
        beliefs: Beliefs,
        plan: Plan,
        entries: dict[InstanceKey, UtilityEntry],
        gs: list[UtilityEntry],
        interp: Interpreter,
    ) -> StateOutcome:
        controls = self.zero_controls(interp)
        self.out.control(controls, beliefs.sample, "awaiting-plan")
        self.waiting_cycles += 1
        if self.said_waiting != plan.version:
            self.said_waiting = plan.version
            self.out.event(
                "awaiting-plan",
                f"zero control until a plan from the current percepts exists ({plan.source}: {plan.reason})",
                {"plan_version": float(plan.version), "epoch": float(beliefs.epoch)},
            )
            self.out.trace(
                "intentions", self.cycles, [*control_items(controls), ("waiting", "plan", (), {})]
            )
        outcome = StateOutcome(beliefs, plan.version, entries, gs, [], controls, False, now, waiting=True)
        self.board.outcome = outcome
        return outcome

    def _stale(
        self, now: float, beliefs: Beliefs | None, plan: Plan, age: float, interp: Interpreter
    ) -> StateOutcome:
        controls = self.zero_controls(interp)
        self.out.control(controls, None if beliefs is None else beliefs.sample, "stale-percepts")
        self.stale = True
        self.stale_cycles += 1
        if not self.said_stale:
            self.said_stale = True
            reason = "no percepts yet" if beliefs is None else f"percepts {age:.3f} s old"
            self.out.event(
                "stale-percepts",
                f"{reason} (limit {self.stale_after} s): publishing zero control",
                {"stale_after_s": self.stale_after},
            )
            self.out.trace(
                "intentions", self.cycles, [*control_items(controls), ("stale", "percepts", (), {})]
            )
        outcome = StateOutcome(beliefs, plan.version, {}, [], [], controls, True, now)
        self.board.outcome = outcome
        return outcome


@dataclass
class Failure:
    kind: str  # "negative-utility", "no-progress", "inapplicable", "no-plan"
    detail: str

    def text(self) -> str:
        return f"{self.kind}: {self.detail}"


class MonitorLevel:
    """Execution monitoring: decide whether the plan is failing, and ask for a new one.

    * negative utility appearing: an instance whose utility is negative now and
      was not on the previous check;
    * an intention inapplicable for ``inapplicable_for`` seconds after it had applied under
      this plan, its target still unmet (skills apply only in their conditions, so one that
      has not applied yet is waiting, not failing), or no intention of the plan applying
      for that long;
    * no progress: the summed mismatch (one minus veracity) of the pending goals has not
      fallen by ``progress_eps`` within ``progress_window`` seconds;
    * no plan while goals are pending.

    After reporting a failure it stays quiet until a new plan arrives or
    ``cooldown`` seconds pass, so a failure the planner cannot fix does not
    make it plan on every check.
    """

    name = "monitor"

    def __init__(
        self,
        board: Board,
        out: Outputs,
        request_plan: Callable[[str], None],
        *,
        progress_window: float = 3.0,
        progress_eps: float = 0.005,
        inapplicable_for: float = 0.5,
        cooldown: float = 2.0,
    ) -> None:
        self.board = board
        self.out = out
        self.request_plan = request_plan
        self.progress_window = progress_window
        self.progress_eps = progress_eps
        self.inapplicable_for = inapplicable_for
        self.cooldown = cooldown
        self.negative: set[InstanceKey] = set()
        self.inapplicable_since: dict[Intention, float] = {}
        self.applied: set[Intention] = set()  # intentions that have applied under the current plan
        self.none_since: float | None = None
        self.history: deque[tuple[float, float]] = deque()  # (time, goal mismatch)
        self.plan_version = -1
        self.last_report = -math.inf
        self.reported_version = -1
        self.failures = 0
        self.checks = 0

    def check(self, outcome: StateOutcome, plan: Plan, now: float) -> Failure | None:
        """The first sign of failure on this outcome, or None."""
        if plan.version != self.plan_version:  # a new plan: judge it afresh
            self.plan_version = plan.version
            self.inapplicable_since.clear()
            self.applied.clear()
            self.none_since = None
            self.history.clear()
        found: Failure | None = None
        negative = {k for k, e in outcome.utilities.items() if e.utility < 0.0}
        new_negative = sorted(negative - self.negative, key=lambda k: (k[0], id_key(k[1])))
        self.negative = negative
        if new_negative:
            k = new_negative[0]
            found = Failure(
                "negative-utility", f"({k[0]} {id_key(k[1])}) {outcome.utilities[k].utility:+.3g}"
            )
        for r in outcome.intentions:
            if r.applicable:
                self.applied.add(r.intention)
                self.inapplicable_since.pop(r.intention, None)
            elif r.intention in self.applied and r.activation > self.progress_eps:
                since = self.inapplicable_since.setdefault(r.intention, now)
                if found is None and now - since >= self.inapplicable_for:
                    found = Failure("inapplicable", f"{r.intention} stopped applying {now - since:.2f} s ago")
        if outcome.intentions and not any(r.applicable for r in outcome.intentions):
            if self.none_since is None:
                self.none_since = now
            if found is None and now - self.none_since >= self.inapplicable_for:
                found = Failure(
                    "inapplicable", f"no intention of the plan applies, for {now - self.none_since:.2f} s"
                )
        else:
            self.none_since = None
        state = outcome.beliefs.state if outcome.beliefs is not None else None
        pending = pending_goals(state, outcome.utilities) if state is not None else []
        if plan.intentions and pending and state is not None:
            # how far the pending goals are from held: their summed mismatch should fall
            gap = sum(1.0 - state.veracity(g.key) for g in pending)
            self.history.append((now, gap))
            while self.history and now - self.history[0][0] > self.progress_window:
                self.history.popleft()
            first_t, first = self.history[0]
            if (
                found is None
                and now - first_t >= self.progress_window * 0.9
                and first - gap < self.progress_eps
            ):
                found = Failure(
                    "no-progress", f"goal mismatch {first:.3f} -> {gap:.3f} in {now - first_t:.1f} s"
                )
        else:
            self.history.clear()
        if found is None and not plan.intentions and outcome.goals and plan.version > 0:
            g = outcome.goals[0].key
            found = Failure("no-plan", f"goal ({g[0]} {id_key(g[1])}) pending and no intentions")
        return found

    def step(self, now: float) -> Failure | None:
        outcome = self.board.outcome
        if outcome is None or outcome.stale or outcome.waiting:
            return None
        plan = self.board.plan
        self.checks += 1
        failure = self.check(outcome, plan, now)
        if failure is None:
            return None
        if plan.version == self.reported_version and now - self.last_report < self.cooldown:
            return failure
        self.reported_version = plan.version
        self.last_report = now
        self.failures += 1
        self.out.event("plan-failing", failure.text(), {"plan_version": float(plan.version)})
        self.out.trace(
            "monitor", self.checks, [("failure", failure.kind, (), {"plan_version": float(plan.version)})]
        )
        self.request_plan(failure.text())
        return failure


class MotionLevel:
    """Motion planning: a new intention set from the newest percepts, on its own thread."""

    name = "motion"

    def __init__(
        self,
        planner: Planner,
        interpreter: Interpreter,
        board: Board,
        out: Outputs,
        planner_name: str = "planner",
        fallback: Planner | None = goal_planner,
    ) -> None:
        self.planner = planner
        self.interpreter = interpreter  # its own compiled copy: never shared with the control loop
        self.board = board
        self.out = out
        self.planner_name = planner_name
        self.fallback = fallback
        self.reason = "periodic"
        self.runs = 0
        self.failures = 0
        self.trajectory_errors = 0
        self.discarded = 0  # plans made from percepts or knowledge replaced while planning
        self.last_ms = 0.0
        self.max_ms = 0.0

    def request(self, reason: str) -> None:
        """Ask for a plan on the next run (the daemon also wakes the loop)."""
        self.reason = reason

    def focus(self) -> frozenset[InstanceKey] | None:
        """The first goal of the task agenda still pending, or None (plan for every pending goal)."""
        agenda, outcome = self.board.task_goals, self.board.outcome
        if not agenda or outcome is None or outcome.beliefs is None:
            return None
        pending = {g.key for g in pending_goals(outcome.beliefs.state, outcome.utilities)}
        for key in agenda:
            if key in pending:
                return frozenset((key,))
        return None

    def step(self, now: float, clock: Callable[[], float]) -> Plan | None:
        board = self.board
        with board.lock:
            beliefs = board.beliefs
            ledger = board.ledger.copy()
            interp = self.interpreter  # the knowledge this plan is made with
            generation = board.generation
        if beliefs is None:
            return None
        reason, self.reason = self.reason, "periodic"
        focus = self.focus()
        source = self.planner_name
        t0 = clock()
        try:
            if focus is None:
                intentions = self.planner(beliefs.sample.entities, interp, ledger)
            else:
                intentions = self.planner(beliefs.sample.entities, interp, ledger, goals=focus)
            interp.execution.check(intentions)
        except Exception as exc:  # a planner's failure: say so and fall back
            self.failures += 1
            self.out.event("planner-error", f"{source}: {type(exc).__name__}: {exc}", {})
            if self.fallback is None:
                return None
            intentions = self.fallback(beliefs.sample.entities, interp, ledger, focus)
            source = "fallback"
        ms = (clock() - t0) * 1000.0
        self.runs += 1
        self.last_ms = ms
        self.max_ms = max(self.max_ms, ms)
        old = board.plan
        if focus is not None:
            reason = f"{reason}; for {' '.join(f'({k[0]} {id_key(k[1])})' for k in sorted(focus, key=str))}"
        if (
            tuple(intentions) == old.intentions
            and old.version > 0
            and not old.hold
            and (old.epoch, old.generation) == (beliefs.epoch, generation)
        ):
            return old  # the same plan: keep its version, so monitoring keeps judging it
        plan = board.set_plan(
            intentions, source, reason, clock(), ms, epoch=beliefs.epoch, generation=generation
        )
        if plan is None:  # the percepts restarted or the knowledge changed while planning
            self.discarded += 1
            self.request("the percepts restarted or the knowledge changed while planning")
            return None
        items: list[Item] = [
            ("plan-step", i.skill, i.args, {"index": float(n)}) for n, i in enumerate(plan.intentions)
        ]
        items.append(
            (
                "plan",
                source,
                (),
                {"version": float(plan.version), "plan_ms": ms, "percept_seq": float(beliefs.sample.seq)},
            )
        )
        self.out.trace("plans", plan.version, items)
        text = " ".join(str(i) for i in plan.intentions) or "(no intentions)"
        self.out.event("new-plan", f"plan {plan.version} by {source} ({reason}): {text}", {"plan_ms": ms})
        self._trajectory(interp, plan, beliefs, ledger, focus)
        return plan

    def _trajectory(
        self,
        interp: Interpreter,
        plan: Plan,
        beliefs: Beliefs,
        ledger: Ledger,
        focus: Collection[InstanceKey] | None,
    ) -> None:
        """Publish what the new plan predicts (``trace/trajectory``): one more simulation of it, with
        the knowledge and the ledger it was planned with, once per new plan."""
        try:
            percepts = beliefs.sample.entities
            traj = simulate(interp, percepts, plan.intentions, DEFAULT_HORIZON, ledger, until=focus)
        except Exception as exc:  # the plan stands; only its picture is missing
            self.trajectory_errors += 1
            self.out.event("trajectory-error", f"plan {plan.version}: {type(exc).__name__}: {exc}", {})
            return
        self.out.trace("trajectory", plan.version, trajectory_items(traj, plan.version, beliefs.sample.seq))


TaskPlanner = Callable[[Sequence[Entity], Interpreter, Ledger], list[InstanceKey]]
"""``agenda(percepts, interpreter, ledger) -> goal instances``: what the task level calls."""


def goal_agenda(percepts: Sequence[Entity], interpreter: Interpreter, ledger: Ledger) -> list[InstanceKey]:
    """The fallback task planner: the pending goals, in order."""
    state = interpreter.infer(percepts)
    entries, _ = interpreter.utilities.run(state, ledger)
    return [g.key for g in pending_goals(state, entries)]


class TaskLevel:
    """Task planning: which goals to pursue, on demand or at a slow rate."""

    name = "task"

    def __init__(self, planner: TaskPlanner, interpreter: Interpreter, board: Board, out: Outputs) -> None:
        self.planner = planner
        self.interpreter = interpreter
        self.board = board
        self.out = out
        self.runs = 0

    def step(self, now: float) -> tuple[InstanceKey, ...] | None:
        with self.board.lock:
            beliefs = self.board.beliefs
            ledger = self.board.ledger.copy()
            interp = self.interpreter
        if beliefs is None:
            return None
        agenda = tuple(self.planner(beliefs.sample.entities, interp, ledger))
        self.runs += 1
        if agenda != self.board.task_goals:
            self.board.task_goals = agenda
            self.out.trace("tasks", self.runs, [("goal", k[0], _args(k[1]), {}) for k in agenda])
        return agenda
