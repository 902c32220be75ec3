"""Mental simulation: the cycle repeated on its own predictions, with utilities.

From percepts and a set of intentions, :func:`simulate` runs one
state-processing cycle, takes its predicted next percepts as the next step's
percepts and repeats, for ``horizon`` steps or until no goal is outstanding.
Every step records the cycle's result, the utility of each instance on that
step, the step's utility and the running total.  Achievement motives pay an
instance once along a trajectory (the :class:`~pug_agent.motives.Ledger` is
threaded through the steps); maintenance motives pay on every step.

The same input always gives the same trajectory: nothing here is random and
nothing depends on dict or set ordering that the input does not fix.

*Outstanding goals* (docs/semantics.md, "Mental simulation and planning") are
the goals of :func:`pug_agent.motives.goals` plus every instance an achievement
motive has still to pay, held or not: an instance of a graded concept can be held
(veracity 0.5) long before the achievement motive about it pays.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from dataclasses import dataclass, field

from pug_agent.compiler.reference import apply_changes, with_controls
from pug_agent.cycle import CycleResult, Interpreter
from pug_agent.draws import Draws
from pug_agent.inference import InstanceKey
from pug_agent.memory import Entity, id_key
from pug_agent.motives import Ledger, UtilityEntry, goals
from pug_agent.pid import Memory
from pug_agent.skills import Intention

DEFAULT_HORIZON = 200


def outstanding(result: CycleResult) -> list[UtilityEntry]:
    """Goals of one cycle, plus instances whose achievement motive has not paid yet."""
    out = {g.key: g for g in goals(result.state, result.utilities)}
    for e in result.utilities.values():
        if e.pending_achievement and e.key not in out:
            out[e.key] = e
    return sorted(out.values(), key=lambda g: (g.key[0], id_key(g.key[1])))


def pending_keys(result: CycleResult) -> set[InstanceKey]:
    """Instances an achievement motive still has to pay after this cycle."""
    return result.utility_totals()[1]


@dataclass
class SimStep:
    """One simulated step: the cycle's result and the utilities it produced."""

    index: int
    result: CycleResult
    utilities: dict[InstanceKey, float]  # non-zero utilities of this step, per instance
    utility: float  # this step's sum
    total: float  # running total up to and including this step

    @property
    def percepts(self) -> Sequence[Entity]:
        return self.result.state.percepts


@dataclass
class Trajectory:
    intentions: tuple[Intention, ...]
    steps: list[SimStep]
    final_percepts: Sequence[Entity]
    final_ledger: Ledger
    stopped: str  # "goals" (none outstanding), "horizon", "gave up"
    running: dict[InstanceKey, float] = field(default_factory=dict)  # total per instance
    final_memory: Memory = field(default_factory=dict)  # what PID skills' intentions carry on

    @property
    def total_utility(self) -> float:
        return self.steps[-1].total if self.steps else 0.0

    def first_negative(self) -> dict[InstanceKey, int]:
        """Each instance with negative utility on some step, and the first such step."""
        out: dict[InstanceKey, int] = {}
        for s in self.steps:
            for key, u in s.utilities.items():
                if u < 0.0 and key not in out:
                    out[key] = s.index
        return out

    def applicable(self) -> set[Intention]:
        """Intentions that applied on at least one step."""
        return {r.intention for s in self.steps for r in s.result.intentions if r.applicable}


def simulate(
    interpreter: Interpreter,
    percepts: Sequence[Entity],
    intentions: Sequence[Intention],
    horizon: int = DEFAULT_HORIZON,
    ledger: Ledger | None = None,
    *,
    until: Collection[InstanceKey] | None = None,
    stop_on_goals: bool = True,
    dt: float = 1.0,
    give_up: tuple[InstanceKey, float] | None = None,
    memory: Memory | None = None,
    seed: int | None = None,
    sample: int = 0,
) -> Trajectory:
    """Simulate ``intentions`` from ``percepts`` for at most ``horizon`` steps.

    With ``stop_on_goals`` the run stops after the first step at which none of
    the goal instances is still pending payment: the instances in ``until`` when
    given, else every instance an achievement motive has still to pay.  With
    nothing pending at all the run stops after its first step.

    ``dt`` is the step size in cycles: each step's predicted changes are scaled
    by it, and so are maintenance utilities (a maintenance motive pays per
    cycle); an achievement still pays once.

    ``give_up=(key, floor)`` stops the run (``stopped == "gave up"``) as soon as
    the negative utility of ``key`` summed so far is at or below ``floor``: a
    planner's way to drop a candidate that can no longer beat another.

    ``memory`` is what the intentions of PID skills carry into the first step (None: they start
    afresh); each step's memory goes into the next, one step counting as one cycle whatever ``dt``.

    With ``seed``, the knowledge's random draws are sampled: ``sample`` of that seed, step ``n``
    drawing as cycle ``n`` (:mod:`pug_agent.draws`); without, every draw is nominal.
    """
    if not dt > 0.0:
        raise ValueError(f"dt must be positive, got {dt}")
    if horizon < 0:
        raise ValueError(f"horizon must be at least 0, got {horizon}")
    interpreter.execution.check(intentions)
    ledger = ledger or Ledger()
    focus = set(until) if until is not None else None
    steps: list[SimStep] = []
    running: dict[InstanceKey, float] = {}
    negative: dict[InstanceKey, float] = {}  # negative utilities only, per instance
    total = 0.0
    stopped = "horizon"
    current: Sequence[Entity] = list(percepts)
    for n in range(horizon):
        draws = None if seed is None else Draws(seed, sample, n)
        r = interpreter.cycle(current, intentions, ledger, record=False, memory=memory, draws=draws)
        per, pending = r.utility_totals(dt)
        if dt == 1.0:
            nxt = r.next_percepts
        else:
            scaled = {key: {a: v * dt for a, v in d.items()} for key, d in r.changes.items()}
            nxt = apply_changes(with_controls(r.state.percepts, r.controls), scaled, r.diagnostics)
        step_u = sum(per.values())
        total += step_u
        for k, u in per.items():
            running[k] = running.get(k, 0.0) + u
            if u < 0.0:
                negative[k] = negative.get(k, 0.0) + u
        steps.append(SimStep(n, r, per, step_u, total))
        current, ledger, memory = nxt, r.ledger, r.memory
        if give_up is not None and negative.get(give_up[0], 0.0) <= give_up[1]:
            stopped = "gave up"
            break
        if stop_on_goals and not (pending & focus if focus is not None else pending):
            stopped = "goals"
            break
    return Trajectory(tuple(intentions), steps, current, ledger, stopped, running, dict(memory or {}))
