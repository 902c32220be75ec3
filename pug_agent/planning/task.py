"""Task planning: depth-first search through sequences of motion plans, guided by utilities.

The paper's highest level.  At a node (a belief state reached in mental
simulation, with its ledger of paid achievements) the planner finds the
outstanding goals, asks the motion planner for a plan toward each one alone,
and simulates it until that goal is paid or the horizon ends.  The children
are tried best first (utility of the simulated segment, then fewer steps):
heuristic depth-first search.  A branch is a *complete* plan when no goal is
outstanding at its end, or when no motion plan can pursue any goal left.  A
branch that reaches ``max_length`` motion plans with goals still outstanding
is not a plan: the search backtracks there, as the paper says, and keeps the
branch only as a *partial* plan (``complete`` False), which counts for nothing
and comes after every complete plan.  The search stops once it has found
``n_plans`` complete plans whose utility is at least ``min_utility``, or when
its budget (seconds, nodes, simulated steps) is spent.  The plans come out
complete ones first, each group best first.

Two small prunings keep the tree finite and useful: a motion plan without
intentions is not a child, and a goal whose segment paid nothing is not tried
again straight after itself (the same plan from the state it left gives the same
result).  Nothing here knows any domain.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from pug_agent.cycle import Interpreter
from pug_agent.inference import InstanceKey
from pug_agent.memory import Entity
from pug_agent.motives import Ledger
from pug_agent.pid import Memory
from pug_agent.planning.motion import MotionParams, default_evaluator, goal_keys, plan_motion
from pug_agent.planning.rollout import Budget, Evaluator, Plan, Rollout
from pug_agent.planning.trace import Candidate, Trace, show_key, show_plan


@dataclass(frozen=True)
class TaskParams:
    max_length: int = 3  # motion plans in one task plan at most
    n_plans: int = 3  # stop after this many plans of high enough utility
    min_utility: float = 0.0  # "high enough"
    max_nodes: int = 200  # motion-planning calls at most
    seconds: float = 20.0
    max_steps: int = 5_000_000
    motion: MotionParams = field(default_factory=MotionParams)

    def __post_init__(self) -> None:
        for name in ("max_length", "n_plans", "max_nodes", "max_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
        if not self.seconds > 0.0:
            raise ValueError(f"seconds must be positive, got {self.seconds}")
        if not math.isfinite(self.min_utility):
            raise ValueError(f"min_utility must be a finite number, got {self.min_utility}")


@dataclass
class Segment:
    """One motion plan of a task plan and what its simulation gave."""

    goal: InstanceKey
    intentions: Plan
    utility: float
    steps: int
    achieved: bool  # the goal was paid by the end of the segment
    final_percepts: Sequence[Entity]
    final_ledger: Ledger
    final_memory: Memory = field(default_factory=dict)  # what PID skills' intentions carry on
    rollout: Rollout | None = None  # its simulation (what its risk figure and stages come from)


@dataclass
class TaskPlan:
    segments: list[Segment]
    complete: bool = True  # False: cut at the length limit with goals still outstanding

    @property
    def reached(self) -> int:
        """How many of its segments paid their goal."""
        return sum(s.achieved for s in self.segments)

    @property
    def utility(self) -> float:
        return sum(s.utility for s in self.segments)

    @property
    def steps(self) -> int:
        return sum(s.steps for s in self.segments)

    @property
    def motion_plans(self) -> list[Plan]:
        return [s.intentions for s in self.segments]

    def describe(self) -> str:
        return " then ".join(f"{show_key(s.goal)} [{show_plan(s.intentions)}]" for s in self.segments)


@dataclass
class _Search:
    found: int = 0
    nodes: int = 0
    cut: int = 0  # branches cut at the length limit
    halted: str = ""


@dataclass
class TaskResult:
    plans: list[TaskPlan]  # best first
    found: int  # plans of high enough utility
    nodes: int
    simulated_steps: int
    seconds: float
    halted: str
    trace: Trace


def plan_task(
    interpreter: Interpreter,
    percepts: Sequence[Entity],
    ledger: Ledger | None = None,
    params: TaskParams | None = None,
    *,
    evaluator: Evaluator | None = None,
    memory: Memory | None = None,
) -> TaskResult:
    """Search sequences of motion plans from ``percepts``; ``memory``: what the intentions of PID
    skills under way carry (the first segment's go on from theirs, each next one's from the last's)."""
    params = params or TaskParams()
    evaluator = evaluator or default_evaluator(interpreter)
    budget = Budget(params.seconds, params.max_steps).start()
    trace = Trace("Task planning: depth-first search through sequences of motion plans")
    complete: list[TaskPlan] = []
    state = _Search()

    def stop() -> bool:
        if state.halted:
            return True
        if state.found >= params.n_plans:
            state.halted = f"found {params.n_plans} plan(s) with utility at least {params.min_utility:g}"
        elif state.nodes >= params.max_nodes:
            state.halted = f"node limit ({params.max_nodes}) reached"
        elif budget.spent():
            state.halted = budget.exhausted
        return bool(state.halted)

    def leaf(prefix: list[Segment], why: str, whole: bool = True) -> None:
        if not prefix:
            return
        plan = TaskPlan(list(prefix), whole)
        complete.append(plan)
        if not whole:
            state.cut += 1
            trace.notes.append(
                f"partial plan ({why}; the search backtracks): {plan.describe()}; utility {plan.utility:+.2f}"
            )
            return
        good = plan.utility >= params.min_utility
        if good:
            state.found += 1
        trace.notes.append(
            f"complete plan ({why}): {plan.describe()}; utility {plan.utility:+.2f}"
            + ("" if good else f" (below {params.min_utility:g})")
        )

    def expand(here: Sequence[Entity], led: Ledger, mem: Memory, prefix: list[Segment]) -> None:
        if stop():
            return
        goals = goal_keys(interpreter, here, led)
        if not goals:
            leaf(prefix, "no goal left")
            return
        if len(prefix) >= params.max_length:
            left = ", ".join(show_key(g) for g in goals)
            leaf(prefix, f"length limit {params.max_length} with {left} outstanding", whole=False)
            return
        children: list[Segment] = []
        rnd = trace.round("task")
        depth = len(prefix)
        rnd.decision = f"depth {depth}: after {' then '.join(show_key(s.goal) for s in prefix) or 'nothing'}"
        for g in goals:
            if prefix and prefix[-1].goal == g and not prefix[-1].achieved:
                continue
            if stop():
                break
            state.nodes += 1
            mp = plan_motion(
                interpreter,
                here,
                led,
                params.motion,
                goals=[g],
                evaluator=evaluator,
                budget=budget,
                memory=mem,
            )
            ro = mp.rollout
            achieved = g not in ro.pending
            seg = Segment(
                g,
                mp.intentions,
                ro.utility,
                ro.steps,
                achieved,
                ro.final_percepts,
                ro.final_ledger,
                ro.final_memory,
                ro,
            )
            rnd.candidates.append(
                Candidate(
                    mp.intentions,
                    None,
                    "goal",
                    g,
                    None,
                    ro.utility,
                    ro.steps,
                    bool(mp.intentions),
                    ("goal paid" if achieved else "goal not paid")
                    + f"; motion planning: {mp.candidates_considered} candidates in {mp.rounds} repair"
                    + f" round(s), {mp.halted}",
                    params.motion.sampling.explain(ro),
                    ro.stages,
                )
            )
            if mp.intentions:
                children.append(seg)
        order = sorted(range(len(children)), key=lambda n: (-children[n].utility, children[n].steps, n))
        if not children:
            leaf(prefix, "no motion plan helps")
            return
        ranked = [children[n] for n in order]
        rnd.chosen = next(
            n
            for n, c in enumerate(rnd.candidates)
            if c.about == ranked[0].goal and c.plan == ranked[0].intentions
        )
        rnd.decision += "; try " + ", ".join(f"{show_key(c.goal)} ({c.utility:+.2f})" for c in ranked)
        for child in ranked:
            if stop():
                return
            expand(child.final_percepts, child.final_ledger, child.final_memory, [*prefix, child])

    expand(list(percepts), ledger or Ledger(), memory or {}, [])
    complete.sort(key=lambda p: (not p.complete, -p.utility, p.steps))
    halted = state.halted or "search space exhausted"
    best = complete[0] if complete else None
    whole = sum(p.complete for p in complete)
    trace.outcome = (
        f"Best of {whole} complete plan(s): {best.describe()}; utility {best.utility:+.2f}; "
        f"halted because {halted}."
        if best is not None and best.complete
        else f"No complete task plan ({state.cut} cut at the length limit {params.max_length}); "
        f"halted because {halted}."
    )
    return TaskResult(
        complete,
        state.found,
        state.nodes,
        budget.steps,
        budget.elapsed(),
        halted,
        trace,
    )
