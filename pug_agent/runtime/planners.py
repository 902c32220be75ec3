"""The planners the agent's planning levels call: ``pug_agent.planning``'s, or the fallbacks.

The motion level calls ``plan(percepts, interpreter, ledger, goals=None) -> intentions``
(:class:`pug_agent.runtime.levels.motion.Planner`; here with what decided them, ``Planned``); the
task level calls
``agenda(percepts, interpreter, ledger) -> segments``: the motion plans of the best task plan, each
with the goal it pursues, in the order to execute them.  Here they
are adapters over :func:`pug_agent.planning.motion.plan_motion` and
:func:`pug_agent.planning.task.plan_task` (the task plan's budget cut to a few seconds); when the
planning package is missing, the goal planner and the goal agenda of the levels
stand in.
"""

from __future__ import annotations

import importlib
import logging
import math
from collections.abc import Collection, Sequence
from typing import Any

from pug_agent.cycle import Interpreter
from pug_agent.inference import InstanceKey
from pug_agent.memory import Entity
from pug_agent.motives import Ledger
from pug_agent.pid import Memory
from pug_agent.runtime.board import Item, Segment
from pug_agent.runtime.levels.motion import Planned, Planner, goal_planner
from pug_agent.runtime.levels.task import TaskPlanner, goal_agenda

log = logging.getLogger("pug.agent")

# The motion planner keeps its own budget (2 s): it finishes Figure 1 in a few hundred ms, and a
# budget it never reaches keeps its plans independent of the machine's load.  The task planner's
# default (20 s) is cut to what an on-demand call may take.
TASK_SECONDS = 3.0


def _module(name: str) -> Any:
    try:
        return importlib.import_module(name)
    except ImportError as exc:
        log.info("no %s (%s): using the fallback", name, exc)
        return None


def motion_adapter(motion: Any, simulated_time: bool = False, sampling: Any = None) -> Planner:
    # in lockstep the budget counts simulated time, which stands still while the planner thinks
    sampling = sampling or motion.Sampling()
    seconds = math.inf if simulated_time else motion.MotionParams.seconds
    params = motion.MotionParams(seconds=seconds, sampling=sampling)

    def plan(
        percepts: Sequence[Entity],
        interpreter: Interpreter,
        ledger: Ledger,
        goals: Collection[InstanceKey] | None = None,
        *,
        memory: Memory | None = None,
    ) -> Planned:
        found = motion.plan_motion(interpreter, percepts, ledger, params, goals=goals, memory=memory)
        return Planned(tuple(found.intentions), decided(found.rollout, params.sampling))

    return plan


def decided(rollout: Any, sampling: Any) -> tuple[Item, ...]:
    """What decided a plan, as trace items: ``risk``, the measure of its sampled utilities (knowledge
    that draws), and a ``stage`` for each part of its composite intentions along its simulation."""
    out: list[Item] = []
    sampled = sampling.explain(rollout)
    if sampled is not None:
        u = sampled.utilities
        out.append(("risk", sampled.risk, (), {
            "measure": rollout.utility, "nominal": sampled.nominal, "samples": float(len(u)),
            "min": min(u), "max": max(u), "mean": sum(u) / len(u), "tail": sampled.tail,
        }))  # fmt: skip
    for st in rollout.stages:
        out.append(("stage", st.intention.skill, st.intention.args, {
            "depth": float(st.depth), "start": float(st.start), "end": float(st.end),
            "done": 1.0 if st.done else 0.0,
        }))  # fmt: skip
    return tuple(out)


def task_adapter(task: Any, simulated_time: bool = False, sampling: Any = None) -> TaskPlanner:
    motion = task.MotionParams() if sampling is None else task.MotionParams(sampling=sampling)
    params = task.TaskParams(n_plans=1, seconds=math.inf if simulated_time else TASK_SECONDS, motion=motion)

    def agenda(
        percepts: Sequence[Entity], interpreter: Interpreter, ledger: Ledger, *, memory: Memory | None = None
    ) -> list[Segment]:
        result = task.plan_task(interpreter, percepts, ledger, params, memory=memory)
        if not result.plans:
            return goal_agenda(percepts, interpreter, ledger)
        return [
            Segment(s.goal, tuple(s.intentions), s.utility, s.steps, decided(s.rollout, motion.sampling))
            for s in result.plans[0].segments
        ]

    return agenda


def resolve_planners(
    kind: str = "auto", simulated_time: bool = False, sampling: Any = None
) -> tuple[Planner, str, TaskPlanner, str]:
    """(motion planner, its name, task planner, its name); ``kind`` ``"goals"`` forces the fallbacks.

    ``simulated_time`` (lockstep): the planners' time budgets count simulated time, which does not pass
    while they plan, so only their step and node budgets and their own stopping rules end a search.
    ``sampling``: how knowledge that draws is sampled (``pug_agent.planning.rollout.Sampling``; None:
    the planners' default)."""
    if kind == "goals":
        return goal_planner, "goal-fallback", goal_agenda, "goal-agenda"
    motion = _module("pug_agent.planning.motion")
    task = _module("pug_agent.planning.task")
    return (
        motion_adapter(motion, simulated_time, sampling) if motion else goal_planner,
        "motion-planner" if motion else "goal-fallback",
        task_adapter(task, simulated_time, sampling) if task else goal_agenda,
        "task-planner" if task else "goal-agenda",
    )
