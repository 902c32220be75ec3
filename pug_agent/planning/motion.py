"""Motion planning: greedy repair search over intention sets, judged by mental simulation.

The search follows the paper's "Cascaded Integration in PUG":

1. **Seeds.**  From the outstanding goals (goals, and instances an achievement
   motive has still to pay), retrieve the intentions whose skills' ``:target`` is
   about the same entities as a goal (:func:`intentions_about`).  Each goal's
   intentions form one seed; with several goals their union is one more.
   Every seed is simulated and the best is the current plan.
2. **Repairs.**  Along the current plan's trajectory, every instance with
   negative utility, in the order it first appears, retrieves the intentions
   about its entities (skills aiming at its own predicate excluded), and every
   goal still unpaid at the end retrieves its intentions again.  Each is added
   to the current plan and simulated.  A repair is *effective* when the
   instance it was retrieved for loses some of its negative utility.  The
   chosen elaboration is an effective one that removes its instance's negative
   utility altogether if there is one, and the best scoring among those (ties:
   the one for the earliest instance; for knowledge that draws, one that
   removes it from the largest share of the samples, then the best scoring
   among those: a sampled instance is seldom gone from every sample at once,
   and a repair that removes it from 15 of 16 must not lose to one that only
   shortens it in all of them); it becomes the current plan even when
   its total is lower, because removing one source of negative utility can
   uncover another, which the next round repairs.
3. **Halting.**  The best plan seen is kept.  The search halts when no
   candidate is left, when ``patience`` rounds in a row have not improved on the
   best, or when the budget (seconds, simulated steps, rounds, intentions) is
   spent.  A round simulates at most ``horizon`` steps per candidate and takes
   no more candidates than the step budget has room for, so the steps simulated
   never pass ``max_steps`` after the seeds; time is checked between rounds.
   The answer is the best plan seen, without the intentions that never applied
   along its trajectory (they changed nothing).

Scores are the simulated utility, ties broken by fewer steps.  Nothing here
knows any domain.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field

from pug_agent.cycle import Interpreter
from pug_agent.inference import InstanceKey
from pug_agent.knowledge import KnowledgeBase
from pug_agent.memory import Entity
from pug_agent.motives import Ledger
from pug_agent.pid import Memory
from pug_agent.planning.rollout import (
    BatchEvaluator,
    Budget,
    Evaluator,
    InterpreterEvaluator,
    Plan,
    Rollout,
    Sampling,
    sampled_rollouts,
)
from pug_agent.planning.trace import Candidate, Trace, show_key, show_plan
from pug_agent.simulation import outstanding
from pug_agent.skills import Intention, intentions_for

# The intentions about every instance with a utility at the start are grounded together once per
# planning call when there are at most this many (the rounds' candidates are such intentions).
MAX_POOL = 64


@dataclass(frozen=True)
class MotionParams:
    """Parameters of the motion planner (all configurable from the command line)."""

    horizon: int = 250  # simulated steps per candidate at most
    dt: float = 1.0  # step size, in cycles
    patience: int = 2  # rounds without improving the best before halting
    max_rounds: int = 12
    max_intentions: int = 16  # plan size limit
    max_candidates: int = 32  # candidates simulated per round
    seconds: float = 2.0  # wall-clock budget
    max_steps: int = 500_000  # simulated-step budget
    give_up: bool = True  # stop simulating a repair as soon as it can no longer be effective
    # for knowledge that draws random numbers: how often a candidate is simulated, and its score
    sampling: Sampling = field(default_factory=Sampling)

    def __post_init__(self) -> None:
        for name in ("horizon", "max_rounds", "max_intentions", "max_candidates", "max_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
        if self.patience < 0:
            raise ValueError(f"patience must be at least 0, got {self.patience}")
        if not self.dt > 0.0 or not self.seconds > 0.0:
            raise ValueError("dt and seconds must be positive")


@dataclass
class MotionPlan:
    intentions: Plan
    rollout: Rollout
    goals: list[InstanceKey]
    trace: Trace
    candidates_considered: int
    simulated_steps: int
    seconds: float
    halted: str
    rounds: int = 0
    history: list[Plan] = field(default_factory=list)  # the current plan after each round

    @property
    def utility(self) -> float:
        return self.rollout.utility


def intentions_about(
    kb: KnowledgeBase, key: InstanceKey, *, exclude_predicate: bool = False
) -> list[Intention]:
    """Intentions of the skills whose ``:target`` is about the same entities as ``key``.

    A skill qualifies when the ``^id`` of its ``:target`` unifies with the
    instance's id and thereby binds every argument of the skill: a skill
    ``(go ?a ?b)`` aiming at ``(at ^id (?a ?b))`` and a skill ``(face ?a ?b)``
    aiming at ``(facing ^id (?a ?b))`` are both about ``(A1 B2)``.  With
    ``exclude_predicate``, skills aiming at the instance's own predicate
    are left out (a repair must not pursue what it removes).  Order: skills in
    knowledge-base order.
    """
    return intentions_for(kb.skills, key, predicate="other" if exclude_predicate else "any")


def goal_keys(interpreter: Interpreter, percepts: Sequence[Entity], ledger: Ledger) -> list[InstanceKey]:
    """The outstanding goals at ``percepts`` (sorted)."""
    r = interpreter.cycle(percepts, (), ledger, record=False)
    return [g.key for g in outstanding(r)]


def default_evaluator(interpreter: Interpreter) -> Evaluator:
    """The batch evaluator (generated scalar rollouts for small calls, the scalar backend for what
    the columnar backend cannot run)."""
    return BatchEvaluator(interpreter)


def plan_motion(
    interpreter: Interpreter,
    percepts: Sequence[Entity],
    ledger: Ledger | None = None,
    params: MotionParams | None = None,
    *,
    goals: Collection[InstanceKey] | None = None,
    evaluator: Evaluator | None = None,
    budget: Budget | None = None,
    memory: Memory | None = None,
) -> MotionPlan:
    """Find a set of intentions for ``goals`` (default: every outstanding goal); ``memory``: what
    the intentions of PID skills already running carry (a candidate's go on from theirs)."""
    params = params or MotionParams()
    ledger = ledger or Ledger()
    evaluator = evaluator or default_evaluator(interpreter)
    budget = budget or Budget(params.seconds, params.max_steps).start()
    steps0 = budget.steps
    kb = interpreter.kb
    start = interpreter.cycle(percepts, (), ledger, record=False)
    all_goals = [g.key for g in outstanding(start)]
    # the candidates of every round are intentions about instances with a utility: ground them once
    keys = sorted(start.utilities, key=show_key)
    pool = list(dict.fromkeys(i for k in keys for i in intentions_about(kb, k)))
    if len(pool) <= MAX_POOL:
        evaluator.prepare(percepts, pool)
    focus = [g for g in all_goals if goals is None or g in goals]
    until = set(focus)
    trace = Trace(
        "Motion planning for " + (", ".join(show_key(g) for g in focus) if focus else "no outstanding goal")
    )

    def run(
        plans: Sequence[Plan], give_up: Sequence[tuple[InstanceKey, float] | None] | None = None
    ) -> list[Rollout]:
        return sampled_rollouts(
            evaluator, params.sampling, percepts, ledger, plans, params.horizon, until, budget, params.dt,
            give_up, memory,
        )  # fmt: skip

    # 1. seeds
    seeds: list[tuple[Plan, InstanceKey | None]] = []
    for g in focus:
        seed = tuple(intentions_about(kb, g))[: params.max_intentions]
        if seed and all(seed != s for s, _ in seeds):
            seeds.append((seed, g))
    if len(focus) > 1:
        union: list[Intention] = []
        for s, _ in seeds:
            union.extend(i for i in s if i not in union)
        u = tuple(union[: params.max_intentions])
        if all(u != s for s, _ in seeds):
            seeds.append((u, None))
    if not seeds:
        seeds = [((), None)]
    rnd = trace.round("seed")
    results = run([s for s, _ in seeds])
    for (plan, about), ro in zip(seeds, results, strict=True):
        sampled = params.sampling.explain(ro)
        rnd.candidates.append(
            Candidate(
                plan, None, "goal", about, None, ro.utility, ro.steps, sampled=sampled, stages=ro.stages
            )
        )
    best_i = max(range(len(results)), key=lambda n: results[n].score())
    current = _pruned(results[best_i])
    best = current
    rnd.chosen = best_i
    rnd.decision = f"start from {show_plan(current.plan)} (utility {current.utility:+.2f})"
    history = [current.plan]

    # 2. repairs
    stale = 0
    rounds = 0
    halted = "no candidate improves the best plan"
    while True:
        if budget.spent():
            halted = budget.exhausted
            break
        if rounds >= params.max_rounds:
            halted = f"round limit ({params.max_rounds}) reached"
            break
        if len(current.plan) >= params.max_intentions:
            halted = f"plan size limit ({params.max_intentions}) reached"
            break
        cands: list[tuple[Intention, str, InstanceKey, int | None]] = []
        seen = set(current.plan)
        for key, (first, _) in sorted(current.negative.items(), key=lambda kv: (kv[1][0], show_key(kv[0]))):
            for i in intentions_about(kb, key, exclude_predicate=True):
                if i not in seen:
                    seen.add(i)
                    cands.append((i, "repair", key, first))
        for key in sorted(current.pending & until, key=show_key):
            for i in intentions_about(kb, key):
                if i not in seen:
                    seen.add(i)
                    cands.append((i, "goal", key, None))
        if not cands:
            halted = "nothing left to repair" if best is current else halted
            break
        # a round simulates at most horizon steps per candidate: keep within the step budget
        room = (budget.max_steps - budget.steps) // params.horizon
        if room < 1:
            halted = f"simulated-step limit ({budget.max_steps}) reached"
            break
        cands = cands[: min(params.max_candidates, room)]
        rounds += 1
        rnd = trace.round("repair")
        # A repair whose instance has gathered as much negative utility as in the current plan can
        # no longer be effective (negative utility only accumulates): its simulation stops there.
        floors = [
            (key, current.negative[key][1] + 1e-9)
            if params.give_up and purpose == "repair" and key in current.negative
            else None
            for _, purpose, key, _ in cands
        ]
        results = run([(*current.plan, c[0]) for c in cands], floors)
        pick: int | None = None
        pick_rank: tuple[float, tuple[float, int]] = (0.0, (0.0, 0))
        for n, ((i, purpose, key, first_step), ro) in enumerate(zip(cands, results, strict=True)):
            removed = 0.0  # the share of its simulations it removes the instance from
            if purpose == "repair":
                before = current.negative.get(key, (0, 0.0))[1]
                after = ro.negative.get(key, (0, 0.0))[1]
                effective = after > before + 1e-9
                removed = ro.clear_of(key)
            else:
                effective = ro.score() > current.score()
            note = _removal(removed, ro) if effective else ""
            if ro.stopped == "gave up":
                note = f"stopped at step {ro.steps}: no less negative than the current plan"
            rnd.candidates.append(
                Candidate(
                    ro.plan,
                    i,
                    purpose,
                    key,
                    first_step,
                    ro.utility,
                    ro.steps,
                    effective,
                    note,
                    params.sampling.explain(ro),
                    ro.stages,
                )
            )
            rank = (removed, ro.score())  # eliminating (from more samples) beats reducing, then utility
            if effective and (pick is None or rank > pick_rank):
                pick, pick_rank = n, rank
        if pick is None:
            rnd.decision = "no candidate reduced what it was retrieved for; halt"
            halted = "no effective repair"
            break
        rnd.chosen = pick
        current = _pruned(results[pick])
        history.append(current.plan)
        c = rnd.candidates[pick]
        verb = "removes" if pick_rank[0] == 1.0 else "reduces"
        why = (
            f"it {verb} the negative utility of {show_key(c.about)}"
            if c.purpose == "repair" and c.about is not None
            else f"it serves goal {show_key(c.about)}"
            if c.about is not None
            else ""
        )
        if current.score() > best.score():
            best = current
            stale = 0
            rnd.decision = f"keep {c.added}: {why}; new best, utility {current.utility:+.2f}"
        else:
            stale += 1
            rnd.decision = (
                f"keep {c.added}: {why}; utility {current.utility:+.2f} does not beat the best "
                f"({best.utility:+.2f}) yet, {params.patience - stale} more round(s) to try"
            )
            if stale > params.patience:
                halted = f"{params.patience} round(s) without improving the best plan"
                break
    trace.outcome = (
        f"Chose {show_plan(best.plan)}: utility {best.utility:+.2f} over {best.steps} simulated steps; "
        f"halted because {halted}."
    )
    return MotionPlan(
        best.plan,
        best,
        focus,
        trace,
        trace.candidates_considered,
        budget.steps - steps0,
        budget.elapsed(),
        halted,
        rounds,
        history,
    )


def _removal(share: float, ro: Rollout) -> str:
    """The trace's note on a repair that removes its instance from ``share`` of its simulations."""
    if share == 1.0:
        return "removes it"
    if share > 0.0 and ro.samples:
        return f"removes it in {round(share * len(ro.samples))} of {len(ro.samples)} samples"
    return ""


def _pruned(ro: Rollout) -> Rollout:
    """The rollout without the intentions that never applied (the trajectory is the same)."""
    plan = tuple(i for i in ro.plan if i in ro.applicable)
    if plan == ro.plan:
        return ro
    # (a draw is keyed by its own instance: the others' draws are the same without them too)
    memory = {i: t for i, t in ro.final_memory.items() if i in plan}
    return dataclasses.replace(ro, plan=plan, final_memory=memory)


def motion_planner(percepts: Sequence[Entity], interpreter: Interpreter, ledger: Ledger) -> list[Intention]:
    """The planner signature the runtime's motion level calls."""
    return list(plan_motion(interpreter, percepts, ledger).intentions)


__all__ = [
    "InterpreterEvaluator",
    "MotionParams",
    "MotionPlan",
    "goal_keys",
    "intentions_about",
    "motion_planner",
    "plan_motion",
]
