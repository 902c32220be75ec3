"""Tracing, attached from outside the levels: visitors turn what each step did into traces and events.

The levels return reports (:class:`~pug_agent.runtime.board.Beliefs`,
:class:`~pug_agent.runtime.board.StateOutcome`,
:class:`~pug_agent.runtime.levels.execution.ExecutionReport`,
:class:`~pug_agent.runtime.levels.monitor.Failure`,
:class:`~pug_agent.runtime.levels.motion.MotionReport`,
:class:`~pug_agent.runtime.levels.task.TaskReport`); whoever runs a level hands each report to its
visitors (:func:`tick`), as py_trees' trees hand each behaviour to theirs.  The :class:`Tracer` is
the visitor that makes the ``trace/<level>`` messages and the levels' events (``stale-percepts``,
``new-plan``, ``plan-failing``, ...) through an :class:`Outputs`; it decides what is said once and how
often traces go out, so the levels hold no such state.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, ParamSpec, Protocol, TypeVar

from pug_agent.inference import BeliefState
from pug_agent.memory import EntityId, id_key
from pug_agent.motives import UtilityEntry
from pug_agent.runtime.board import Agenda, Beliefs, Item, PerceptSample, Plan, StateOutcome, Value
from pug_agent.runtime.levels.execution import Deviation, ExecutionReport
from pug_agent.runtime.levels.monitor import Failure
from pug_agent.runtime.levels.motion import MotionReport
from pug_agent.runtime.levels.task import TaskReport
from pug_agent.simulation import Trajectory
from pug_agent.skills import Controls, IntentionResult

"""A trace item: (kind, name, args, values), e.g. ``("belief", "robot-at", ("R1", "O3"), {...})``."""


class Outputs(Protocol):
    """Where the cascade publishes: the daemon sends these over Zenoh; tests collect them.

    ``note`` on a control says why it is not the cycle's own (``"stale-percepts"``).
    """

    def control(self, controls: Controls, sample: PerceptSample | None, note: str) -> None: ...

    def event(self, kind: str, text: str, data: dict[str, Value]) -> None: ...

    def trace(self, level: str, cycle: int, items: list[Item]) -> None: ...


class Visitor(Protocol):
    """Sees the report of every step a level made (None when the step had nothing to say)."""

    def visit(self, report: object) -> None: ...


P = ParamSpec("P")
R = TypeVar("R")


def tick(visitors: Sequence[Visitor], step: Callable[P, R], *args: P.args, **kwargs: P.kwargs) -> R:
    """Run one level's ``step`` and show its report to every visitor; the report."""
    report = step(*args, **kwargs)
    for v in visitors:
        v.visit(report)
    return report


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


# --------------------------------------------------------------------------- items


def _args(ident: EntityId) -> tuple[str, ...]:
    return (ident,) if isinstance(ident, str) else tuple(ident)


def _values(attrs: dict[str, Any]) -> dict[str, Value]:
    return {k: (float(v) if isinstance(v, (int, float)) else str(v)) for k, v in attrs.items()}


def belief_items(state: BeliefState, utilities: dict[Any, UtilityEntry]) -> list[Item]:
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
    """Each intention, and after a composite one each of its parts under way (``part``: its
    ``depth`` under the intention and its ``position`` in its parent, from 1)."""
    out: list[Item] = []

    def add(kind: str, r: IntentionResult, depth: int, position: int) -> None:
        values: dict[str, Value] = {"applicable": 1.0 if r.applicable else 0.0, "activation": r.activation}
        if depth:
            values |= {"depth": float(depth), "position": float(position)}
        out.append((kind, r.intention.skill, r.intention.args, values))
        for k, part in r.parts:
            add("part", part, depth + 1, k + 1)

    for r in results:
        add("intention", r, 0, 0)
    return out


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


# --------------------------------------------------------------------------- the tracer


