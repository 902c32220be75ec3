"""State processing: utilities and controls of the current intentions on the newest beliefs, and
what the processes predict those controls will make of the percepts."""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable
from dataclasses import replace

from pug_agent.cycle import Interpreter
from pug_agent.memory import EntityId
from pug_agent.runtime.board import Beliefs, Board, PerceptSample, Plan, StateOutcome
from pug_agent.runtime.confirm import Confirmation
from pug_agent.skills import Controls

log = logging.getLogger("pug.agent")

Send = Callable[[Controls, PerceptSample | None, str], None]
"""``send(controls, sample, note)``: where the state level's controls go (the daemon publishes them)."""


class StateLevel:
    """Compute the cycle's utilities and controls and ``send`` them, every step.

    One :meth:`Interpreter.cycle` on the newest percepts and the plan's intentions gives the
    utilities, the controls and the percepts the processes predict one agent cycle later under those
    controls (``StateOutcome.prediction``, which reactive execution compares with the next sample).
    Achievements are paid into the board's ledger once ``confirmation`` confirms them.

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
        confirmation: Confirmation | None = None,
    ) -> None:
        self.interpreter = interpreter
        self.board = board
        self.send = send
        self.robot_id = robot_id
        self.stale_after = stale_after
        self.confirmation = confirmation or Confirmation()
        self.stale = True
        self.started: tuple[int, float] = (-1, 0.0)  # (plan version, its first cycle's time)
        self.cycles = 0
        self.stale_cycles = 0
        self.waiting_cycles = 0
        # held for a whole step, from reading the interpreter to sending its control: new knowledge
        # is installed between two steps (Cascade.install), never under one
        self.step_lock = threading.Lock()

    def zero_controls(self, interpreter: Interpreter | None = None) -> Controls:
        out: Controls = {}
        for t, attrs in (interpreter or self.interpreter).kb.control_attrs().items():
            out[(t, self.robot_id)] = dict.fromkeys(attrs, 0.0)
        return out

    def step(self, now: float) -> StateOutcome:
        with self.step_lock:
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
        waiting = plan.hold or plan.epoch != beliefs.epoch or self._expired(plan, now)
        intentions = () if waiting else plan.intentions
        result = interp.cycle(
            beliefs.sample.entities, intentions, board.ledger, record=False, memory=board.memory
        )
        # PID skills' intentions carry their track to the next cycle; those not in this cycle's
        # set (a new plan without them, a hold, a restart) start again from 0 (pug_agent.pid)
        board.memory = result.memory
        if beliefs.interpreter is not None and beliefs.interpreter is not interp:
            # inferred with the knowledge before a reload: this cycle ran wholly on the new one
            beliefs = replace(beliefs, state=result.state, interpreter=interp)
        board.ledger, achieved, confirming = self.confirmation.settle(
            board.ledger, result.ledger, (beliefs.epoch, beliefs.sample.seq)
        )
        if waiting:
            controls = self.zero_controls(interp)
            self.send(controls, beliefs.sample, "awaiting-plan")
            self.waiting_cycles += 1
            return self._done(
                StateOutcome(
                    beliefs,
                    plan.version,
                    result.utilities,
                    result.goals,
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
                    prediction=tuple(result.next_percepts),  # no intention: what zero controls make
                    achieved=achieved,
                    confirming=confirming,
                )
            )
        controls = result.controls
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
                result.utilities,
                result.goals,
                result.intentions,
                controls,
                False,
                now,
                cycle=self.cycles,
                plan=plan,
                age=age,
                stale_after=self.stale_after,
                zeroed=tuple(zeroed),
                prediction=tuple(result.next_percepts),
                achieved=achieved,
                confirming=confirming,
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
        self.confirmation.reset()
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
