"""State processing: utilities and controls of the current intentions on the newest beliefs."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import replace

from pug_agent.cycle import Interpreter
from pug_agent.memory import EntityId
from pug_agent.motives import goals
from pug_agent.runtime.board import Beliefs, Board, PerceptSample, Plan, StateOutcome
from pug_agent.skills import Controls

log = logging.getLogger("pug.agent")

Send = Callable[[Controls, PerceptSample | None, str], None]
"""``send(controls, sample, note)``: where the state level's controls go (the daemon publishes them)."""


class StateLevel:
    """Compute the cycle's utilities and controls and ``send`` them, every step.

    Zero controls go out instead of the plan's when the percepts are stale (``note``
    ``stale-percepts``), when the plan is a hold plan, was made before the percepts restarted or is a
    provisional plan past its time, counted from its first cycle (``awaiting-plan``), and when the
    step itself fails (``state-error``, then the error is raised for the loop's guard to count).
    ``step`` returns the :class:`StateOutcome` it put on the board.
    """

    name = "state"

    def __init__(
        self,
        interpreter: Interpreter,
        board: Board,
        send: Send,
        robot_id: EntityId,
        stale_after: float = 0.5,
    ) -> None:
        self.interpreter = interpreter
        self.board = board
        self.send = send
        self.robot_id = robot_id
        self.stale_after = stale_after
        self.stale = True
        self.checked: tuple[int, int] = (-1, -1)  # (plan version, id of the interpreter) checked
        self.started: tuple[int, float] = (-1, 0.0)  # (plan version, its first cycle's time)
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
            self.send(self.zero_controls(), None, "state-error")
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
        self.stale = False
        assert beliefs is not None
        if beliefs.interpreter is not None and beliefs.interpreter is not interp:
            # inferred with the knowledge before a reload: this cycle runs wholly on the new one
            beliefs = replace(beliefs, state=interp.infer(beliefs.sample.entities), interpreter=interp)
        state = beliefs.state
        entries, ledger = interp.utilities.run(state, board.ledger)
        board.ledger = ledger
        gs = goals(state, entries)
        if plan.hold or plan.epoch != beliefs.epoch or self._expired(plan, now):
            controls = self.zero_controls(interp)
            self.send(controls, beliefs.sample, "awaiting-plan")
            self.waiting_cycles += 1
            return self._done(
                StateOutcome(
                    beliefs,
                    plan.version,
                    entries,
                    gs,
                    [],
                    controls,
                    False,
                    now,
                    waiting=True,
                    note="awaiting-plan",
                    cycle=self.cycles,
                    plan=plan,
                    age=age,
                    stale_after=self.stale_after,
                )
            )
        if (plan.version, id(interp)) != self.checked:
            interp.execution.check(plan.intentions)  # the motion level validated it; a bug otherwise
            self.checked = (plan.version, id(interp))
        results, controls = interp.execution.run(state, plan.intentions)
        zeroed: list[tuple[str, float]] = []
        for values in controls.values():
            for k, v in values.items():
                if not math.isfinite(v):  # never send a non-finite control: zero it and say so
                    values[k] = 0.0
                    zeroed.append((k, v))
        self.send(controls, beliefs.sample, "")
        self.cycles += 1
        return self._done(
            StateOutcome(
                beliefs,
                plan.version,
                entries,
                gs,
                results,
                controls,
                False,
                now,
                cycle=self.cycles,
                plan=plan,
                age=age,
                stale_after=self.stale_after,
                zeroed=tuple(zeroed),
            )
        )

    def _expired(self, plan: Plan, now: float) -> bool:
        """A provisional plan past its time, counted from its first cycle here."""
        if math.isinf(plan.lasts):
            return False
        if self.started[0] != plan.version:
            self.started = (plan.version, now)
        return now - self.started[1] >= plan.lasts

    def _stale(
        self, now: float, beliefs: Beliefs | None, plan: Plan, age: float, interp: Interpreter
    ) -> StateOutcome:
        controls = self.zero_controls(interp)
        self.send(controls, None if beliefs is None else beliefs.sample, "stale-percepts")
        self.stale = True
        self.stale_cycles += 1
        return self._done(
            StateOutcome(
                beliefs,
                plan.version,
                {},
                [],
                [],
                controls,
                True,
                now,
                note="stale-percepts",
                cycle=self.cycles,
                plan=plan,
                age=age,
                stale_after=self.stale_after,
            )
        )

    def _done(self, outcome: StateOutcome) -> StateOutcome:
        self.board.outcome = outcome
        return outcome
