"""What the cascade's levels share: the :class:`Board`, and the values on it.

Each level reads a consistent snapshot of the board under its lock and writes its result back in one
assignment, so a slow planner never holds anything the control loop needs.  The values are frozen:

* :class:`PerceptSample`, one decoded percept message, and :class:`Beliefs` inferred from it (the belief
  level's result);
* :class:`Plan`, the intentions the state level executes (the motion level's result);
* :class:`StateOutcome`, what one state cycle computed, predicted and sent (the state level's
  result, read by reactive execution, monitoring and the planners);
* :class:`PlanPath`, the percepts the plan predicts step by step (its simulated trajectory, the
  motion level's), which reactive execution follows;
* the ledger of paid (confirmed) achievements, and the :class:`Agenda`: the task plan being
  executed, segment by segment (the task level's result).

Two things replace a plan without the planner:

* a *restart* of the percepts (they resume after an outage, their publisher changed, their stamps
  jumped; :mod:`pug_agent.runtime.restarts`): :meth:`Board.restart` raises the ``epoch`` and the plan
  becomes a *hold* plan, so the state level sends zero controls until a plan made from percepts of the
  new epoch is installed; a plan computed from older percepts is refused by :meth:`Board.set_plan`;
* a reload of the knowledge (:meth:`Board.swap`): the levels' interpreters are replaced under the
  board's lock, between their steps; the current plan is kept if the new knowledge accepts it, else
  held, and a plan computed with the old knowledge is refused.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

from pug_agent.cycle import Interpreter
from pug_agent.errors import PugError
from pug_agent.inference import BeliefState, InstanceKey
from pug_agent.memory import Entity, id_key
from pug_agent.motives import Ledger, UtilityEntry, goals
from pug_agent.pid import Memory
from pug_agent.skills import Controls, Intention, IntentionResult

# one item of a trace message (pug_agent.runtime.trace, docs/topics.md): kind, name, args, values
Value = float | str
Item = tuple[str, str, tuple[str, ...], dict[str, Value]]


@dataclass(frozen=True)
class PerceptSample:
    """One decoded percept message and when it arrived (seconds on the agent's clock)."""

    entities: list[Entity]
    seq: int
    stamp: float  # the sender's timestamp, as sent
    received: float
    source: str = ""  # the publisher's id when the transport tells it ("" otherwise)


@dataclass(frozen=True)
class Beliefs:
    """What the belief level inferred from one sample: the ``count``-th beliefs since start."""

    sample: PerceptSample
    state: BeliefState
    inferred: float  # seconds on the agent's clock
    epoch: int = 0  # the board's epoch when they were inferred
    interpreter: Interpreter | None = field(default=None, compare=False, repr=False)  # inferred by
    count: int = 0
    restart: str = ""  # why this sample started a new epoch ("" when it did not)


@dataclass(frozen=True)
class Plan:
    intentions: tuple[Intention, ...]
    version: int
    source: str  # "initial", "planner", "fallback", ...
    reason: str
    made: float  # seconds on the agent's clock
    plan_ms: float = 0.0
    epoch: int = 0  # of the percepts it was made from
    generation: int = 0  # of the knowledge it was made (or accepted) with
    hold: bool = False  # a placeholder: zero controls until the planner replaces it
    lasts: float = math.inf  # a provisional plan: seconds it may drive from its first cycle on


def initial_plan() -> Plan:
    return Plan((), 0, "initial", "no plan yet", 0.0, hold=True)


@dataclass(frozen=True)
class StateOutcome:
    """What one state-processing cycle computed and sent.

    ``note`` is the control's note: "" for the cycle's own controls, ``stale-percepts`` (the percepts
    are older than the limit, ``age`` seconds), ``awaiting-plan`` (a hold plan, or one made before a
    restart).  ``zeroed`` names the controls that were not finite and were sent as 0.
    """

    beliefs: Beliefs | None
    plan_version: int
    utilities: dict[InstanceKey, UtilityEntry]
    goals: list[UtilityEntry]
    intentions: list[IntentionResult]
    controls: Controls
    stale: bool
    at: float
    waiting: bool = False  # a hold plan, or one made before a restart: zero controls
    note: str = ""
    cycle: int = 0  # state cycles on a plan so far
    plan: Plan | None = field(default=None, compare=False)
    age: float = math.inf  # of the percepts, seconds
    stale_after: float = math.inf  # the limit of that age
    zeroed: tuple[tuple[str, float], ...] = ()  # (attribute, value) of non-finite controls sent as 0
    # the percepts the processes predict one agent cycle later, under the controls sent
    prediction: tuple[Entity, ...] = field(default=(), compare=False)
    achieved: tuple[InstanceKey, ...] = ()  # achievements confirmed (paid) on this cycle
    confirming: tuple[InstanceKey, ...] = ()  # achievements that would pay, not confirmed yet


@dataclass(frozen=True)
class PlanPath:
    """What a plan predicts: the percepts of each simulated step (``frames[0]`` the percepts it was
    made from, taken at ``stamp`` on the sender's clock, sample ``seq``), one agent cycle apart."""

    plan_version: int
    epoch: int
    stamp: float
    seq: int
    frames: tuple[tuple[Entity, ...], ...]


@dataclass(frozen=True)
class Segment:
    """One motion plan of a task plan: its intentions, pursued until ``goal`` is reached."""

    goal: InstanceKey
    intentions: tuple[Intention, ...]
    utility: float = 0.0  # what the task planner's simulation of it gave
    steps: int = 0
    why: tuple[Item, ...] = ()  # what decided it, as trace items (its risk figure, its stages)


@dataclass(frozen=True)
class Agenda:
    """The task plan being executed: ``segments`` in order, ``index`` the one under way."""

    segments: tuple[Segment, ...]
    index: int = 0
    version: int = 0
    epoch: int = 0
    generation: int = 0
    source: str = ""

    @property
    def current(self) -> Segment | None:
        return self.segments[self.index] if 0 <= self.index < len(self.segments) else None

    @property
    def goals(self) -> tuple[InstanceKey, ...]:
        return tuple(s.goal for s in self.segments)


def paid(ledger: Ledger, key: InstanceKey) -> bool:
    """Has an achievement motive paid for the instance ``key``?"""
    return any(k == key for _, k in ledger.paid)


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


@dataclass
class Board:
    """What the levels share.  Readers take a snapshot; writers replace whole values."""

    beliefs: Beliefs | None = None
    plan: Plan = field(default_factory=initial_plan)
    ledger: Ledger = field(default_factory=Ledger)
    memory: Memory = field(default_factory=dict)  # what PID skills' intentions carry (pug_agent.pid)
    outcome: StateOutcome | None = None
    agenda: Agenda | None = None  # the task plan being executed, when the task level made one
    path: PlanPath | None = None  # what the plan predicts, once simulated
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
        lasts: float = math.inf,
        hold: bool = False,
    ) -> Plan | None:
        """Install a plan (``hold``: zero controls instead, for ``reason``; ``lasts``: a provisional
        plan, executed that many seconds from its first cycle on); None (nothing installed) when it was
        made from percepts of another ``epoch`` or with knowledge of another ``generation`` than the
        board's now."""
        with self.lock:
            if (epoch is not None and epoch != self.epoch) or (
                generation is not None and generation != self.generation
            ):
                return None
            return self._install(intentions, source, reason, now, ms, hold, lasts)

    def _install(
        self,
        intentions: Sequence[Intention],
        source: str,
        reason: str,
        now: float,
        ms: float,
        hold: bool = False,
        lasts: float = math.inf,
    ) -> Plan:
        v, epoch, gen = self.plan.version + 1, self.epoch, self.generation
        plan = Plan(tuple(intentions), v, source, reason, now, ms, epoch, gen, hold, lasts)
        self.plan = plan
        return plan

    def offer(
        self,
        intentions: Sequence[Intention],
        source: str,
        reason: str,
        now: float,
        ms: float,
        *,
        epoch: int,
        generation: int,
    ) -> tuple[Plan | None, bool]:
        """Install a plan unless it is the one in force (the same intentions, epoch and knowledge, not
        a hold plan nor a provisional one, which the same intentions replace), which keeps its version
        so that monitoring keeps judging it.  (the plan in force, whether it is new); (None, False)
        when refused as :meth:`set_plan` refuses."""
        with self.lock:
            old = self.plan
            if (epoch, generation) != (self.epoch, self.generation):
                return None, False
            if (
                tuple(intentions) == old.intentions
                and old.version > 0
                and not old.hold
                and math.isinf(old.lasts)
                and (old.epoch, old.generation) == (epoch, generation)
            ):
                return old, False
            return self._install(intentions, source, reason, now, ms), True

    def restart(self, reason: str, now: float) -> Plan:
        """The percepts restarted: a new epoch, the plan dropped for a hold plan, no task agenda."""
        with self.lock:
            self.epoch += 1
            self.agenda = None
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
            self.agenda = None  # made with the old knowledge: the task level plans again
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
