"""Execution monitoring: decide whether the plan is failing, and ask for a new one."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from pug_agent.hierarchy import Path, leaves, place, progress
from pug_agent.inference import InstanceKey
from pug_agent.memory import id_key
from pug_agent.runtime.board import Board, Plan, StateOutcome, pending_goals
from pug_agent.runtime.levels.task import show_segment
from pug_agent.skills import Intention, IntentionResult


@dataclass(frozen=True)
class Failure:
    """A sign that the plan is failing.  ``reported``: it asked for a new plan (a failure seen again
    within the cooldown, on the same plan, is returned but not reported)."""

    kind: str  # "negative-utility", "no-progress", "inapplicable", "no-plan"
    detail: str
    plan_version: int = 0
    reported: bool = False
    check: int = 0  # the monitor's checks so far

    def text(self) -> str:
        return f"{self.kind}: {self.detail}"


class MonitorLevel:
    """Watch the state level's outcomes for the plan failing:

    * negative utility appearing: an instance whose utility is negative now and
      was not on the previous check;
    * an intention inapplicable for ``inapplicable_for`` seconds after it had applied under
      this plan, its target still unmet (skills apply only in their conditions, so one that
      has not applied yet is waiting, not failing), or no intention of the plan applying
      for that long; of a composite intention, a part under way, named with its place in it
      (``(deliver R1 P S D) > 2 (go-to R1 D) > 2 (head-for R1 D)``);
    * no progress: the summed mismatch (one minus veracity) of the pending goals, and of the
      targets of composite intentions' parts under way, has not fallen by ``progress_eps``
      within ``progress_window`` seconds, and no part has been done;
    * no plan while goals are pending.

    After reporting a failure (``request_plan(text)``, and ``request_task(text)`` while a segment of
    the task plan is under way: the segment failed, so the task is planned again) it stays quiet until
    a new plan arrives or ``cooldown`` seconds pass, so a failure the planner cannot fix does not make
    it plan on every check.
    """

    name = "monitor"

    def __init__(
        self,
        board: Board,
        request_plan: Callable[[str], None],
        *,
        request_task: Callable[[str], None] = lambda _reason: None,
        progress_window: float = 3.0,
        progress_eps: float = 0.005,
        inapplicable_for: float = 0.5,
        cooldown: float = 2.0,
    ) -> None:
        self.board = board
        self.request_plan = request_plan
        self.request_task = request_task
        self.progress_window = progress_window
        self.progress_eps = progress_eps
        self.inapplicable_for = inapplicable_for
        self.cooldown = cooldown
        self.negative: set[InstanceKey] = set()
        self.inapplicable_since: dict[Intention, float] = {}
        self.applied: set[Intention] = set()  # intentions that have applied under the current plan
        self.none_since: float | None = None
        self.done: tuple[tuple[Intention, tuple[int, ...]], ...] = ()  # composite intentions' progress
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
        # each primitive intention, and a composite's parts under way with their places
        under_way = [(root, path, r) for root in outcome.intentions for path, r in leaves(root)]
        for root, path, r in under_way:
            if r.applicable:
                self.applied.add(r.intention)
                self.inapplicable_since.pop(r.intention, None)
            elif r.intention in self.applied and r.activation > self.progress_eps:
                since = self.inapplicable_since.setdefault(r.intention, now)
                if found is None and now - since >= self.inapplicable_for:
                    where = place(path, root) if path else str(r.intention)
                    found = Failure("inapplicable", f"{where} stopped applying {now - since:.2f} s ago")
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
        pending = [g.key for g in pending_goals(state, outcome.utilities)] if state is not None else []
        agenda = self.board.agenda
        segment = None if agenda is None else agenda.current
        if segment is not None and state is not None:  # a task plan's segment: progress toward its goal
            pending = [segment.goal]
        done = progress(outcome.intentions)
        if done != self.done:  # a part of a composite intention done: progress, judged afresh
            self.done = done
            self.history.clear()
        if plan.intentions and pending and state is not None:
            # how far the pending goals are from held: their summed mismatch should fall, with that
            # of the parts of composite intentions under way (their own goals on the way)
            parts = sum(r.activation for _, path, r in under_way if path)
            gap = sum(1.0 - state.veracity(g) for g in pending) + parts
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
                    "no-progress",
                    f"goal mismatch {first:.3f} -> {gap:.3f} in {now - first_t:.1f} s" + _parts(under_way),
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
            return Failure(failure.kind, failure.detail, plan.version, False, self.checks)
        self.reported_version = plan.version
        self.last_report = now
        self.failures += 1
        self.request_plan(failure.text())
        agenda = self.board.agenda
        if agenda is not None and agenda.current is not None:
            self.request_task(f"{show_segment(agenda, agenda.index)} failing: {failure.text()}")
        return Failure(failure.kind, failure.detail, plan.version, True, self.checks)


def _parts(under_way: list[tuple[IntentionResult, Path, IntentionResult]]) -> str:
    """``; under way: (deliver R1 P S D) > 1 (fetch R1 P S) > 2 (go-to R1 P) > ...`` (or nothing)."""
    places = [place(path, root) for root, path, _ in under_way if path]
    return "; under way: " + ", ".join(places) if places else ""
