"""Reactive execution: each new sample against what was predicted for it, and the task plan's segments.

The paper's reactive execution generates trajectories in the environment by feedback control (the state
level's controls); this level watches them, after every state step, on the state level's thread:

1. **Predicted against observed.**  Each state cycle predicts, through the processes, the percepts one
   agent cycle after its sample under the controls it sent (``StateOutcome.prediction``).  When the
   next cycle runs on a *new* sample, taken ``n`` agent cycles after the predicting one (from the
   samples' stamps), the prediction for it is the predicting sample plus ``n`` times the predicted
   change of one cycle; each attribute with a :class:`Tolerance` is compared.  An error beyond its
   tolerance on one sample is a divergence: the world did what the processes cannot explain (a push, a
   slip, a teleport).
2. **Along the plan's path.**  The plan's simulated trajectory (:class:`~pug_agent.runtime.board.
   PlanPath`) says which percepts the plan goes through.  Each new sample is matched with the nearest
   step of the path at or after the last step matched (within ``window`` steps: the robot may be late
   or early, not elsewhere); when even the nearest step is beyond ``path_factor`` times the tolerances
   on ``off_path_for`` samples in a row, the plan is diverging from its path.
3. **The task plan.**  When the goal of the segment under way has been paid (the achievement
   confirmed), the next segment whose goal has not been paid is started: its intentions become the
   plan (the motion level then simulates its path).  After the last, planning is asked for whatever
   may still be pending.

A divergence asks for a new plan at once (``diverging``: the motion level first checks whether the plan
in force still works from here); the same plan and path are not reported again within ``cooldown``
seconds.  Tolerances are per attribute, in the attribute's units, and an
attribute without one is not compared (the defaults, :data:`DEFAULT_TOLERANCES`, and why:
docs/semantics.md, "Predictions and divergence").
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace

from pug_agent.memory import Entity, EntityId, id_key
from pug_agent.runtime.board import Agenda, Board, Plan, PlanPath, StateOutcome, paid
from pug_agent.runtime.levels.task import show_segment, start_segment

NOISE_SIGMAS = 4.0  # of the difference of two readings (sqrt(2) sigma): a false alarm in 16,000
CHANGE_SHARE = 0.5  # of the change predicted: the processes' one-cycle model is trusted less for big ones


@dataclass(frozen=True)
class Tolerance:
    """How far an observed value may be from its prediction, in the attribute's units: ``limit``, the
    model's own error; plus ``NOISE_SIGMAS`` standard deviations of the difference of two readings of a
    sensor whose noise is ``noise``; plus ``CHANGE_SHARE`` of the change predicted.  ``period`` for
    values that wrap around (360 for degrees), 0 for none."""

    limit: float
    period: float = 0.0
    noise: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.limit) and self.limit > 0):
            raise ValueError(f"a tolerance must be a positive number, got {self.limit}")
        if not (math.isfinite(self.period) and self.period >= 0):
            raise ValueError(f"a period must be 0 or a positive number, got {self.period}")
        if not (math.isfinite(self.noise) and self.noise >= 0):
            raise ValueError(f"a sensor's noise must be 0 or a positive number, got {self.noise}")

    def allowed(self, change: float, factor: float = 1.0) -> float:
        """The error allowed when ``change`` was predicted (``factor`` times the model's limit)."""
        return factor * self.limit + NOISE_SIGMAS * math.sqrt(2.0) * self.noise + CHANGE_SHARE * abs(change)

    def difference(self, a: float, b: float) -> float:
        """``a - b``, into [-period/2, period/2) when the values wrap."""
        d = a - b
        if self.period > 0:
            half = self.period / 2.0
            d = (d + half) % self.period - half
        return d


# what the processes of knowledge/robot2d miss over one agent cycle live, measured without noise (at
# most 0.03 m and 3 degrees: the control in force for part of a cycle is the previous one), with room:
# docs/semantics.md, "Predictions and divergence"
DEFAULT_TOLERANCES: Mapping[str, Tolerance] = {"distance": Tolerance(0.1), "angle": Tolerance(6.0, 360.0)}


def parse_tolerance(text: str) -> tuple[str, Tolerance]:
    """``ATTR=LIMIT`` or ``ATTR=LIMIT:PERIOD`` (``angle=6:360``); ValueError saying what is wrong."""
    attr, limit, period = _assignment(
        text, "a tolerance is ATTR=LIMIT or ATTR=LIMIT:PERIOD (e.g. angle=6:360)"
    )
    try:
        return attr, Tolerance(float(limit), float(period) if period else 0.0)
    except ValueError as exc:
        raise ValueError(f"tolerance {text!r}: {exc}") from None


def parse_noise(text: str) -> tuple[str, float]:
    """``ATTR=SIGMA`` (``distance=0.05``): the standard deviation of a sensor's readings of ATTR."""
    attr, sigma, extra = _assignment(text, "a sensor's noise is ATTR=SIGMA (e.g. distance=0.05)")
    try:
        value = float(sigma)
    except ValueError:
        value = math.nan
    if extra or not (math.isfinite(value) and value >= 0):
        raise ValueError(f"sensor noise {text!r}: SIGMA must be 0 or a positive number")
    return attr, value


def _assignment(text: str, usage: str) -> tuple[str, str, str]:
    attr, sep, rest = text.partition("=")
    if not sep or not attr or any(c in attr for c in "^ ():;"):
        raise ValueError(f"{usage}, got {text!r}")
    value, _, extra = rest.partition(":")
    return attr, value, extra


def tolerances(
    limits: Mapping[str, Tolerance] | None = None, noise: Mapping[str, float] | None = None
) -> dict[str, Tolerance]:
    """The defaults, replaced or extended by ``limits``, with the sensor ``noise`` of each attribute."""
    out = dict(DEFAULT_TOLERANCES)
    out.update(limits or {})
    for attr, sigma in (noise or {}).items():
        if attr not in out:
            raise ValueError(f"sensor noise for {attr!r}, which has no tolerance (give one with --tolerance)")
        t = out[attr]
        out[attr] = Tolerance(t.limit, t.period, sigma)
    return out


@dataclass(frozen=True)
class Deviation:
    """One attribute of one entity: what was predicted, what was observed, how far apart."""

    type: str
    id: EntityId
    attr: str
    predicted: float
    observed: float
    error: float  # |observed - predicted|, wrapped
    limit: float  # the error allowed

    @property
    def ratio(self) -> float:
        return self.error / self.limit

    def text(self) -> str:
        return (
            f"({self.type} {id_key(self.id)}) {self.attr} observed {self.observed:.3g}, predicted "
            f"{self.predicted:.3g} (allowed {self.limit:.3g})"
        )


@dataclass(frozen=True)
class ExecutionReport:
    """What reactive execution saw after one state step.

    ``deviations``: every attribute compared with the prediction made for this sample, ``cycles``
    agent cycles after the predicting one (empty: no comparison); ``path_step`` the nearest step of the
    plan's path (-1: none) and ``path`` the deviations there; ``diverging`` why the plan is diverging
    ("" when it is not, or was said already: ``reported``); ``advanced`` the segment started, or
    ``finished`` the task plan's end, with the ``plan`` installed for it.
    """

    outcome: StateOutcome | None
    deviations: tuple[Deviation, ...] = ()
    cycles: float = 0.0
    path_step: int = -1
    path: tuple[Deviation, ...] = ()
    off_path: int = 0
    diverging: str = ""
    kind: str = ""  # "prediction" or "path"
    reported: bool = False
    plan_version: int = 0
    advanced: str = ""
    finished: bool = False
    plan: Plan | None = None
    new: bool = False
    agenda: Agenda | None = field(default=None, compare=False)

    @property
    def worst(self) -> Deviation | None:
        return max(self.deviations, key=lambda d: d.ratio, default=None)

    @property
    def path_error(self) -> float:
        """The largest deviation at the nearest step of the path, in tolerances (NaN: no path)."""
        return max((d.ratio for d in self.path), default=math.nan)


def _by_key(entities: Sequence[Entity]) -> dict[tuple[str, EntityId], Entity]:
    return {(e.type, e.id): e for e in entities}


def _number(e: Entity | None, attr: str) -> float | None:
    if e is None:
        return None
    v = e.attrs.get(attr)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        return None
    return float(v)


class ExecutionLevel:
    """Compare each new sample with its prediction and the plan's path; run the task plan's segments."""

    name = "execution"

    def __init__(
        self,
        board: Board,
        request_plan: Callable[[str], None] = lambda _reason: None,
        wake_motion: Callable[[], None] = lambda: None,
        *,
        diverging: Callable[[str], None] | None = None,
        tolerances: Mapping[str, Tolerance] | None = None,
        cycle_period: float = 0.05,
        path_factor: float = 4.0,
        window: int = 40,
        off_path_for: int = 2,
        max_cycles: float = 4.0,
        cooldown: float = 1.0,
    ) -> None:
        if not (math.isfinite(cycle_period) and cycle_period > 0):
            raise ValueError(f"the agent cycle's period must be positive, got {cycle_period}")
        self.board = board
        self.request_plan = request_plan  # when the task plan is done
        self.diverging = diverging or request_plan  # when the world diverged from what was predicted
        self.wake_motion = wake_motion
        self.tolerances = dict(DEFAULT_TOLERANCES if tolerances is None else tolerances)
        self.cycle_period = cycle_period
        self.path_factor = path_factor
        self.window = window
        self.off_path_for = off_path_for
        self.max_cycles = max_cycles
        self.cooldown = cooldown
        self.previous: StateOutcome | None = None  # the last state cycle, with its prediction
        self.earlier: dict[tuple[str, EntityId, str], float] = {}  # the changes of the one before it
        self.path_key: tuple[int, int, float] | None = None  # (plan version, epoch, stamp) followed
        self.path_index = 0
        self.off_path = 0
        self.reported: tuple[object, ...] | None = None
        self.last_report = -math.inf
        self.compared = 0
        self.divergences = 0
        self.segments_done = 0

    # ------------------------------------------------------------------ comparisons

    def rates(self, outcome: StateOutcome | None) -> dict[tuple[str, EntityId, str], float]:
        """The change of one agent cycle that ``outcome``'s prediction says its controls make, per
        entity and attribute compared."""
        if outcome is None or outcome.beliefs is None or not outcome.prediction:
            return {}
        start = _by_key(outcome.beliefs.sample.entities)
        out: dict[tuple[str, EntityId, str], float] = {}
        for p in outcome.prediction:
            for attr, tol in self.tolerances.items():
                v1, v0 = _number(p, attr), _number(start.get((p.type, p.id)), attr)
                if v1 is not None and v0 is not None:
                    out[(p.type, p.id, attr)] = tol.difference(v1, v0)
        return out

    def predicted_against_observed(
        self,
        before: StateOutcome,
        now: StateOutcome,
        earlier: Mapping[tuple[str, EntityId, str], float] | None = None,
    ) -> tuple[float, list[Deviation]]:
        """The prediction ``before`` made, carried to ``now``'s sample, against that sample.

        ``before``'s controls took effect only when its cycle ran, ``before.age`` seconds after its
        sample arrived; until then the controls before them (whose changes per cycle are
        ``earlier``) were in force, so the prediction is the sum of both over their shares of the
        interval.  Half the difference of the two controls' changes is allowed more: when exactly
        the robot switched is not known to a fraction of a cycle.
        """
        assert before.beliefs is not None and now.beliefs is not None
        cycles = (now.beliefs.sample.stamp - before.beliefs.sample.stamp) / self.cycle_period
        if not (0.0 < cycles <= self.max_cycles) or not before.prediction:
            return cycles, []
        late = min(cycles, before.age / self.cycle_period) if math.isfinite(before.age) else 0.0
        start = _by_key(before.beliefs.sample.entities)
        seen = _by_key(now.beliefs.sample.entities)
        rates = self.rates(before)
        out: list[Deviation] = []
        for (t, ident, attr), rate in rates.items():
            tol = self.tolerances[attr]
            v0, obs = _number(start.get((t, ident)), attr), _number(seen.get((t, ident)), attr)
            if v0 is None or obs is None:
                continue
            old = rate if earlier is None else earlier.get((t, ident, attr), rate)
            change = late * old + (cycles - late) * rate
            predicted = v0 + change
            if tol.period > 0:
                predicted = tol.difference(predicted, 0.0)
            error = abs(tol.difference(obs, predicted))
            allowed = tol.allowed(change) + CHANGE_SHARE * abs(rate - old)
            out.append(Deviation(t, ident, attr, predicted, obs, error, allowed))
        return cycles, out

    def along_path(self, path: PlanPath, sample: Sequence[Entity]) -> tuple[int, list[Deviation]]:
        """The nearest step of ``path`` to ``sample`` at or after the last one matched, and the
        deviations there (against the path's tolerances)."""
        seen = _by_key(sample)
        best: tuple[float, int, list[Deviation]] | None = None
        last = min(len(path.frames) - 1, self.path_index + self.window)
        for index in range(self.path_index, last + 1):
            devs: list[Deviation] = []
            after = _by_key(path.frames[min(index + 1, len(path.frames) - 1)])
            for p in path.frames[index]:
                key = (p.type, p.id)
                for attr, tol in self.tolerances.items():
                    v, obs = _number(p, attr), _number(seen.get(key), attr)
                    if v is None or obs is None:
                        continue
                    step = _number(after.get(key), attr)  # half a step's change: the path is discrete
                    limit = tol.allowed(0.0 if step is None else tol.difference(step, v), self.path_factor)
                    devs.append(Deviation(p.type, p.id, attr, v, obs, abs(tol.difference(obs, v)), limit))
            score = max((d.ratio for d in devs), default=0.0)
            if best is None or score < best[0]:
                best = (score, index, devs)
        if best is None:
            return -1, []
        self.path_index = best[1]
        return best[1], best[2]

    # ------------------------------------------------------------------ the step

    def step(self, outcome: StateOutcome | None, now: float) -> ExecutionReport:
        if outcome is None or outcome.stale or outcome.beliefs is None:
            self.previous, self.earlier = None, {}
            self.off_path = 0
            return ExecutionReport(outcome)
        beliefs = outcome.beliefs
        before, earlier = self.previous, self.earlier
        self.previous, self.earlier = outcome, self.rates(before)
        if outcome.waiting:  # zero controls, no plan to follow: what they predict is kept, for later
            self.off_path = 0
            return ExecutionReport(outcome)
        fresh = before is None or before.beliefs is None or before.beliefs.sample is not beliefs.sample
        if before is not None and before.beliefs is not None and before.beliefs.epoch != beliefs.epoch:
            before = None
        cycles, deviations, path_step, along = 0.0, list[Deviation](), -1, list[Deviation]()
        if fresh:
            if before is not None:
                cycles, deviations = self.predicted_against_observed(before, outcome, earlier or None)
                self.compared += bool(deviations)
            path = self.board.path
            if path is not None and path.plan_version == outcome.plan_version and path.epoch == beliefs.epoch:
                key = (path.plan_version, path.epoch, path.stamp)
                if key != self.path_key:
                    self.path_key, self.path_index, self.off_path = key, 0, 0
                path_step, along = self.along_path(path, beliefs.sample.entities)
                off = any(d.ratio > 1.0 for d in along)
                self.off_path = self.off_path + 1 if off else 0
        why, kind = "", ""
        worst = max(deviations, key=lambda d: d.ratio, default=None)
        if worst is not None and worst.ratio > 1.0:
            why, kind = f"diverging from the prediction: {worst.text()}", "prediction"
        elif self.off_path >= self.off_path_for and along:
            far = max(along, key=lambda d: d.ratio)
            why = f"off the path of plan {outcome.plan_version} near its step {path_step}: {far.text()}"
            kind = "path"
        reported = False
        if why:
            tag = (outcome.plan_version, self.path_key)
            if tag != self.reported or now - self.last_report >= self.cooldown:
                self.reported, self.last_report, reported = tag, now, True
                self.divergences += 1
                self.off_path = 0
                self.diverging(why)
        report = ExecutionReport(
            outcome,
            tuple(deviations),
            cycles,
            path_step,
            tuple(along),
            self.off_path,
            why,
            kind,
            reported,
            outcome.plan_version,
        )
        return self._segments(report, now)

    def _segments(self, report: ExecutionReport, now: float) -> ExecutionReport:
        """Move the task plan on when the goal of its segment under way has been paid."""
        board = self.board
        with board.lock:
            agenda, ledger = board.agenda, board.ledger
            current = (board.epoch, board.generation)
        seg = None if agenda is None else agenda.current
        if agenda is None or seg is None or (agenda.epoch, agenda.generation) != current:
            return report
        if not paid(ledger, seg.goal):
            return report
        self.segments_done += 1
        moved = Agenda(agenda.segments, agenda.index + 1, agenda.version, agenda.epoch, agenda.generation,
                       agenda.source)  # fmt: skip
        moved, plan, new = start_segment(board, moved, now, agenda.source or "task")
        if moved.current is None:
            self.request_plan(f"task plan {agenda.version} done")
            return replace(report, finished=True, agenda=moved)
        self.wake_motion()  # for the new segment's path
        return replace(report, advanced=show_segment(moved, moved.index), plan=plan, new=new, agenda=moved)
