"""``pug plan`` and ``pug plot``: motion and task planning from the command line.

``pug plan KB... --percepts FILE [--task] [--explain] [--json]`` plans and
prints the plan (schemas/cli/plan.json, schemas/cli/plan-task.json).
``pug plot KB... --percepts FILE --out FILE`` plans (or takes ``--intentions``),
simulates and draws the trajectory as a PNG, PDF or SVG (needs the ``plot`` extra, matplotlib).

Exit codes: 0 when the best plan is acceptable: it reaches its goals (motion: every
one; task: at least one, with a complete plan of high enough utility found) with a
utility of 0 or more; 1 when not, and the last line says why; 2 bad input.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

from pug_agent.cli import dump_json
from pug_agent.errors import PugError
from pug_agent.planning.motion import MotionParams
from pug_agent.planning.rollout import RISKS, Sampling
from pug_agent.planning.task import TaskParams

Json = dict[str, Any]


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("kb", nargs="+", metavar="KB", help="knowledge files or folders of .lisp files")
    p.add_argument("--percepts", required=True, metavar="FILE", help="the starting percepts")
    p.add_argument(
        "--threshold", type=float, default=0.5, metavar="X", help="veracity at which a belief is held (0.5)"
    )
    d = MotionParams()
    g = p.add_argument_group("motion planning")
    g.add_argument(
        "--horizon", type=int, default=d.horizon, metavar="N", help=f"steps per simulation ({d.horizon})"
    )
    g.add_argument("--dt", type=float, default=d.dt, metavar="X", help=f"step size in cycles ({d.dt:g})")
    g.add_argument(
        "--patience",
        type=int,
        default=d.patience,
        metavar="N",
        help=f"rounds without improvement before halting ({d.patience})",
    )
    g.add_argument(
        "--max-rounds",
        type=int,
        default=d.max_rounds,
        metavar="N",
        help=f"rounds of repair (each tries the candidates and keeps the best) at most ({d.max_rounds})",
    )
    g.add_argument(
        "--max-intentions",
        type=int,
        default=d.max_intentions,
        metavar="N",
        help=f"plan size limit ({d.max_intentions})",
    )
    g.add_argument(
        "--max-candidates",
        type=int,
        default=d.max_candidates,
        metavar="N",
        help=f"candidates per round ({d.max_candidates})",
    )
    g.add_argument(
        "--seconds",
        type=float,
        default=None,
        metavar="S",
        help=f"time budget (motion {d.seconds:g}, task {TaskParams().seconds:g})",
    )
    g.add_argument("--max-steps", type=int, default=None, metavar="N", help="simulated-step budget")
    g.add_argument(
        "--interpreter",
        action="store_true",
        help="simulate one plan after another on the scalar backend, never in batches on the columnar one",
    )
    add_sampling_args(p)


def add_sampling_args(p: argparse.ArgumentParser) -> None:
    """The options of a planner's sampling, for knowledge that draws (``pug plan``, ``pug agent``,
    ``pug planner``)."""
    s = Sampling()
    r = p.add_argument_group("knowledge that draws (normal, uniform): docs/semantics.md")
    r.add_argument(
        "--samples",
        type=int,
        default=s.samples,
        metavar="K",
        help=f"sampled simulations per candidate ({s.samples}; 0: only the nominal one, deterministic)",
    )
    r.add_argument("--seed", type=int, default=s.seed, metavar="N", help=f"the samples' seed ({s.seed})")
    r.add_argument(
        "--risk", choices=RISKS, default=s.risk, help=f"a candidate's score over its samples ({s.risk})"
    )
    r.add_argument(
        "--tail",
        type=float,
        default=s.tail,
        metavar="F",
        help=f"the worst fraction cvar averages ({s.tail:g})",
    )


def sampling_of(args: argparse.Namespace) -> Sampling:
    """The sampling the options say; :class:`PugError` for a bad one."""
    try:
        return Sampling(args.samples, args.seed, args.risk, args.tail)
    except ValueError as exc:
        raise PugError(f"bad planning parameter: {exc}") from None


def sampling_argv(s: Sampling) -> list[str]:
    """The options that say ``s`` (for a planner process another one starts)."""
    return ["--samples", str(s.samples), "--seed", str(s.seed), "--risk", s.risk, "--tail", repr(s.tail)]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "plan",
        help="find a motion plan (or with --task, task plans) by mental simulation",
        description="Plan from a percepts file by mental simulation: a motion plan (the intentions whose "
        "simulated trajectory reaches the goals), or with --task sequences of motion plans.  Exit 0 when "
        "the goals are reached (motion) or a plan of high enough utility is found (task), 1 when not, 2 "
        "on bad input.  docs/planning.md",
    )
    _common(p)
    t = p.add_argument_group("task planning")
    t.add_argument("--task", action="store_true", help="search sequences of motion plans")
    t.add_argument(
        "--max-length",
        type=int,
        default=TaskParams().max_length,
        metavar="N",
        help=f"motion plans per task plan ({TaskParams().max_length})",
    )
    t.add_argument(
        "--plans",
        type=int,
        default=TaskParams().n_plans,
        metavar="N",
        help=f"stop after N plans of high enough utility ({TaskParams().n_plans})",
    )
    t.add_argument(
        "--min-utility",
        type=float,
        default=TaskParams().min_utility,
        metavar="U",
        help="what counts as high enough (0)",
    )
    t.add_argument(
        "--max-nodes",
        type=int,
        default=TaskParams().max_nodes,
        metavar="N",
        help=f"motion-planning calls at most ({TaskParams().max_nodes})",
    )
    p.add_argument("--explain", action="store_true", help="print the planning trace for a person to read")
    p.add_argument("--json", action="store_true", help="print one JSON object (schemas/cli/plan*.json)")
    p.set_defaults(func=cmd_plan)

    q = sub.add_parser(
        "plot",
        help="draw a planned trajectory as a PNG, PDF or SVG figure (needs matplotlib)",
        description="Plan (or take --intentions), simulate, and draw the simulated trajectory among the "
        "objects as a figure for a paper: PNG, PDF or SVG by the extension of --out.  Needs the plot "
        "extra (matplotlib).",
    )
    _common(q)
    q.add_argument(
        "--intentions", default=None, metavar="TEXT", help="draw these intentions instead of planning"
    )
    q.add_argument(
        "--out", required=True, metavar="FILE", help="the figure to write: PNG, PDF or SVG, by its extension"
    )
    q.add_argument("--poses", type=int, default=16, metavar="N", help="poses drawn at equal intervals (16)")
    q.add_argument("--task", action="store_true", help="draw the best task plan, segment after segment")
    q.add_argument(
        "--max-length",
        type=int,
        default=TaskParams().max_length,
        metavar="N",
        help=f"with --task: motion plans per task plan ({TaskParams().max_length})",
    )
    q.set_defaults(func=cmd_plot)


# --------------------------------------------------------------------------- plan


def _setup(args: argparse.Namespace) -> tuple[Any, Any, Any]:
    from pug_agent.cycle import Interpreter
    from pug_agent.knowledge import load, read_percepts
    from pug_agent.planning.rollout import InterpreterEvaluator

    if not 0.0 <= args.threshold <= 1.0:
        raise PugError(f"--threshold must be within [0, 1], got {args.threshold}")
    interp = Interpreter(load(args.kb), args.threshold)
    percepts = read_percepts(args.percepts)
    evaluator = InterpreterEvaluator(interp) if args.interpreter else None
    return interp, percepts, evaluator


def _motion_params(args: argparse.Namespace) -> MotionParams:
    d = MotionParams()
    try:
        return MotionParams(
            horizon=args.horizon,
            dt=args.dt,
            patience=args.patience,
            max_rounds=args.max_rounds,
            max_intentions=args.max_intentions,
            max_candidates=args.max_candidates,
            seconds=args.seconds
            if args.seconds is not None and not getattr(args, "task", False)
            else d.seconds,
            max_steps=args.max_steps if args.max_steps is not None else d.max_steps,
            sampling=sampling_of(args),
        )
    except ValueError as exc:
        raise PugError(f"bad planning parameter: {exc}") from exc


def intention_json(i: Any) -> Json:
    return {"skill": i.skill, "args": list(i.args)}


def trajectory_json(traj: Any) -> list[Json]:
    from pug_agent.report import beliefs_json, entity_json

    return [
        {
            "step": s.index,
            "percepts": [entity_json(e) for e in s.percepts],
            "beliefs": beliefs_json(s.result.state, s.result.utilities),
            "utility": s.utility,
            "total_utility": s.total,
        }
        for s in traj.steps
    ]


def _key_json(key: Any) -> Json:
    from pug_agent.planning.trace import key_json

    return key_json(key)


def cmd_plan(args: argparse.Namespace) -> int:
    interp, percepts, evaluator = _setup(args)
    motion = _motion_params(args)
    if args.task:
        data, trace, lines, code = _task_plan(args, interp, percepts, evaluator, motion)
    else:
        data, trace, lines, code = _motion_plan(interp, percepts, evaluator, motion)
    if args.explain:
        data["trace"] = trace.to_json()
    if args.json:
        dump_json(data)
        return code
    if args.explain:
        print(trace.render())
        print()
    for line in lines:
        print(line)
    return code


Planned = tuple[Json, Any, list[str], int]  # JSON output, trace, text lines, exit code


def _task_plan(
    args: argparse.Namespace, interp: Any, percepts: Any, evaluator: Any, motion: MotionParams
) -> Planned:
    from pug_agent.planning.task import plan_task
    from pug_agent.planning.trace import show_key, show_plan

    d = TaskParams()
    try:
        params = TaskParams(
            max_length=args.max_length,
            n_plans=args.plans,
            min_utility=args.min_utility,
            max_nodes=args.max_nodes,
            seconds=args.seconds if args.seconds is not None else d.seconds,
            max_steps=args.max_steps if args.max_steps is not None else d.max_steps,
            motion=motion,
        )
    except ValueError as exc:
        raise PugError(f"bad planning parameter: {exc}") from exc
    result = plan_task(interp, percepts, params=params, evaluator=evaluator)
    data: Json = {
        "plans": [
            {
                "motion_plans": [[intention_json(i) for i in s.intentions] for s in p.segments],
                "goals": [_key_json(s.goal) for s in p.segments],
                "segment_utilities": [s.utility for s in p.segments],
                "utility": p.utility,
                "steps": p.steps,
                "complete": p.complete,
            }
            for p in result.plans
        ],
        "found": result.found,
        "nodes": result.nodes,
        "simulated_steps": result.simulated_steps,
        "seconds": result.seconds,
        "halted": result.halted,
    }
    lines = []
    for n, p in enumerate(result.plans):
        cut = "" if p.complete else f"; partial: cut at the length limit {params.max_length}"
        lines.append(f"plan {n + 1}: utility {p.utility:+.2f} in {p.steps} steps{cut}")
        for s in p.segments:
            lines.append(f"  for {show_key(s.goal)}: {show_plan(s.intentions)}  ({s.utility:+.2f})")
    if not result.plans:
        lines.append("no task plan found")
    lines.append(
        f"({result.nodes} motion plans, {result.simulated_steps} simulated steps, "
        f"{result.seconds:.3f} s; {result.halted})"
    )
    why = _task_refusal(result, params)
    data["acceptable"] = not why
    if why:
        lines.append(f"not acceptable: {why}")
    return data, result.trace, lines, 1 if why else 0


def _task_refusal(result: Any, params: TaskParams) -> str:
    """Why the best task plan is not acceptable ("" when it is)."""
    if not result.plans:
        return "no task plan found"
    best = result.plans[0]
    if best.reached == 0:
        return "the best plan reaches no goal"
    if best.utility < 0:
        return f"the best plan's utility {best.utility:+.2f} is negative"
    if result.found == 0:
        if not best.complete:
            return f"no complete plan within the length limit {params.max_length} (--max-length)"
        return f"no complete plan has a utility of at least {params.min_utility:g} (--min-utility)"
    return ""


def _motion_plan(interp: Any, percepts: Any, evaluator: Any, motion: MotionParams) -> Planned:
    from pug_agent.planning.motion import plan_motion
    from pug_agent.simulation import simulate

    mp = plan_motion(interp, percepts, params=motion, evaluator=evaluator)
    traj = simulate(interp, percepts, mp.intentions, motion.horizon, until=set(mp.goals), dt=motion.dt)
    reached = not (set(mp.goals) & mp.rollout.pending)
    data: Json = {
        "intentions": [intention_json(i) for i in mp.intentions],
        "utility": mp.utility,
        "steps": mp.rollout.steps,
        "goals": [_key_json(g) for g in mp.goals],
        "reached": reached,
        "trajectory": trajectory_json(traj),
        "candidates_considered": mp.candidates_considered,
        "simulated_steps": mp.simulated_steps,
        "seconds": mp.seconds,
        "halted": mp.halted,
    }
    lines = ["intentions:", *(f"  {i}" for i in mp.intentions)]
    if not mp.intentions:
        lines.append("  (none)")
    lines.append(
        f"utility {mp.utility:+.2f} over {mp.rollout.steps} simulated steps; goals "
        f"{'reached' if reached else 'not reached'}"
    )
    lines.append(
        f"({mp.candidates_considered} candidates, {mp.simulated_steps} simulated steps, "
        f"{mp.seconds:.3f} s; {mp.halted})"
    )
    why = ""
    if not reached:
        why = "the plan does not reach its goals" + (
            f" and its utility {mp.utility:+.2f} is negative" if mp.utility < 0 else ""
        )
    elif mp.utility < 0:
        why = f"the goals are reached, but the utility {mp.utility:+.2f} is negative"
    data["acceptable"] = not why
    if why:
        lines.append(f"not acceptable: {why}")
    return data, mp.trace, lines, 1 if why else 0


# --------------------------------------------------------------------------- plot


def cmd_plot(args: argparse.Namespace) -> int:
    from pug_agent.planning import plot
    from pug_agent.planning.motion import plan_motion
    from pug_agent.planning.task import plan_task
    from pug_agent.simulation import simulate
    from pug_agent.skills import parse_intentions

    try:
        plot.pyplot()
    except ImportError:
        print(
            "pug plot needs matplotlib: pip install 'pug-agent[plot]' (bash scripts/setup.sh includes it)",
            file=sys.stderr,
        )
        return 2
    plot.check_format(args.out)
    interp, percepts, evaluator = _setup(args)
    motion = _motion_params(args)
    segments: list[tuple[Any, Any]] = []  # (intentions, goals to wait for)
    if args.intentions is not None:
        segments.append((parse_intentions(args.intentions, "--intentions"), None))
    elif args.task:
        params = TaskParams(max_length=args.max_length, n_plans=1, motion=motion)
        result = plan_task(interp, percepts, params=params, evaluator=evaluator)
        if not result.plans:
            print("no task plan found", file=sys.stderr)
            return 1
        segments.extend((list(seg.intentions), {seg.goal}) for seg in result.plans[0].segments)
    else:
        mp = plan_motion(interp, percepts, params=motion, evaluator=evaluator)
        segments.append((list(mp.intentions), set(mp.goals)))
    trajs = []
    here: Sequence[Any] = list(percepts)
    ledger = None
    for intentions, until in segments:
        traj = simulate(interp, here, intentions, motion.horizon, ledger, until=until, dt=motion.dt)
        trajs.append(traj)
        here, ledger = traj.final_percepts, traj.final_ledger
    if not any(t.steps for t in trajs):
        print("nothing to draw: the simulation has no step", file=sys.stderr)
        return 1
    titles = [" ".join(str(i) for i in ints) or "(no intentions)" for ints, _ in segments]
    steps, poses = plot.draw(trajs, titles, args.out, args.poses)
    total = sum(t.total_utility for t in trajs)
    print(f"wrote {args.out}: {steps} steps, {poses} poses, utility {total:+.2f}")
    return 0
