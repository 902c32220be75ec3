"""Task planning: a sequence of motion plans to execute, one segment per goal, on demand.

The task planner returns the segments of its best plan: each a goal and the intentions that pursue it.
The level puts them on the board as the :class:`~pug_agent.runtime.board.Agenda` and installs the
intentions of the first segment whose goal has not been reached as the plan; reactive execution
(:mod:`pug_agent.runtime.levels.execution`) moves on to the next segment when a segment's goal is
reached, and monitoring asks for a new task plan when a segment fails.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

from pug_agent.cycle import Interpreter
from pug_agent.memory import Entity, id_key
from pug_agent.motives import Ledger
from pug_agent.pid import Memory
from pug_agent.runtime.board import Agenda, Board, Plan, Segment, paid, pending_goals
from pug_agent.runtime.levels.motion import intentions_for, memory_kw


class TaskPlanner(Protocol):
    """``plan(percepts, interpreter, ledger, *, memory=None) -> segments``: what the task level calls;
    ``memory`` as for the motion level's :class:`~pug_agent.runtime.levels.motion.Planner` (given only
    when there is some)."""

    def __call__(
        self,
        percepts: Sequence[Entity],
        interpreter: Interpreter,
        ledger: Ledger,
        *,
        memory: Memory | None = None,
    ) -> list[Segment]: ...


def goal_agenda(
    percepts: Sequence[Entity], interpreter: Interpreter, ledger: Ledger, *, memory: Memory | None = None
) -> list[Segment]:
    """The fallback task planner: one segment per pending goal, in order, with the skills that target
    it (``memory`` changes nothing of that)."""
    state = interpreter.infer(percepts)
    entries, _ = interpreter.utilities.run(state, ledger)
    return [
        Segment(g.key, tuple(intentions_for(interpreter.kb, g.key))) for g in pending_goals(state, entries)
    ]


def show_segment(agenda: Agenda, index: int) -> str:
    seg = agenda.segments[index]
    goal = f"({seg.goal[0]} {id_key(seg.goal[1])})"
    return f"segment {index + 1}/{len(agenda.segments)} for {goal}"


def start_segment(board: Board, agenda: Agenda, now: float, source: str) -> tuple[Agenda, Plan | None, bool]:
    """Put ``agenda`` on the board at its first segment whose goal has not been paid, and install that
    segment's intentions as the plan: (the agenda, the plan in force or None when refused, whether it
    is new).  An agenda whose every goal has been paid installs nothing."""
    index = agenda.index
    while index < len(agenda.segments) and paid(board.ledger, agenda.segments[index].goal):
        index += 1
    agenda = Agenda(agenda.segments, index, agenda.version, agenda.epoch, agenda.generation, agenda.source)
    with board.lock:
        if (agenda.epoch, agenda.generation) != (board.epoch, board.generation):
            return agenda, None, False
        board.agenda = agenda
    seg = agenda.current
    if seg is None:
        return agenda, None, False
    plan, new = board.offer(
        seg.intentions, source, show_segment(agenda, index), now, 0.0,
        epoch=agenda.epoch, generation=agenda.generation,
    )  # fmt: skip
    return agenda, plan, new


@dataclass(frozen=True)
class TaskReport:
    """What one run of the task level did: the agenda (None: no beliefs yet, or discarded), whether
    it changed, and the plan it installed (``new``: a new version)."""

    agenda: Agenda | None
    changed: bool = False
    run: int = 0
    plan: Plan | None = None
    new: bool = False
    reason: str = ""
    discarded: bool = False
    percept_seq: int = -1  # of the percepts it was made from


class TaskLevel:
    """Ask the task planner for a task plan, and start executing it."""

    name = "task"

    def __init__(
        self, planner: TaskPlanner, interpreter: Interpreter, board: Board, source: str = "task"
    ) -> None:
        self.planner = planner
        self.interpreter = interpreter
        self.board = board
        self.source = source
        self.reason = "on demand"
        self.runs = 0
        self.versions = 0
        self.discarded = 0

    def request(self, reason: str) -> None:
        """Why the next run plans (the daemon also wakes the loop)."""
        self.reason = reason

    def step(self, now: float) -> TaskReport:
        board = self.board
        with board.lock:
            beliefs = board.beliefs
            ledger = board.ledger.copy()
            interp = self.interpreter
            generation = board.generation
            memory = board.memory
        if beliefs is None:
            return TaskReport(None)
        reason, self.reason = self.reason, "on demand"
        segments = tuple(self.planner(beliefs.sample.entities, interp, ledger, **memory_kw(memory)))
        self.runs += 1
        old = board.agenda
        if (
            old is not None
            and old.segments == segments
            and (old.epoch, old.generation)
            == (
                beliefs.epoch,
                generation,
            )
        ):
            return TaskReport(old, False, self.runs, board.plan, False, reason, False, beliefs.sample.seq)
        self.versions += 1
        agenda = Agenda(segments, 0, self.versions, beliefs.epoch, generation, self.source)
        agenda, plan, new = start_segment(board, agenda, now, self.source)
        if board.agenda is not agenda:  # the percepts restarted or the knowledge changed meanwhile
            self.discarded += 1
            return TaskReport(None, False, self.runs, None, False, reason, True, beliefs.sample.seq)
        return TaskReport(agenda, True, self.runs, plan, new, reason, False, beliefs.sample.seq)
