"""Task planning: which goals to pursue, in which order, on demand or at a slow rate."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from pug_agent.cycle import Interpreter
from pug_agent.inference import InstanceKey
from pug_agent.memory import Entity
from pug_agent.motives import Ledger
from pug_agent.runtime.board import Board, pending_goals

TaskPlanner = Callable[[Sequence[Entity], Interpreter, Ledger], list[InstanceKey]]
"""``agenda(percepts, interpreter, ledger) -> goal instances``: what the task level calls."""


def goal_agenda(percepts: Sequence[Entity], interpreter: Interpreter, ledger: Ledger) -> list[InstanceKey]:
    """The fallback task planner: the pending goals, in order."""
    state = interpreter.infer(percepts)
    entries, _ = interpreter.utilities.run(state, ledger)
    return [g.key for g in pending_goals(state, entries)]


@dataclass(frozen=True)
class TaskReport:
    """What one run of the task level did: the agenda (None: no beliefs yet), whether it changed."""

    agenda: tuple[InstanceKey, ...] | None
    changed: bool = False
    run: int = 0


class TaskLevel:
    """Ask the task planner for the goal agenda; the motion level plans for its first pending goal."""

    name = "task"

    def __init__(self, planner: TaskPlanner, interpreter: Interpreter, board: Board) -> None:
        self.planner = planner
        self.interpreter = interpreter
        self.board = board
        self.runs = 0

    def step(self, now: float) -> TaskReport:
        with self.board.lock:
            beliefs = self.board.beliefs
            ledger = self.board.ledger.copy()
            interp = self.interpreter
        if beliefs is None:
            return TaskReport(None)
        agenda = tuple(self.planner(beliefs.sample.entities, interp, ledger))
        self.runs += 1
        changed = agenda != self.board.task_goals
        if changed:
            self.board.task_goals = agenda
        return TaskReport(agenda, changed, self.runs)
