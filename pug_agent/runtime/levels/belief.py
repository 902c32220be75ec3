"""Belief processing: infer beliefs from each new percept sample; restart the board when they restart."""

from __future__ import annotations

from collections.abc import Callable

from pug_agent.cycle import Interpreter
from pug_agent.runtime.board import Beliefs, Board, PerceptSample
from pug_agent.runtime.restarts import discontinuity


class BeliefLevel:
    """Infer from each new sample; a sample that breaks the percepts' continuity restarts the board.

    ``resume_after`` is the gap (seconds) that makes a sample a resumption after an outage (the
    state level's staleness limit); ``on_restart(reason)`` is called after each restart (the daemon
    wakes the planners).  ``step`` returns the :class:`Beliefs` it put on the board, with ``restart``
    saying why the sample began a new epoch.
    """

    name = "belief"

    def __init__(
        self,
        interpreter: Interpreter,
        board: Board,
        *,
        resume_after: float = 0.5,
        on_restart: Callable[[str], None] | None = None,
    ) -> None:
        self.interpreter = interpreter
        self.board = board
        self.resume_after = resume_after
        self.on_restart = on_restart
        self.count = 0
        self.restarts = 0

    def step(self, sample: PerceptSample, now: float) -> Beliefs:
        interp = self.interpreter  # one interpreter for the whole step, even if a reload swaps it
        previous = self.board.beliefs
        reason = discontinuity(None if previous is None else previous.sample, sample, self.resume_after)
        if reason is not None:
            self.board.restart(reason, now)  # the plan dropped for a hold plan of a new epoch
            self.restarts += 1
            if self.on_restart is not None:
                self.on_restart(reason)
        state = interp.infer(sample.entities)
        self.count += 1
        beliefs = Beliefs(sample, state, now, self.board.epoch, interp, self.count, reason or "")
        self.board.beliefs = beliefs  # one assignment: readers see the old or the new, never half
        return beliefs
