"""The ``pug`` command line.  ``main(argv)`` returns the exit code, so tests call it in-process.

Exit codes: 0 success, 1 the job ran but did not succeed (e.g. goal not reached),
2 bad input (knowledge, percepts, arguments).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, TextIO

from pug_agent.errors import InternalError, PugError

if TYPE_CHECKING:
    from pug_agent.settings import Sources

Register = Callable[[argparse._SubParsersAction], None]


def _kb_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("kb", nargs="+", metavar="KB", help="knowledge files or folders of .lisp files")


def _cycle_args(p: argparse.ArgumentParser, intentions: bool) -> None:
    _kb_args(p)
    p.add_argument("--percepts", required=True, metavar="FILE", help="a percepts file")
    p.add_argument(
        "--threshold", type=float, default=0.5, metavar="X", help="veracity at which a belief is held (0.5)"
    )
    if intentions:
        p.add_argument(
            "--intentions",
            default="",
            metavar="TEXT",
            help='intentions to execute, e.g. "(move-to R1 O3) (turn-to R1 O3)"',
        )
    p.add_argument("--json", action="store_true", help="print one JSON object (schemas/cli/)")


def register_knowledge(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "check",
        help="check knowledge files and report every error",
        description="Load the knowledge and report every error as FILE:LINE:COL: error: MESSAGE, with the "
        "line and a caret.  Exit 0 when it loads, 2 when it does not.",
    )
    _kb_args(p)
    p.add_argument(
        "--show-code",
        nargs="?",
        const="",
        default=None,
        metavar="RULE",
        help="print the Python generated for a rule (a concept's, motive's, skill's or process's name), "
        "or for every rule",
    )
    p.set_defaults(func=cmd_check)

    p = sub.add_parser(
        "infer",
        help="infer beliefs, utilities and goals from percepts",
        description="One round of conceptual inference on a percepts file: the beliefs held (veracity at "
        "least --threshold), their utilities, and the goals (instances worth reaching that are not held).",
    )
    _cycle_args(p, intentions=False)
    p.set_defaults(func=cmd_infer)

    p = sub.add_parser(
        "step",
        help="run one state-processing cycle with intentions",
        description="One cycle of state processing: infer beliefs from the percepts, execute the given "
        "intentions (their controls, summed), and predict the next percepts with the processes.",
    )
    _cycle_args(p, intentions=True)
    _seed_arg(p, "sample the knowledge's random draws of this cycle with this seed (default: each nominal)")
    p.set_defaults(func=cmd_step)

    p = sub.add_parser(
        "simulate",
        help="repeat the cycle on its own predictions",
        description="Mental simulation: run --steps cycles with the given intentions, each on the percepts "
        "the processes predicted in the one before, and print each step's utility and the final percepts.",
    )
    _cycle_args(p, intentions=True)
    p.add_argument("--steps", type=int, required=True, metavar="N", help="number of cycles")
    _seed_arg(p, "sample the knowledge's random draws with this seed (default: each draw nominal, its mean)")
    p.set_defaults(func=cmd_simulate)


ENTRY_POINTS = "pug.commands"
"""The entry-point group through which other packages add subcommands (``pug_sim``: ``sim``, ``run``)."""


def commands() -> list[Register]:
    """The subcommand groups: pug_agent's own, then those of the ``pug.commands`` entry points."""
    # imported here rather than at the top: these modules import this one (dump_json, the printers)
    from pug_agent import logger, router
    from pug_agent.planning import cli as planning
    from pug_agent.runtime import agent_node, planner_node, watch
    from pug_agent.transport import security
    from pug_agent.view import cli as view

    own: list[Register] = [
        register_knowledge,
        agent_node.register,
        planner_node.register,
        watch.register,
        logger.register,
        router.register,
        planning.register,
        security.register,
        view.register,
    ]
    return own + plugins()


