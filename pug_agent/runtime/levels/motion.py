"""Motion planning: a new intention set from the newest percepts, on its own thread.

The level calls a :class:`Planner` (:mod:`pug_agent.runtime.planners` adapts ``pug_agent.planning``'s);
when it fails, the fallback :func:`goal_planner` (the skills that target each pending goal) stands in.
Each new plan is simulated once more, with the knowledge and the ledger it was planned with, for what
it predicts (its trajectory, put on the board as the :class:`~pug_agent.runtime.board.PlanPath` that
reactive execution follows); so is a plan another level installed (a task plan's segment).

While a segment of the task plan is executed, the level does not plan on its periodic runs: the
segment's plan stands until monitoring or reactive execution asks for a new one, which is then planned
for the segment's goal alone.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass
from typing import Protocol

from pug_agent import skills
from pug_agent.cycle import Interpreter
from pug_agent.inference import InstanceKey
from pug_agent.knowledge import KnowledgeBase
from pug_agent.memory import Entity, id_key
from pug_agent.motives import Ledger
from pug_agent.runtime.board import Beliefs, Board, Plan, PlanPath, pending_goals
from pug_agent.simulation import DEFAULT_HORIZON, Trajectory, simulate
from pug_agent.skills import Intention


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


@dataclass(frozen=True)
class MotionReport:
    """What one run of the motion level did.

    ``plan`` is the plan in force after it (None: no beliefs yet, or the plan made was discarded);
    ``new`` whether it installed that plan now; ``errors`` the planner's failures (``TYPE: MESSAGE``),
    when the fallback stood in; ``trajectory`` what the plan predicts from the beliefs it was made from
    (simulated for a new plan, for a plan kept after a request, and for a plan another level
    installed), or ``trajectory_error`` why it could not be simulated; ``searched`` whether the
    planner ran.
    """

    plan: Plan | None
    new: bool = False
    source: str = ""
    reason: str = ""
    ms: float = 0.0
    beliefs: Beliefs | None = None
    errors: tuple[str, ...] = ()
    discarded: bool = False
    trajectory: Trajectory | None = None
    trajectory_error: str = ""
    searched: bool = True


class MotionLevel:
    """Ask the planner for a new intention set from the newest beliefs, and install it."""

    name = "motion"

    def __init__(
        self,
        planner: Planner,
        interpreter: Interpreter,
        board: Board,
        planner_name: str = "planner",
        fallback: Planner | None = goal_planner,
    ) -> None:
        self.planner = planner
        self.interpreter = interpreter  # its own compiled copy: never shared with the control loop
        self.board = board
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
        """The goal of the task plan's segment under way, or None (plan for every pending goal)."""
        agenda = self.board.agenda
        seg = None if agenda is None else agenda.current
        return None if seg is None else frozenset((seg.goal,))

    def step(self, now: float, clock: Callable[[], float]) -> MotionReport:
        board = self.board
        with board.lock:
            beliefs = board.beliefs
            ledger = board.ledger.copy()
            interp = self.interpreter  # the knowledge this plan is made with
            generation = board.generation
            plan, path = board.plan, board.path
        if beliefs is None:
            return MotionReport(None)
        reason, self.reason = self.reason, "periodic"
        focus = self.focus()
        if focus is not None and reason == "periodic":  # a segment of the task plan is under way
            if plan.hold or (path is not None and path.plan_version == plan.version) or plan.version == 0:
                return MotionReport(plan, False, beliefs=beliefs, searched=False)
            traj, why = self._path(interp, plan, beliefs, ledger, focus)
            return MotionReport(
                plan, False, plan.source, plan.reason, 0.0, beliefs, (), False, traj, why, False
            )
        source = self.planner_name
        errors: tuple[str, ...] = ()
        t0 = clock()
        try:
            if focus is None:
                intentions = self.planner(beliefs.sample.entities, interp, ledger)
            else:
                intentions = self.planner(beliefs.sample.entities, interp, ledger, goals=focus)
            interp.execution.check(intentions)
        except Exception as exc:  # a planner's failure: say so and fall back
            self.failures += 1
            errors = (f"{source}: {type(exc).__name__}: {exc}",)
            if self.fallback is None:
                return MotionReport(None, source=source, beliefs=beliefs, errors=errors)
            intentions = self.fallback(beliefs.sample.entities, interp, ledger, focus)
            source = "fallback"
        ms = (clock() - t0) * 1000.0
        self.runs += 1
        self.last_ms = ms
        self.max_ms = max(self.max_ms, ms)
        if focus is not None:
            reason = f"{reason}; for {' '.join(f'({k[0]} {id_key(k[1])})' for k in sorted(focus, key=str))}"
        installed, new = board.offer(
            intentions, source, reason, clock(), ms, epoch=beliefs.epoch, generation=generation
        )
        if installed is None:  # the percepts restarted or the knowledge changed while planning
            self.discarded += 1
            self.request("the percepts restarted or the knowledge changed while planning")
            return MotionReport(None, False, source, reason, ms, beliefs, errors, discarded=True)
        if (
            not new
            and reason.startswith("periodic")
            and path is not None
            and path.plan_version == installed.version
        ):
            # the same plan: it keeps its version (monitoring keeps judging it) and its path
            return MotionReport(installed, False, source, reason, ms, beliefs, errors)
        # a new plan, or the same one asked for again (after a failure): its path from here
        trajectory, why = self._path(interp, installed, beliefs, ledger, focus)
        return MotionReport(installed, new, source, reason, ms, beliefs, errors, False, trajectory, why)

    def _path(
        self,
        interp: Interpreter,
        plan: Plan,
        beliefs: Beliefs,
        ledger: Ledger,
        focus: Collection[InstanceKey] | None,
    ) -> tuple[Trajectory | None, str]:
        """What ``plan`` predicts from ``beliefs``: one more simulation of it, with the knowledge and the
        ledger it was planned with, put on the board as its path; (None, why) when that fails (the plan
        stands; only its path is missing)."""
        try:
            percepts = beliefs.sample.entities
            traj = simulate(interp, percepts, plan.intentions, DEFAULT_HORIZON, ledger, until=focus)
        except Exception as exc:  # the plan stands; the report says why its trajectory is missing
            self.trajectory_errors += 1
            return None, f"plan {plan.version}: {type(exc).__name__}: {exc}"
        frames = (*(tuple(s.percepts) for s in traj.steps), tuple(traj.final_percepts))
        path = PlanPath(plan.version, beliefs.epoch, beliefs.sample.stamp, beliefs.sample.seq, frames)
        with self.board.lock:
            if self.board.plan.version == plan.version:
                self.board.path = path
        return traj, ""