class Tracer:
    """The visitor that publishes traces and the levels' events through ``out``.

    Traces of beliefs, of state cycles and of predictions go out at most once per ``period`` seconds
    (of the reports' own times); plans, trajectories, divergences, monitoring and tasks each time they
    change.  Staleness and waiting for a plan are said once, when they begin (and the end of staleness
    once, when it ends).
    """

    def __init__(self, out: Outputs, period: float = 0.2) -> None:
        self.out = out
        self.beliefs_gate = RateGate(period)
        self.state_gate = RateGate(period)
        self.predictions_gate = RateGate(period)
        self.said_stale = False
        self.said_waiting = -1  # the plan version an awaiting-plan event was sent for

    def visit(self, report: object) -> None:
        if isinstance(report, Beliefs):
            self.beliefs(report)
        elif isinstance(report, StateOutcome):
            self.state(report)
        elif isinstance(report, ExecutionReport):
            self.execution(report)
        elif isinstance(report, Failure):
            self.failure(report)
        elif isinstance(report, MotionReport):
            self.motion(report)
        elif isinstance(report, TaskReport):
            self.task(report)

    def beliefs(self, b: Beliefs) -> None:
        out = self.out
        if b.restart:
            out.event(
                "percepts-restarted",
                f"{b.restart}: plan dropped, zero controls until a plan from the new percepts",
                {"epoch": float(b.epoch)},
            )
        if self.beliefs_gate(b.inferred):
            items = belief_items(b.state, {})
            items.append(
                (
                    "percepts",
                    "sample",
                    (),
                    {"seq": float(b.sample.seq), "count": float(len(b.sample.entities))},
                )
            )
            out.trace("beliefs", b.count, items)
        for d in b.state.diagnostics[:1]:
            out.event("diagnostic", f"{d.where}: {d.message}", {})

    def state(self, o: StateOutcome) -> None:
        out = self.out
        if o.stale:
            if not self.said_stale:
                self.said_stale = True
                reason = "no percepts yet" if o.beliefs is None else f"percepts {o.age:.3f} s old"
                out.event(
                    "stale-percepts",
                    f"{reason} (limit {o.stale_after} s): publishing zero control",
                    {"stale_after_s": o.stale_after},
                )
                out.trace("intentions", o.cycle, [*control_items(o.controls), ("stale", "percepts", (), {})])
            return
        if self.said_stale:
            self.said_stale = False
            out.event("percepts-resumed", "percepts are fresh again", {"age_s": o.age})
        if o.waiting:
            plan = o.plan
            self.achieved(o)
            if plan is not None and self.said_waiting != plan.version:
                self.said_waiting = plan.version
                out.event(
                    "awaiting-plan",
                    f"zero control until a plan from the current percepts exists ({plan.source}: "
                    f"{plan.reason})",
                    {
                        "plan_version": float(plan.version),
                        "epoch": float(o.beliefs.epoch if o.beliefs else 0),
                    },
                )
                out.trace("intentions", o.cycle, [*control_items(o.controls), ("waiting", "plan", (), {})])
            return
        for k, v in o.zeroed:
            out.event("bad-control", f"control ^{k} was {v!r}; sent 0", {})
        self.achieved(o)
        if self.state_gate(o.at) and o.beliefs is not None:
            items = (
                intention_items(o.intentions)
                + control_items(o.controls)
                + goal_items(o.beliefs.state, o.goals)
            )
            items.append(
                (
                    "cycle",
                    "state",
                    (),
                    {
                        "percept_seq": float(o.beliefs.sample.seq),
                        "plan_version": float(o.plan_version),
                        "utility": sum(e.utility for e in o.utilities.values()),
                    },
                )
            )
            out.trace("intentions", o.cycle, items)

    def failure(self, f: Failure) -> None:
        if not f.reported:
            return
        self.out.event("plan-failing", f.text(), {"plan_version": float(f.plan_version)})
        self.out.trace("monitor", f.check, [("failure", f.kind, (), {"plan_version": float(f.plan_version)})])

    def achieved(self, o: StateOutcome) -> None:
        for key in o.achieved:
            entry = o.utilities.get(key)
            utility = entry.utility if entry is not None else 0.0
            self.out.event(
                "achieved",
                f"({key[0]} {id_key(key[1])}) achieved: paid {utility:+.3g}",
                {"utility": utility, "cycle": float(o.cycle)},
            )

    def execution(self, r: ExecutionReport) -> None:
        out, o = self.out, r.outcome
        if (
            o is not None
            and o.beliefs is not None
            and (r.deviations or r.path)
            and self.predictions_gate(o.at)
        ):
            items = prediction_items(r.deviations, r.path)
            items.append(
                (
                    "cycle",
                    "execution",
                    (),
                    {
                        "percept_seq": float(o.beliefs.sample.seq),
                        "plan_version": float(r.plan_version),
                        "cycles": r.cycles,
                        "worst": r.worst.ratio if r.worst is not None else 0.0,
                        "path_step": float(r.path_step),
                        "path_error": r.path_error if r.path else 0.0,
                    },
                )
            )
            out.trace("predictions", o.cycle, items)
        if r.diverging and r.reported:
            data: dict[str, Value] = {"plan_version": float(r.plan_version), "kind": r.kind}
            if o is not None and o.beliefs is not None:
                data.update(percept_seq=float(o.beliefs.sample.seq), cycle=float(o.cycle))
            far = r.worst if r.kind == "prediction" else max(r.path, key=lambda d: d.ratio, default=None)
            if far is not None:
                data.update(
                    attribute=far.attr, predicted=far.predicted, observed=far.observed, limit=far.limit
                )
            out.event("diverging", r.diverging, data)
            out.trace(
                "monitor",
                o.cycle if o is not None else 0,
                [("failure", "diverging", (), {"plan_version": float(r.plan_version)}),
                 *prediction_items(r.deviations if r.kind == "prediction" else (), r.path)],
            )  # fmt: skip
        if r.advanced:
            out.event("segment", f"{r.advanced} started", {})
        if r.finished and r.agenda is not None:
            out.event("task-done", f"task plan {r.agenda.version}: every segment done", {})
        if r.new and r.plan is not None and o is not None and o.beliefs is not None:
            why = segment_why(r.agenda, r.plan)
            self.new_plan(r.plan, r.plan.source, r.plan.reason, 0.0, o.beliefs.sample.seq, why)

    def new_plan(
        self, plan: Plan, source: str, reason: str, ms: float, percept_seq: int, why: Sequence[Item] = ()
    ) -> None:
        items: list[Item] = [
            ("plan-step", i.skill, i.args, {"index": float(n)}) for n, i in enumerate(plan.intentions)
        ]
        items += why  # what decided it, as the planner said (risk, stages)
        items.append(
            (
                "plan",
                source,
                (),
                {"version": float(plan.version), "plan_ms": ms, "percept_seq": float(percept_seq)},
            )
        )
        self.out.trace("plans", plan.version, items)
        text = " ".join(str(i) for i in plan.intentions) or "(no intentions)"
        self.out.event("new-plan", f"plan {plan.version} by {source} ({reason}): {text}", {"plan_ms": ms})

    def motion(self, r: MotionReport) -> None:
        out = self.out
        for e in r.errors:
            out.event("planner-error", e, {})
        if r.refused:
            version = float(r.plan.version) if r.plan is not None else -1.0
            out.event(
                "plan-refused",
                f"{r.source or 'a plan'} not installed: {r.refused}",
                {"plan_version": version},
            )
            return
        plan, beliefs = r.plan, r.beliefs
        if plan is None or beliefs is None:
            return
        if r.new:
            self.new_plan(plan, r.source, r.reason, r.ms, beliefs.sample.seq, r.why)
        elif r.kept:
            out.event(
                "plan-kept",
                f"plan {plan.version} kept ({r.reason}): a new path from here",
                {},
            )
        if r.trajectory_error:
            out.event("trajectory-error", r.trajectory_error, {})
        elif r.trajectory is not None:
            out.trace(
                "trajectory", plan.version, trajectory_items(r.trajectory, plan.version, beliefs.sample.seq)
            )

    def task(self, r: TaskReport) -> None:
        agenda = r.agenda
        if not r.changed or agenda is None:
            return
        items: list[Item] = []
        for n, seg in enumerate(agenda.segments):
            values: dict[str, Value] = {
                "segment": float(n),
                "utility": seg.utility,
                "steps": float(seg.steps),
            }
            items.append(("goal", seg.goal[0], _args(seg.goal[1]), values))
            items += [("segment-step", i.skill, i.args, {"segment": float(n)}) for i in seg.intentions]
        self.out.trace("tasks", r.run, items)
        text = " then ".join(
            f"({s.goal[0]} {id_key(s.goal[1])}) [{' '.join(str(i) for i in s.intentions)}]"
            for s in agenda.segments
        )
        self.out.event("task-plan", f"task plan {agenda.version} ({r.reason}): {text or 'no goal'}", {})
        if r.new and r.plan is not None:
            why = segment_why(agenda, r.plan)
            self.new_plan(r.plan, r.plan.source, r.plan.reason, 0.0, r.percept_seq, why)


def segment_why(agenda: Agenda | None, plan: Plan) -> tuple[Item, ...]:
    """What decided the task plan's segment under way, when ``plan`` is its plan."""
    seg = agenda.current if agenda is not None else None
    return seg.why if seg is not None and seg.intentions == plan.intentions else ()


def prediction_items(deviations: Sequence[Deviation], path: Sequence[Deviation]) -> list[Item]:
    """Per entity compared: ``predicted`` and ``observed`` values (the prediction made for the sample),
    and ``path`` (the plan's path at its nearest step), each ``{ATTR: VALUE}``."""
    out: list[Item] = []
    for kind, devs, pick in (
        ("predicted", deviations, lambda d: d.predicted),
        ("observed", deviations or path, lambda d: d.observed),
        ("path", path, lambda d: d.predicted),
    ):
        grouped: dict[tuple[str, EntityId], dict[str, Value]] = {}
        for d in devs:
            grouped.setdefault((d.type, d.id), {})[d.attr] = pick(d)
        for (t, i), values in sorted(grouped.items(), key=lambda kv: (kv[0][0], id_key(kv[0][1]))):
            out.append((kind, t, _args(i), values))
    return out