def plugins() -> list[Register]:
    """The ``register`` functions of the ``pug.commands`` entry points, by name.  One that cannot be
    loaded is left out with a warning on stderr, so a broken add-on never takes ``pug`` down with it."""
    from importlib.metadata import entry_points

    out: list[Register] = []
    for ep in sorted(entry_points(group=ENTRY_POINTS), key=lambda e: e.name):
        try:
            out.append(ep.load())
        except Exception as exc:  # said, and the other commands still work
            print(
                f"pug: commands {ep.name!r} ({ep.value}) not loaded: {type(exc).__name__}: {exc}",
                file=sys.stderr,
            )
    return out


def version() -> str:
    """What ``pug --version`` prints: the distribution's version, and Zenoh's and Python's."""
    import platform
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as installed

    from pug_agent import DISTRIBUTION, __version__

    try:
        zenoh = installed("eclipse-zenoh")
    except PackageNotFoundError:  # not installed: every command that needs it says so
        zenoh = "not installed"
    return f"pug {__version__} ({DISTRIBUTION}; eclipse-zenoh {zenoh}; Python {platform.python_version()})"


def build_parser() -> argparse.ArgumentParser:
    from pug_agent.settings import Parser, add_common_args, prepare

    parser = Parser(
        prog="pug",
        description="PUG: a cognitive architecture for embodied agents.  Every command has --help; "
        "settings come from flags, then PUG_* variables, then pug.toml (docs/configuration.md).",
    )
    parser.add_argument("--version", action="version", version=version())
    add_common_args(parser, top=True)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for register in commands():
        register(sub)
    prepare(parser)
    return parser


def parse_args(argv: Sequence[str] | None = None, sources: Sources | None = None) -> argparse.Namespace:
    """``argv`` parsed, every option that no flag gave taken from the environment, the settings file or
    its default (:mod:`pug_agent.settings`); :class:`SettingsError` for a bad setting."""
    from pug_agent.settings import resolve

    parser = build_parser()
    args = parser.parse_args(argv)
    resolve(args, parser, sources)
    return args


def main(argv: Sequence[str] | None = None) -> int:
    import logging

    from pug_agent.settings import resolve

    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    pug_log = logging.getLogger("pug")
    previous = pug_log.level  # restored, for programs (and tests) that call main() more than once
    try:
        resolve(args, parser)
        configure_logging(args)
        return int(args.func(args))
    except InternalError as exc:  # a bug: not the user's input
        print(f"pug {args.command}: internal error (a bug of pug): {exc.message}", file=sys.stderr)
        return 1
    except PugError as exc:
        print(exc.render(), file=sys.stderr)
        return 2
    except BrokenPipeError:
        return _closed_pipe()
    except KeyboardInterrupt:  # a command that does not handle SIGINT itself: no traceback
        print(f"pug {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPT
    finally:
        pug_log.setLevel(previous)


def configure_logging(args: argparse.Namespace) -> None:
    """The ``pug`` loggers at ``args.log_level`` (resolved), to stderr: with the time for the daemons
    (whose default level is INFO), as ``pug.NAME: LEVEL: message`` for the other commands."""
    import logging

    from pug_agent.settings import DEFAULT_LEVEL

    logging.getLogger("pug").setLevel(getattr(logging, args.log_level))
    if not logging.getLogger().handlers:  # a program that embeds pug keeps its own handlers
        daemon = getattr(args, "default_log_level", DEFAULT_LEVEL) != DEFAULT_LEVEL
        logging.basicConfig(format=DAEMON_FORMAT if daemon else TOOL_FORMAT, stream=sys.stderr)


DAEMON_FORMAT = "%(asctime)s %(name)s %(levelname)s %(message)s"
TOOL_FORMAT = "%(name)s: %(levelname)s: %(message)s"


EXIT_PIPE = 128 + 13  # what a shell reports for a writer stopped by SIGPIPE (`pug ... | head`)
EXIT_INTERRUPT = 128 + 2  # ... and for a command stopped by SIGINT (Ctrl-C)


def _closed_pipe() -> int:
    """The reader of our output went away: stop quietly, as Unix tools do, with no traceback."""
    import os

    # Python flushes stdout again at exit and would print "Exception ignored ... BrokenPipeError"
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):  # stdout is not a file (an embedding program's stream)
        pass
    return EXIT_PIPE


