"""``pug sim``: the simulator daemon.  ``register(sub)`` adds it to ``pug``; ``main(argv)`` runs it alone.

    pug sim [--world FILE] [--robot ID] [--rate HZ] [--agent-rate HZ] [--control-timeout S]
            [--noise SD SA] [--seed N] [--max-time S] [--lockstep [--lockstep-timeout S]] [zenoh flags]

``--robot`` renames the world's robot (its entity id and its topics ``pug/<ID>/...``), so one world file
serves several robots on one network.  SIGINT, SIGTERM, SIGHUP or any other stop signal stops it
cleanly (exit 0); a simulator whose step cannot go on withdraws its liveliness token and exits 3.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from pug_agent.runtime.defaults import CANDIDATES
from pug_agent.runtime.supervise import EXIT_GRACE, Signals
from pug_agent.transport.order import add_window_args, window_from_args
from pug_agent.transport.session import add_zenoh_args, config_from_args, open_session
from pug_agent.transport.topics import check_chunk

_FIGURE1 = Path("robot2d") / "scenes" / "figure1.world.lisp"
# the packaged copy (pug_agent/data/knowledge; pug_agent/runtime/defaults.py) when installed, else the repo's
DEFAULT_WORLD = next(
    (c / _FIGURE1 for c in CANDIDATES if (c / _FIGURE1).is_file()),
    Path(__file__).resolve().parents[1] / "knowledge" / _FIGURE1,
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sim",
        help="run the 2-D simulator as a daemon over Zenoh",
        description="Simulate a world file's robot and objects: publish the robot's percepts and the "
        "ground truth on pug/<robot>/..., take its controls, and say arrivals and collisions as events, "
        "until a stop signal (exit 0).  Exit 3 when its step cannot go on.",
    )
    add_args(p)
    p.set_defaults(func=cmd_sim, default_log_level="INFO")


def add_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--world", metavar="FILE", default=str(DEFAULT_WORLD), help="a world file (default: Figure 1)"
    )
    p.add_argument(
        "--robot", metavar="ID", help="the robot's id and topic prefix (default: the world's robot)"
    )
    p.add_argument(
        "--rate", type=float, default=50.0, metavar="HZ", help="simulation and publication rate (50)"
    )
    p.add_argument(
        "--agent-rate",
        type=float,
        default=20.0,
        metavar="HZ",
        help="the agent's state-processing rate: move-rate and turn-rate are per cycle of it (20)",
    )
    p.add_argument(
        "--control-timeout",
        type=float,
        default=0.5,
        metavar="S",
        help="zero the controls after S seconds without a valid control (0.5)",
    )
    p.add_argument(
        "--noise",
        type=float,
        nargs=2,
        default=(0.0, 0.0),
        metavar=("SD", "SA"),
        help="Gaussian sensor noise: sigma of distance (m) and of angle (degrees) (0 0: none)",
    )
    p.add_argument("--seed", type=int, help="seed of the sensor noise")
    p.add_argument("--max-time", type=float, metavar="S", help="stop after S simulated seconds")
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="share simulated time with the agent (pug agent --lockstep): wait for it, and advance a tick "
        "only when its control for the last percepts has come, as fast as that goes",
    )
    p.add_argument(
        "--lockstep-timeout",
        type=float,
        default=10.0,
        metavar="S",
        help="with --lockstep: step with zero controls when no control came for S seconds (10)",
    )
    add_window_args(p)
    add_zenoh_args(p)


def cmd_sim(args: argparse.Namespace) -> int:
    from pug_agent.errors import PugError
    from pug_sim.node import SimNode, SimOptions
    from pug_sim.world import load_world

    state = load_world(args.world)
    try:
        if args.robot:
            state = replace(state, robot=replace(state.robot, id=check_chunk(args.robot, "--robot")))
        check_chunk(state.robot.id, "the robot's id")
        options = SimOptions(
            rate=args.rate,
            agent_rate=args.agent_rate,
            control_timeout=args.control_timeout,
            noise=(args.noise[0], args.noise[1]),
            seed=args.seed,
            max_time=args.max_time,
            window=window_from_args(args),
            lockstep=args.lockstep,
            lockstep_timeout=args.lockstep_timeout,
        )
        if min(options.noise) < 0:
            raise ValueError(f"--noise sigmas must be >= 0, got {args.noise}")
        conf = config_from_args(args)
    except ValueError as exc:
        raise PugError(str(exc)) from None
    signals = Signals(reload=False)  # SIGHUP stops the simulator too
    signals.install()
    try:
        with open_session(conf) as session:
            node = SimNode(session, state, options, exit_after=EXIT_GRACE)
            code = node.run(signals.stop)
        node.supervisor.exited()  # out of its loop and its session by itself: no hard exit needed
        return code
    finally:
        signals.restore()


def main(argv: Sequence[str] | None = None) -> int:
    """``pug sim ARGV``."""
    from pug_agent import cli

    return cli.main(["sim", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
