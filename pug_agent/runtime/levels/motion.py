"""Motion planning: a new intention set from the newest percepts, on its own thread.

The level calls a :class:`Planner` (:mod:`pug_agent.runtime.planners` adapts ``pug_agent.planning``'s);
when it fails, the fallback :func:`goal_planner` (the skills that target each pending goal) stands in.
Each new plan is simulated once more, with the knowledge and the ledger it was planned with, for what
it predicts (its trajectory, put on the board as the :class:`~pug_agent.runtime.board.PlanPath` that
reactive execution follows); so is a plan another level installed (a task plan's segment).

While a segment of the task plan is executed, the level plans for the segment's goal alone, so the
segment's plan is refined, never replaced by a plan for other goals.  The plan in force is one more
candidate of every search: it stays when it scores better from here than the plan found (utility,
then fewer steps), and when the plan found is empty while a goal is still to be confirmed (one reading
showed it reached: the achievement is not paid yet, docs/semantics.md, "Achievements, live").  When
reactive execution asks (the world diverged from what was predicted: :attr:`MotionLevel.recheck`),
the plan in force is first simulated from the newest percepts: if it still reaches its goals without
negative utility from there, it stays, with that new path, and nothing is searched.

Two rules keep a plan from driving the robot where its planner would not have:

* **A provisional plan** (:meth:`MotionLevel.provisional`): while the board holds for want of a plan
  (the first percepts, a restart, a reload that refused the plan; not after a refusal below), the
  fallback's intentions are installed at once, so the robot acts on its first percepts.  When mental
  simulation predicts them free of negative utility for :data:`FALLBACK_SECONDS`, they drive that
  long; when it predicts trouble, one cycle only: a plan searched from the first percepts fits only
  near where they were taken (Figure 1's, made at the start, runs into O1 once the robot has driven two
  cycles straight at it), so the robot takes its first step and holds until the searched plan comes.
* **A plan checked against the newest percepts**: the robot has moved while the planner thought, so a
  plan made from older percepts is simulated again from the newest ones; if it then predicts negative
  utility for an instance its own prediction did not (the robot now too close to an obstacle it would
  have passed), it is not installed: the robot holds and planning runs again at once, from there.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from pug_agent import skills
from pug_agent.cycle import Interpreter
from pug_agent.inference import InstanceKey
from pug_agent.knowledge import KnowledgeBase
from pug_agent.memory import Entity, id_key
from pug_agent.motives import Ledger
from pug_agent.pid import Memory
from pug_agent.runtime.board import Beliefs, Board, Item, Plan, PlanPath, paid, pending_goals
from pug_agent.simulation import DEFAULT_HORIZON, Trajectory, simulate
from pug_agent.skills import Intention

log = logging.getLogger("pug.agent")

FALLBACK_SECONDS = 2.0  # how far ahead a provisional plan is checked (the motion planner's budget)
NEAR_TROUBLE_CYCLES = 1  # how long a provisional plan drives when it is predicted to run into trouble
PROVISIONAL_AFTER = ("initial", "restart", "reload")  # the holds a provisional plan may end


@dataclass(frozen=True)
class Planned:
    """A planner's intentions with what decided them, for the live trace: ``why``, trace items
    (``risk``: the sampled utilities' measure; ``stage``: a part of a composite intention along the
    plan's simulation; docs/topics.md).  A planner may return this or a plain list."""

    intentions: tuple[Intention, ...]
    why: tuple[Item, ...] = ()


class Planner(Protocol):
    """``plan(percepts, interpreter, ledger, goals=None, *, memory=None) -> intentions``: what the
    motion level calls (the intentions, or them :class:`Planned` with what decided them).

    ``goals``, when given, are the goal instances to plan for now (the task level's agenda); None
    means every outstanding goal.  ``memory`` is what the intentions of PID skills under way carry
    (:mod:`pug_agent.pid`), given only when there is some: a planner for knowledge without PID
    skills needs no such parameter.
    """

    def __call__(
        self,
        percepts: Sequence[Entity],
        interpreter: Interpreter,
        ledger: Ledger,
        goals: Collection[InstanceKey] | None = None,
        *,
        memory: Memory | None = None,
    ) -> list[Intention] | Planned: ...


def intentions_of(got: list[Intention] | Planned) -> list[Intention]:
    return list(got.intentions) if isinstance(got, Planned) else got


def memory_kw(memory: Memory) -> dict[str, Any]:
    """The ``memory`` keyword of a planner's call: only when there is some (see :class:`Planner`)."""
    return {"memory": memory} if memory else {}


def intentions_for(kb: KnowledgeBase, key: InstanceKey) -> list[Intention]:
    """The skills whose ``:target`` matches an instance, with arguments bound from its id."""
    return skills.intentions_for(kb.skills, key, predicate="same")


def goal_planner(
    percepts: Sequence[Entity],
    interpreter: Interpreter,
    ledger: Ledger,
    goals: Collection[InstanceKey] | None = None,
    *,
    memory: Memory | None = None,
) -> list[Intention]:
    """The fallback planner: for each pending goal (of ``goals``), the skills that target it (which
    skills those are does not depend on ``memory``)."""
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
    kept: bool = False  # asked again after a divergence, the plan in force still works from here
    refused: str = ""  # why the plan made was not installed (the robot holds): see the module
    why: tuple[Item, ...] = ()  # what decided the plan, as the planner said (Planned)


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
        refine: bool = True,
    ) -> None:
        self.planner = planner
        self.interpreter = interpreter  # its own compiled copy: never shared with the control loop
        self.board = board
        self.planner_name = planner_name
        self.fallback = fallback
        self.reason = "periodic"
        self.recheck = False  # the next run first checks whether the plan in force still works
        self.refine = refine  # periodic runs during a segment search too (a plan found must do better)
        self.kept = 0
        self.runs = 0
        self.failures = 0
        self.trajectory_errors = 0
        self.discarded = 0  # plans made from percepts or knowledge replaced while planning
        self.refused = 0  # plans that predicted trouble from the newest percepts
        self.provisional_plans = 0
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
            memory = board.memory  # replaced, never changed in place, by the state level
        if beliefs is None:
            return MotionReport(None)
        reason, self.reason = self.reason, "periodic"
        recheck, self.recheck = self.recheck, False
        focus = self.focus()
        current = (
            bool(plan.intentions)
            and not plan.hold
            and math.isinf(plan.lasts)  # a provisional plan is replaced, even by the same intentions
            and (plan.epoch, plan.generation)
            == (
                beliefs.epoch,
                generation,
            )
        )  # a plan in force that a new one can be compared with
        here: Simulated | None = None  # the plan in force, simulated from the newest percepts
        if recheck and current:
            here = self._simulate(interp, plan.intentions, beliefs, ledger, focus, memory)
            if here.works:
                self.kept += 1
                self._set_path(plan, beliefs, here)
                return MotionReport(
                    plan,
                    False,
                    plan.source,
                    f"{reason}; it still works from here",
                    0.0,
                    beliefs,
                    (),
                    False,
                    here.trajectory,
                    "",
                    False,
                    kept=True,
                )
        provisional = not math.isinf(plan.lasts)  # the fallback standing in: always searched over
        if focus is not None and reason == "periodic" and not provisional:  # a segment under way
            pathless = (
                not plan.hold and plan.version > 0 and (path is None or path.plan_version != plan.version)
            )
            if not pathless and (self.refine and current):
                pass  # a periodic search for the segment's goal, which must beat the segment's plan
            elif not pathless:
                return MotionReport(plan, False, beliefs=beliefs, searched=False)
        if focus is not None and reason == "periodic" and not provisional and pathless:
            here = self._simulate(interp, plan.intentions, beliefs, ledger, focus, memory)
            self._set_path(plan, beliefs, here)
            return MotionReport(
                plan,
                False,
                plan.source,
                plan.reason,
                0.0,
                beliefs,
                (),
                False,
                here.trajectory,
                here.error,
                False,
            )
        source = self.planner_name
        errors: tuple[str, ...] = ()
        t0 = clock()
        decided: tuple[Item, ...] = ()
        try:
            kw = memory_kw(memory)
            if focus is None:
                got = self.planner(beliefs.sample.entities, interp, ledger, **kw)
            else:
                got = self.planner(beliefs.sample.entities, interp, ledger, goals=focus, **kw)
            intentions = intentions_of(got)
            decided = got.why if isinstance(got, Planned) else ()
            interp.execution.check(intentions)
        except Exception as exc:  # a planner's failure: say so and fall back
            self.failures += 1
            errors = (f"{source}: {type(exc).__name__}: {exc}",)
            if self.fallback is None:
                return MotionReport(None, source=source, beliefs=beliefs, errors=errors)
            intentions = intentions_of(self.fallback(beliefs.sample.entities, interp, ledger, focus))
            source = "fallback"
        ms = (clock() - t0) * 1000.0
        self.runs += 1
        self.last_ms = ms
        self.max_ms = max(self.max_ms, ms)
        if focus is not None:
            reason = f"{reason}; for {' '.join(f'({k[0]} {id_key(k[1])})' for k in sorted(focus, key=str))}"
        same = current and tuple(intentions) == plan.intentions
        if same and reason.startswith("periodic") and path is not None and path.plan_version == plan.version:
            # the same plan: it keeps its version (monitoring keeps judging it) and its path
            return MotionReport(plan, False, source, reason, ms, beliefs, errors)
        unconfirmed = self.unconfirmed(ledger, focus)
        if current and not intentions and unconfirmed:
            # the planner saw the goal reached in one reading; it is not paid until confirmed: go on
            self.kept += 1
            why = f"{reason}; nothing planned, but {unconfirmed} is not confirmed yet"
            return MotionReport(plan, False, plan.source, why, ms, beliefs, errors, kept=True)
        found = (
            here
            if same and here is not None
            else self._simulate(interp, tuple(intentions), beliefs, ledger, focus, memory)
        )
        if current and not same:
            # the plan in force is one more candidate: it stays only if it does better from here
            here = here or self._simulate(interp, plan.intentions, beliefs, ledger, focus, memory)
            if here.trajectory is not None and (found.trajectory is None or here.score > found.score):
                self.kept += 1
                self._set_path(plan, beliefs, here)
                why = f"{reason}; the plan found ({' '.join(map(str, intentions)) or 'none'}) does no better"
                return MotionReport(
                    plan,
                    False,
                    plan.source,
                    why,
                    ms,
                    beliefs,
                    errors,
                    False,
                    here.trajectory,
                    "",
                    True,
                    kept=True,
                )
        trouble = self._trouble(interp, intentions, beliefs, found.trajectory, focus)
        if trouble:
            held = board.set_plan(
                (), "refused", trouble, clock(), ms, epoch=beliefs.epoch, generation=generation, hold=True
            )
            if held is not None:
                self.refused += 1
                self.request(f"plan refused: {trouble}")
                return MotionReport(held, True, source, reason, ms, beliefs, errors, refused=trouble)
        installed, new = board.offer(
            intentions, source, reason, clock(), ms, epoch=beliefs.epoch, generation=generation
        )
        if installed is None:  # the percepts restarted or the knowledge changed while planning
            self.discarded += 1
            self.request("the percepts restarted or the knowledge changed while planning")
            return MotionReport(None, False, source, reason, ms, beliefs, errors, discarded=True)
        # a new plan, or the same one asked for again (after a failure): its path from here
        self._set_path(installed, beliefs, found)
        return MotionReport(
            installed, new, source, reason, ms, beliefs, errors, False, found.trajectory, found.error,
            why=decided,
        )  # fmt: skip

    def _trouble(
        self,
        interp: Interpreter,
        intentions: Sequence[Intention],
        beliefs: Beliefs,
        own: Trajectory | None,
        focus: Collection[InstanceKey] | None,
    ) -> str:
        """Why a plan made from ``beliefs`` must not be installed now ("" if it may): simulated from
        the newest percepts (when newer, of the same epoch), it predicts negative utility for an
        instance its own prediction ``own`` did not."""
        with self.board.lock:
            newest, ledger, memory = self.board.beliefs, self.board.ledger.copy(), self.board.memory
        if own is None or newest is None or newest.epoch != beliefs.epoch:
            return ""
        if newest.sample.seq == beliefs.sample.seq:
            return ""
        try:
            percepts = newest.sample.entities
            now = simulate(interp, percepts, intentions, DEFAULT_HORIZON, ledger, until=focus, memory=memory)
        except Exception as exc:  # the check cannot be made: the plan stands, as it did before
            self.trajectory_errors += 1
            log.warning("a plan not checked against the newest percepts: %s: %s", type(exc).__name__, exc)
            return ""
        new = sorted(set(now.first_negative()) - set(own.first_negative()), key=str)
        if not new:
            return ""
        k = new[0]
        step = now.first_negative()[k]
        return (
            f"from the newest percepts ({newest.sample.seq}, not {beliefs.sample.seq}) it predicts negative "
            f"utility for ({k[0]} {id_key(k[1])}) at step {step}"
        )

    def provisional(self, now: float, cycle: float, interpreter: Interpreter) -> MotionReport:
        """While the board holds: the fallback's intentions at once, as a provisional plan.  Simulated
        :data:`FALLBACK_SECONDS` ahead (in cycles of ``cycle`` seconds): free of negative utility, it
        lasts that long (or until the searched plan, when the goals are reached in simulation);
        predicted to run into negative utility, it lasts :data:`NEAR_TROUBLE_CYCLES` (none when the
        trouble is that near).  Its time counts from its first state cycle.  ``interpreter``: the
        caller's (it runs on the belief thread)."""
        board = self.board
        with board.lock:
            beliefs, plan = board.beliefs, board.plan
            ledger, generation = board.ledger.copy(), board.generation
        if beliefs is None or not plan.hold or plan.source not in PROVISIONAL_AFTER or self.fallback is None:
            return MotionReport(None)  # (never after a refusal: the robot holds where it is)
        focus = self.focus()
        intentions = intentions_of(self.fallback(beliefs.sample.entities, interpreter, ledger, focus))
        if not intentions:
            return MotionReport(None)
        horizon = max(1, min(DEFAULT_HORIZON, round(FALLBACK_SECONDS / cycle)))
        percepts = beliefs.sample.entities
        traj = simulate(interpreter, percepts, intentions, horizon, ledger, until=focus)
        trouble = min(traj.first_negative().values(), default=None)
        if trouble is not None:  # one cycle, if that leaves one more before the trouble; else none
            cycles = NEAR_TROUBLE_CYCLES if trouble > NEAR_TROUBLE_CYCLES else 0
            why = f"negative utility predicted at cycle {trouble}"
        elif traj.stopped == "goals":
            cycles, why = -1, "goals reached in simulation"
        else:
            cycles, why = len(traj.steps), f"nothing predicted for {len(traj.steps)} cycles"
        if cycles == 0:  # trouble at once: better hold than drive into it
            return MotionReport(None, refused=f"fallback {' '.join(map(str, intentions))}: {why}")
        lasts = math.inf if cycles < 0 else cycles * cycle
        span = "until the searched plan" if cycles < 0 else f"for {cycles} cycle{'s' if cycles > 1 else ''}"
        reason = f"provisional, {span} ({why})"
        epoch = beliefs.epoch
        made = board.set_plan(
            intentions, "fallback", reason, now, 0.0, epoch=epoch, generation=generation, lasts=lasts
        )
        if made is None:
            return MotionReport(None)
        self.provisional_plans += 1
        self._set_path(made, beliefs, Simulated(traj))
        return MotionReport(made, True, "fallback", reason, 0.0, beliefs, trajectory=traj)

    def unconfirmed(self, ledger: Ledger, focus: Collection[InstanceKey] | None) -> str:
        """A goal that the newest percepts may show reached but that has not been paid (confirmed) yet:
        the goal of the segment under way, or an achievement being confirmed ("" when none)."""
        outcome = self.board.outcome
        keys = [g for g in (focus or ()) if not paid(ledger, g)]
        keys += list(outcome.confirming) if outcome is not None else []
        return " ".join(f"({k[0]} {id_key(k[1])})" for k in dict.fromkeys(keys))

    def _simulate(
        self,
        interp: Interpreter,
        intentions: Sequence[Intention],
        beliefs: Beliefs,
        ledger: Ledger,
        focus: Collection[InstanceKey] | None,
        memory: Memory,
    ) -> Simulated:
        """What ``intentions`` predict from ``beliefs``: one more simulation, with the knowledge, the
        ledger and the PID memory they are planned with (a failure says why; the plan stands, only its
        path is missing)."""
        try:
            percepts = beliefs.sample.entities
            traj = simulate(interp, percepts, intentions, DEFAULT_HORIZON, ledger, until=focus, memory=memory)
        except Exception as exc:  # the plan stands; the report says why its trajectory is missing
            self.trajectory_errors += 1
            return Simulated(None, f"{type(exc).__name__}: {exc}")
        return Simulated(traj)

    def _set_path(self, plan: Plan, beliefs: Beliefs, sim: Simulated) -> None:
        """Put what ``plan`` predicts from ``beliefs`` on the board as its path."""
        traj = sim.trajectory
        if traj is None:
            return
        frames = (*(tuple(s.percepts) for s in traj.steps), tuple(traj.final_percepts))
        path = PlanPath(plan.version, beliefs.epoch, beliefs.sample.stamp, beliefs.sample.seq, frames)
        with self.board.lock:
            if self.board.plan.version == plan.version:
                self.board.path = path


@dataclass(frozen=True)
class Simulated:
    """A plan simulated from the newest percepts (``trajectory`` None: the simulation failed)."""

    trajectory: Trajectory | None
    error: str = ""

    @property
    def works(self) -> bool:
        """It reaches its goals without negative utility on any step."""
        t = self.trajectory
        return t is not None and t.stopped == "goals" and not t.first_negative()

    @property
    def score(self) -> tuple[float, int]:
        """As the planners compare plans: utility, then fewer steps."""
        t = self.trajectory
        return (-math.inf, 0) if t is None else (t.total_utility, -len(t.steps))