# --------------------------------------------------------------------------- commands


def _load(args: argparse.Namespace) -> Any:
    from pug_agent.knowledge import load

    return load(args.kb)


def cmd_check(args: argparse.Namespace) -> int:
    kb = _load(args)
    print(
        f"ok: {len(kb.files)} file(s), {len(kb.concepts)} concepts, {len(kb.motives)} motives, "
        f"{len(kb.skills)} skills, {len(kb.processes)} processes"
    )
    if args.show_code is not None:
        return show_code(kb, args.show_code or None, sys.stdout)
    return 0


def show_code(kb: Any, name: str | None, out: TextIO) -> int:
    """The generated code of the rules named ``name`` (all when None), each after its text."""
    from pug_agent.cycle import scalar_backend
    from pug_agent.language.printer import element

    found = scalar_backend(kb).rule_code(name)
    composites = [c for c in kb.program().composites.values() if name is None or c.name == name]
    if not found and not composites:
        raise PugError(f"no concept, motive, skill or process named '{name}'")
    for comp in composites:  # no code of its own: the cycle runs its parts under way (pug_agent.hierarchy)
        print(f"\n;; composite skill {comp.name}, {comp.where()}", file=out)
        for line in element(kb.skill(comp.name)).splitlines():
            print(f";;   {line}", file=out)
        print(f";; no code of its own: a cycle runs its parts under way ({comp.order})", file=out)
    backend = scalar_backend(kb)
    for rule, code in found:
        print(f"\n;; {rule.kind.value} {rule.name}, {rule.where()}", file=out)
        for line in element(rule.source).splitlines():  # type: ignore[arg-type]  # a rule's source is the checked element it was lowered from
            print(f";;   {line}", file=out)
        print(code, file=out)
        for const, value in backend.constants_in(code):
            print(f";;   {const} = {value!r}", file=out)
    return 0


def _interpreter(args: argparse.Namespace) -> tuple[Any, Any]:
    from pug_agent.cycle import Interpreter
    from pug_agent.knowledge import read_percepts

    kb = _load(args)
    if not 0.0 <= args.threshold <= 1.0:
        raise PugError(f"--threshold must be within [0, 1], got {args.threshold}")
    return Interpreter(kb, args.threshold), read_percepts(args.percepts)


def _intentions(args: argparse.Namespace) -> Any:
    from pug_agent.skills import parse_intentions

    return parse_intentions(args.intentions, "--intentions")


def cmd_infer(args: argparse.Namespace) -> int:
    from pug_agent.motives import Ledger, goals
    from pug_agent.report import infer_json

    interp, percepts = _interpreter(args)
    state = interp.infer(percepts)
    utilities, _ = interp.utilities.run(state, Ledger())
    data = infer_json(state, utilities, goals(state, utilities))
    if args.json:
        dump_json(data)
    else:
        print_instances(sys.stdout, "beliefs", data["beliefs"])
        print_instances(sys.stdout, "goals", data["goals"])
        print_diagnostics(sys.stdout, data)
    return 0


def _seed_arg(p: argparse.ArgumentParser, text: str) -> None:
    p.add_argument("--seed", type=int, default=None, metavar="N", help=text)


def _seed(args: argparse.Namespace) -> int | None:
    if args.seed is not None and not 0 <= args.seed < 2**64:
        raise PugError(f"--seed must be an integer from 0 to 2**64-1, got {args.seed}")
    seed: int | None = args.seed
    return seed


