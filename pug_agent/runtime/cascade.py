"""The cascade: PUG's levels on one board, and the visitors that see what each step did.

From fast to slow (one module each in :mod:`pug_agent.runtime.levels`):

* belief processing infers beliefs from each new percept sample;
* state processing computes utilities and the summed controls of the current intentions on the
  newest beliefs, sends the controls, and predicts the next percepts through the processes;
* reactive execution, right after each state step, compares the new sample with the prediction made
  for it and with the plan's path (a divergence asks for a new plan at once), and moves the task
  plan on to its next segment when a segment's goal is reached;
* monitoring watches the state outcomes for the plan failing, and asks for a new plan (and a new
  task plan, when a segment of one fails);
* motion planning asks a planner for a new intention set, and installs it with its predicted
  trajectory;
* task planning asks a task planner for a sequence of motion plans, and starts executing it.

A :class:`Cascade` builds the levels (the belief and state levels share one compiled interpreter; the
planning levels have their own, so a planner never shares one with the control loop), runs each
level's step through :func:`~pug_agent.runtime.trace.tick` so that its visitors (the
:class:`~pug_agent.runtime.trace.Tracer`) see the report, and installs new knowledge between steps.
It knows nothing of Zenoh, threads or clocks: the daemon (:mod:`pug_agent.runtime.agent_node`) runs
each level on its own loop.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

from pug_agent.cycle import Interpreter
from pug_agent.knowledge import KnowledgeBase
from pug_agent.memory import EntityId
from pug_agent.runtime.board import Beliefs, Board, PerceptSample, StateOutcome
from pug_agent.runtime.confirm import Confirmation
from pug_agent.runtime.levels.belief import BeliefLevel
from pug_agent.runtime.levels.execution import ExecutionLevel, Tolerance
from pug_agent.runtime.levels.monitor import Failure, MonitorLevel
from pug_agent.runtime.levels.motion import MotionLevel, MotionReport, Planner
from pug_agent.runtime.levels.state import Send, StateLevel
from pug_agent.runtime.levels.task import TaskLevel, TaskPlanner, TaskReport
from pug_agent.runtime.trace import Visitor, tick

Interpreters = tuple[Interpreter, Interpreter, Interpreter]
"""(control, motion, task): the compiled knowledge of the levels."""


def compile_levels(kb: KnowledgeBase, threshold: float) -> Interpreters:
    """The three interpreters a cascade runs on: belief and state share the first.  They write
    no scene functions (pug_agent.compiler.pyscene): a level runs a few cycles a period, and its
    time goes to planning, which runs generated rollouts; writing one takes milliseconds of the
    process (on a worker thread too: compiling holds Python's global interpreter lock) that a
    level's step or a plan under way cannot spare, for microseconds a cycle the levels would not
    notice."""
    out = (Interpreter(kb, threshold), Interpreter(kb, threshold), Interpreter(kb, threshold))
    for interp in out:
        interp.scenes.enabled = False
    return out


class Cascade:
    """One agent's levels on one board; each step's report goes to the ``visitors``."""

    def __init__(
        self,
        interpreters: Interpreters,
        robot: EntityId,
        send: Send,
        *,
        planner: Planner,
        planner_name: str,
        task_planner: TaskPlanner,
        stale_after: float = 0.5,
        on_restart: Callable[[str], None] | None = None,
        request_plan: Callable[[str], None] = lambda _reason: None,
        wake: Callable[[str], None] = lambda _level: None,
        visitors: Sequence[Visitor] = (),
        confirm: int = 3,
        tolerances: Mapping[str, Tolerance] | None = None,
        cycle_period: float = 0.05,
    ) -> None:
        """``request_plan(reason)`` asks for a motion plan (the daemon wakes the motion loop, and the
        task loop when nothing is planned); ``wake(level)`` runs the ``"motion"`` loop (a new plan's
        path to simulate) or the ``"task"`` loop (after :meth:`request_task`) soon.  ``confirm``: the
        state cycles that confirm an achievement; ``tolerances`` and ``cycle_period`` (seconds of one
        agent cycle): reactive execution's."""
        control, planning, task = interpreters
        self.board = Board()
        self.wake = wake
        self.belief = BeliefLevel(control, self.board, resume_after=stale_after, on_restart=on_restart)
        self.state = StateLevel(control, self.board, send, robot, stale_after, Confirmation(confirm))

        def diverging(reason: str) -> None:  # ask for a plan, the one in force checked first
            self.motion.recheck = True
            request_plan(reason)

        self.execution = ExecutionLevel(
            self.board,
            request_plan,
            lambda: wake("motion"),
            diverging=diverging,
            tolerances=tolerances,
            cycle_period=cycle_period,
        )
        self.monitor = MonitorLevel(self.board, request_plan, request_task=self.request_task)
        self.motion = MotionLevel(planner, planning, self.board, planner_name)
        self.task = TaskLevel(task_planner, task, self.board)
        self.visitors = list(visitors)

    def request_task(self, reason: str) -> None:
        """Ask for a new task plan (a segment failed)."""
        self.task.request(reason)
        self.wake("task")

    # ------------------------------------------------------------------ one step of a level

    def perceive(self, sample: PerceptSample, now: float) -> Beliefs:
        return tick(self.visitors, self.belief.step, sample, now)

    def control(self, now: float) -> StateOutcome:
        """One state step, then reactive execution on what it computed."""
        outcome = tick(self.visitors, self.state.step, now)
        tick(self.visitors, self.execution.step, outcome, now)
        return outcome

    def check(self, now: float) -> Failure | None:
        return tick(self.visitors, self.monitor.step, now)

    def plan(self, now: float, clock: Callable[[], float]) -> MotionReport:
        return tick(self.visitors, self.motion.step, now, clock)

    def provisional(self, now: float, cycle: float) -> MotionReport:
        """While the board holds: the fallback at once, as a provisional plan (on the caller's thread,
        with the belief level's interpreter)."""
        return tick(self.visitors, self.motion.provisional, now, cycle, self.belief.interpreter)

    def agenda(self, now: float) -> TaskReport:
        report = tick(self.visitors, self.task.step, now)
        if report.new:
            self.wake("motion")  # the first segment's path
        return report

    # ------------------------------------------------------------------ knowledge

    def install(self, interpreters: Interpreters, now: float, also: Callable[[], None] = lambda: None) -> str:
        """Replace every level's interpreter at once, between steps (and run ``also`` under the same
        lock); the plan is kept if the new knowledge accepts it, else held.  Why it was dropped, or "".
        A state step under way finishes first: every control the state level sends after this
        returns, and after ``also`` runs, is computed with the new knowledge."""
        control, planning, task = interpreters

        def assign() -> None:  # under the board's lock: no level sees half of it
            self.belief.interpreter = control
            self.state.interpreter = control
            self.motion.interpreter = planning
            self.task.interpreter = task
            also()

        with self.state.step_lock:
            return self.board.swap(assign, control.execution.check, now)
