"""The ``pug`` command line.  ``main(argv)`` returns the exit code, so tests call it in-process.

Exit codes: 0 success, 1 the job ran but did not succeed (e.g. goal not reached),
2 bad input (knowledge, percepts, arguments).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from typing import Any, TextIO

from pug_agent.errors import PugError

Register = Callable[[argparse._SubParsersAction], None]  # type: ignore[type-arg]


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


def register_knowledge(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("check", help="check knowledge files and report every error")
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

    p = sub.add_parser("infer", help="infer beliefs, utilities and goals from percepts")
    _cycle_args(p, intentions=False)
    p.set_defaults(func=cmd_infer)

    p = sub.add_parser("step", help="run one state-processing cycle with intentions")
    _cycle_args(p, intentions=True)
    p.set_defaults(func=cmd_step)

    p = sub.add_parser("simulate", help="repeat the cycle on its own predictions")
    _cycle_args(p, intentions=True)
    p.add_argument("--steps", type=int, required=True, metavar="N", help="number of cycles")
    p.set_defaults(func=cmd_simulate)


ENTRY_POINTS = "pug.commands"
"""The entry-point group through which other packages add subcommands (``pug_sim``: ``sim``, ``run``)."""


def commands() -> list[Register]:
    """The subcommand groups: pug_agent's own, then those of the ``pug.commands`` entry points."""
    # imported here rather than at the top: these modules import this one (dump_json, the printers)
    from pug_agent import logger
    from pug_agent.planning import cli as planning
    from pug_agent.runtime import agent_node, watch
    from pug_agent.transport import security
    from pug_agent.view import cli as view

    own: list[Register] = [
        register_knowledge,
        agent_node.register,
        watch.register,
        logger.register,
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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pug", description="PUG: a cognitive architecture for embodied agents."
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for register in commands():
        register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args))
    except PugError as exc:
        print(exc.render(), file=sys.stderr)
        return 2
    except BrokenPipeError:
        return _closed_pipe()


EXIT_PIPE = 128 + 13  # what a shell reports for a writer stopped by SIGPIPE (`pug ... | head`)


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
    if not found:
        raise PugError(f"no concept, motive, skill or process named '{name}'")
    backend = scalar_backend(kb)
    for rule, code in found:
        print(f"\n;; {rule.kind.value} {rule.name}, {rule.where()}", file=out)
        for line in element(rule.source).splitlines():  # type: ignore[arg-type]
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


def cmd_step(args: argparse.Namespace) -> int:
    from pug_agent.report import cycle_json

    interp, percepts = _interpreter(args)
    result = interp.cycle(percepts, _intentions(args))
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
    results = interp.simulate(percepts, _intentions(args), args.steps)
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
    for i in data["intentions"]:
        state = "applicable" if i["applicable"] else "not applicable"
        print(f"  ({' '.join([i['skill'], *i['args']])})  [{i['activation']:.3f}]  {state}", file=out)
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