def cmd_step(args: argparse.Namespace) -> int:
    from pug_agent.draws import Draws
    from pug_agent.report import cycle_json

    interp, percepts = _interpreter(args)
    seed = _seed(args)
    result = interp.cycle(percepts, _intentions(args), draws=None if seed is None else Draws(seed))
    data = cycle_json(result)
    if args.json:
        dump_json(data)
    else:
        print_cycle(sys.stdout, data)
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    from pug_agent.report import cycle_json, entity_json

    if args.steps < 0:
        raise PugError(f"--steps must be at least 0, got {args.steps}")
    interp, percepts = _interpreter(args)
    results = interp.simulate(percepts, _intentions(args), args.steps, seed=_seed(args))
    steps = [cycle_json(r) for r in results]
    final = results[-1].next_percepts if results else percepts
    running = 0.0
    for s in steps:
        running += s["utility"]
        s["total_utility"] = running
    final_json = [entity_json(e) for e in final]
    data = {"steps": steps, "final_percepts": final_json, "total_utility": running}
    if args.json:
        dump_json(data)
    else:
        for n, s in enumerate(steps):
            print(f"== step {n}  utility {s['utility']:+.3f}  total {s['total_utility']:+.3f}")
            print_cycle(sys.stdout, s, brief=True)
        print("== final percepts")
        print_percepts(sys.stdout, final_json)
    return 0


# --------------------------------------------------------------------------- printing


def dump_json(data: object) -> None:
    """Print one JSON object: what every command's ``--json`` writes (NaN is refused, never printed)."""
    json.dump(data, sys.stdout, indent=2, allow_nan=False)
    sys.stdout.write("\n")


def _fmt_id(ident: str | list[str]) -> str:
    return ident if isinstance(ident, str) else "(" + " ".join(ident) + ")"


def _fmt_attrs(attrs: dict[str, Any]) -> str:
    return " ".join(f"^{k} {v:.4g}" if isinstance(v, float) else f"^{k} {v}" for k, v in attrs.items())


def print_instances(out: TextIO, title: str, rows: list[dict[str, Any]]) -> None:
    print(f"{title} ({len(rows)}):", file=out)
    if not rows:
        print("  (none)", file=out)
    for r in rows:
        head = f"({r['predicate']} ^id {_fmt_id(r['id'])}"
        attrs = _fmt_attrs(r["attributes"])
        text = f"{head} {attrs})" if attrs else f"{head})"
        print(f"  {text:<50} veracity {r['veracity']:.3f}  utility {r['utility']:+.3f}", file=out)


def print_percepts(out: TextIO, rows: list[dict[str, Any]]) -> None:
    for r in rows:
        print(f"  ({r['type']} ^id {_fmt_id(r['id'])} {_fmt_attrs(r['attributes'])})", file=out)


def print_diagnostics(out: TextIO, data: dict[str, Any]) -> None:
    for d in data.get("diagnostics", []):
        print(f"{d['where']}: warning: {d['message']}", file=out)


def print_cycle(out: TextIO, data: dict[str, Any], brief: bool = False) -> None:
    if not brief:
        print_instances(out, "beliefs", data["beliefs"])
        print_instances(out, "goals", data["goals"])
    print("intentions:", file=out)

    def intention(i: dict[str, Any], indent: str, position: str) -> None:
        state = "applicable" if i["applicable"] else "not applicable"
        terms = f"  integral {i['integral']:.3f}  rate {i['rate']:+.3f}" if "integral" in i else ""
        if "done" in i:
            terms = "  parts done: " + (" ".join(map(str, i["done"])) or "none")
        call = f"({' '.join([i['skill'], *i['args']])})"
        print(f"{indent}{position}{call}  [{i['activation']:.3f}]  {state}{terms}", file=out)
        for p in i.get("parts", []):
            intention(p, indent + "  ", f"{p['position']} ")

    for i in data["intentions"]:
        intention(i, "  ", "")
    print("controls:", file=out)
    for ent, attrs in data["controls"].items():
        print(f"  {ent}: {_fmt_attrs(attrs)}", file=out)
    print("changes:", file=out)
    for ent, attrs in data["changes"].items():
        print(f"  {ent}: {_fmt_attrs(attrs)}", file=out)
    if not brief:
        print("next percepts:", file=out)
        print_percepts(out, data["next_percepts"])
    print_diagnostics(out, data)


if __name__ == "__main__":
    sys.exit(main())
