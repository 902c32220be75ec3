"""Where a command's settings come from: its flags, then ``PUG_*`` variables, then ``pug.toml``, then the
command's own defaults (docs/configuration.md is the user's guide).

* **Flags**, as ``--help`` shows them.
* **Environment variables** for the Zenoh flags, the log level and the robot: :data:`ENVIRONMENT`, the one
  table of them.  A list takes its items separated by spaces, quoted as in a shell
  (``PUG_CONNECT="tcp/a:7447 tcp/b:7447"``); a switch takes ``1``, ``true``, ``yes``, ``on`` or ``0``,
  ``false``, ``no``, ``off``; an empty variable counts as unset.
* **A settings file** in TOML: ``--settings FILE`` or ``$PUG_SETTINGS``, else ``pug.toml`` in the current
  folder, else ``$XDG_CONFIG_HOME/pug/pug.toml`` (``~/.config/pug/pug.toml``); ``PUG_SETTINGS=`` (set and
  empty) reads none.  A key is an option's long name without its dashes (``state-rate = 20``,
  ``connect = ["tcp/127.0.0.1:7447"]``, ``no-multicast-scouting = true``); keys at the top apply to every
  command that has the option, keys in a command's table (``[agent]``, ``[log.record]``) to that command
  and win over the top.  A key no command has, a table that is no command, or a value of the wrong type
  is an error that names the file, the table and the key (exit 2).
* **Defaults**, as ``--help`` shows them.

Mechanism: :func:`prepare` (once the parser is built) sets every option's default to None and keeps the
command's own default aside; after parsing, :func:`resolve` fills each option still None from the
environment, the file or the kept default, each value converted and checked as the flag's text would be.
A list from a flag replaces the one of the environment or the file; it is never appended to it.
"""

from __future__ import annotations

import argparse
import os
import shlex
import tomllib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pug_agent.errors import PugError

LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR")
DEFAULT_LEVEL = "WARNING"  # a command's log level unless it says otherwise (the daemons say INFO)
SETTINGS_VARIABLE = "PUG_SETTINGS"
FILE_NAME = "pug.toml"
# options every command has, handled here rather than as a command's own (see add_common_args)
COMMON = ("verbose", "quiet", "log_level", "settings")


@dataclass(frozen=True)
class Variable:
    """An environment variable that stands for a flag."""

    name: str
    option: str  # the flag's long name, without its dashes
    what: str


ENVIRONMENT: tuple[Variable, ...] = (
    Variable("PUG_MODE", "mode", "the Zenoh session's mode: peer or client"),
    Variable("PUG_CONNECT", "connect", "endpoints to connect to, separated by spaces"),
    Variable("PUG_LISTEN", "listen", "endpoints to listen on, separated by spaces"),
    Variable("PUG_CONFIG", "config", "a Zenoh configuration file (JSON5)"),
    Variable("PUG_NO_MULTICAST_SCOUTING", "no-multicast-scouting", "1: no multicast scouting"),
    Variable("PUG_CFG", "cfg", "Zenoh configuration paths, KEY:VALUE, separated by spaces"),
    Variable("PUG_INSECURE", "insecure", "1: leave protected mode (a private network only)"),
    Variable("PUG_ROBOT", "robot", "the robot's id"),
    Variable("PUG_LOG_LEVEL", "log-level", "DEBUG, INFO, WARNING or ERROR"),
)
BY_OPTION = {v.option: v for v in ENVIRONMENT}

TRUE = frozenset({"1", "true", "yes", "on"})
FALSE = frozenset({"0", "false", "no", "off"})


class SettingsError(PugError):
    """A setting from the environment or the settings file that is not a valid value of its option."""


class Parser(argparse.ArgumentParser):
    """An argument parser that remembers, per command, the defaults :func:`prepare` set aside."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.path: tuple[str, ...] = ()
        self.kept: dict[str, tuple[argparse.Action, Any]] = {}


def long_name(action: argparse.Action) -> str:
    """``state-rate`` for ``--state-rate``: the name of an option in the file and the environment."""
    longs = [s for s in action.option_strings if s.startswith("--")]
    return (longs[0] if longs else action.option_strings[0]).lstrip("-")


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def nodes(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()) -> Iterator[Parser]:
    """Every command of the tree (``pug``, ``pug log``, ``pug log record``, ...), parents first."""
    if isinstance(parser, Parser):
        parser.path = path
        yield parser
    for name, sub in _subcommands(parser).items():
        yield from nodes(sub, (*path, name))


def own_options(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    """The options a command has that settings may give: not help, not the common ones, no positional."""
    skip = (argparse._HelpAction, argparse._VersionAction, argparse._SubParsersAction)
    return [
        a
        for a in parser._actions
        if a.option_strings and not isinstance(a, skip) and a.dest not in COMMON and a.dest != "help"
    ]


def add_common_args(parser: argparse.ArgumentParser, top: bool) -> None:
    """``-v``, ``-q``, ``--log-level`` and ``--settings``: on ``pug`` itself with their defaults, on every
    command with none (so that given before the command they hold, given after it they win)."""
    none: dict[str, Any] = {} if top else {"default": argparse.SUPPRESS}
    g = parser.add_argument_group("every command")
    g.add_argument(
        "-v", "--verbose", action="count", **({"default": 0} if top else none),
        help="say more on stderr: one level down from the log level (-vv: two)",
    )  # fmt: skip
    g.add_argument(
        "-q", "--quiet", action="count", **({"default": 0} if top else none),
        help="say less: one level up from the log level (and pug run shows no progress)",
    )  # fmt: skip
    g.add_argument(
        "--log-level", metavar="LEVEL", type=str.upper, choices=LEVELS, **none,
        help=f"what is logged on stderr: {', '.join(LEVELS)} (env PUG_LOG_LEVEL; default WARNING, the "
        "daemons INFO)",
    )  # fmt: skip
    g.add_argument(
        "--settings", metavar="FILE", **none,
        help=f"a settings file in TOML (env {SETTINGS_VARIABLE}; default ./{FILE_NAME}, else "
        f"~/.config/pug/{FILE_NAME}); docs/configuration.md",
    )  # fmt: skip


def prepare(root: argparse.ArgumentParser) -> None:
    """Give every command the common options, and set its own options' defaults aside (see module doc)."""
    for node in nodes(root):
        if node is not root:
            add_common_args(node, top=False)
        node.set_defaults(settings_command=node.path)
        for action in own_options(node):
            node.kept[action.dest] = (action, action.default)
            action.default = None


# --------------------------------------------------------------------------- the file


@dataclass(frozen=True)
class SettingsFile:
    """A settings file read and checked: per command path, the values of its options by dest."""

    path: Path | None
    tables: Mapping[tuple[str, ...], Mapping[str, Any]] = field(default_factory=dict)

    def values(self, command: tuple[str, ...]) -> dict[str, tuple[str, Any]]:
        """dest -> (where it was set, value) for ``command``: the top, then each table down its path."""
        out: dict[str, tuple[str, Any]] = {}
        for n in range(len(command) + 1):
            out.update(self.tables.get(command[:n], {}))
        return out


def find_file(explicit: str | None, env: Mapping[str, str], cwd: Path, home: Path) -> Path | None:
    """The settings file: ``--settings``, else ``$PUG_SETTINGS`` (empty: none), else ``./pug.toml``,
    else the user's ``pug/pug.toml``; None when there is none."""
    if explicit:
        return Path(explicit)
    if SETTINGS_VARIABLE in env:
        value = env[SETTINGS_VARIABLE]
        return Path(value) if value else None
    config_home = Path(env["XDG_CONFIG_HOME"]) if env.get("XDG_CONFIG_HOME") else home / ".config"
    for candidate in (cwd / FILE_NAME, config_home / "pug" / FILE_NAME):
        if candidate.is_file():
            return candidate
    return None


def read_file(path: Path | None, root: argparse.ArgumentParser) -> SettingsFile:
    """Read and check a settings file against the commands of ``root`` (prepared); SettingsError if bad."""
    if path is None:
        return SettingsFile(None)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise SettingsError(f"settings file {path}: {exc.strerror or exc}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SettingsError(f"{path}: not TOML: {exc}") from None
    commands = {node.path: node for node in nodes(root)}
    tables: dict[tuple[str, ...], dict[str, Any]] = {}
    pending: list[tuple[tuple[str, ...], dict[str, Any]]] = [((), data)]
    while pending:
        command, table = pending.pop()
        where = f"{path} [{'.'.join(command)}]" if command else str(path)
        below = [p for p in commands if p[: len(command)] == command]  # the commands it may set
        options: dict[str, list[argparse.Action]] = {}
        for p in below:
            for a in own_options(commands[p]):
                options.setdefault(long_name(a), []).append(a)
        out: dict[str, tuple[str, Any]] = {}
        for key, value in table.items():
            if isinstance(value, dict):
                if (*command, key) not in commands:
                    raise SettingsError(f"{where}: [{'.'.join((*command, key))}] is not a pug command")
                pending.append(((*command, key), value))
                continue
            name = key.replace("_", "-")
            if name == "log-level":
                out["log_level"] = (f"{where} {key}", _level(value, f"{where} {key}"))
                continue
            actions = options.get(name)
            if not actions:
                what = f"pug {' '.join(command)}" if command else "any pug command"
                raise SettingsError(f"{where}: {key!r} is not an option of {what}")
            for action in actions:  # checked here for every command it applies to, whichever one runs
                from_toml(action, value, f"{where} {key}")
            out[actions[0].dest] = (f"{where} {key}", value)  # converted again for the command, in resolve
        tables[command] = out
    return SettingsFile(path, tables)


def _level(value: object, where: str) -> str:
    if not isinstance(value, str) or value.upper() not in LEVELS:
        raise SettingsError(f"{where}: expected one of {', '.join(LEVELS)}, got {value!r}")
    return value.upper()


# --------------------------------------------------------------------------- values


def _one(action: argparse.Action, value: object, where: str) -> Any:
    """One value for ``action``, from text or a TOML scalar, converted as argparse would convert it."""
    kind = action.type
    if isinstance(value, str):
        try:
            out = kind(value) if callable(kind) else value
        except (TypeError, ValueError, argparse.ArgumentTypeError) as exc:
            raise SettingsError(f"{where}: invalid value {value!r} ({exc})") from None
    elif isinstance(value, bool) or not isinstance(value, (int, float)) or kind not in (int, float):
        expected = {int: "an integer", float: "a number"}.get(kind, "a string")  # type: ignore[call-overload]  # kind may be any callable
        raise SettingsError(f"{where}: expected {expected}, got {value!r}")
    elif kind is int and isinstance(value, float):
        raise SettingsError(f"{where}: expected an integer, got {value!r}")
    else:
        out = kind(value)
    if action.choices is not None and out not in action.choices:
        choices = ", ".join(map(str, action.choices))
        raise SettingsError(f"{where}: {out!r} is not one of {choices}")
    return out


def _switch(text: str, where: str) -> bool:
    word = text.strip().lower()
    if word in TRUE:
        return True
    if word in FALSE:
        return False
    raise SettingsError(f"{where}: expected 1 or 0 (true, false, yes, no, on, off), got {text!r}")


def _is_switch(action: argparse.Action) -> bool:
    return isinstance(action, (argparse._StoreTrueAction, argparse.BooleanOptionalAction))


def _is_list(action: argparse.Action) -> bool:
    return isinstance(action, argparse._AppendAction) or action.nargs not in (None, "?")


def from_text(action: argparse.Action, text: str, where: str) -> Any:
    """An environment variable's value for ``action``."""
    if _is_switch(action):
        return _switch(text, where)
    if _is_list(action):
        try:
            items = shlex.split(text)
        except ValueError as exc:
            raise SettingsError(f"{where}: {exc}") from None
        return _items(action, items, where)
    return _one(action, text, where)


def from_toml(action: argparse.Action, value: object, where: str) -> Any:
    """A settings file's value for ``action``."""
    if _is_switch(action):
        if not isinstance(value, bool):
            raise SettingsError(f"{where}: expected true or false, got {value!r}")
        return value
    if _is_list(action):
        return _items(action, value if isinstance(value, list) else [value], where)
    return _one(action, value, where)


def _items(action: argparse.Action, items: list[Any], where: str) -> list[Any]:
    n = action.nargs
    if isinstance(n, int) and len(items) != n:
        raise SettingsError(f"{where}: expected {n} values, got {len(items)}")
    if n == "+" and not items:
        raise SettingsError(f"{where}: expected at least one value")
    return [_one(action, item, f"{where}[{i}]") for i, item in enumerate(items)]


@dataclass(frozen=True)
class Sources:
    """What settings are read from besides the flags: the environment and the working folders."""

    env: Mapping[str, str] = field(default_factory=lambda: dict(os.environ))
    cwd: Path = field(default_factory=Path.cwd)
    home: Path = field(default_factory=Path.home)


def resolve(args: argparse.Namespace, root: argparse.ArgumentParser, sources: Sources | None = None) -> None:
    """Fill every option left unset by the flags (see the module doc); ``args.log_level`` ends as the
    level in force, after ``-v`` and ``-q``.  :class:`SettingsError` for a bad value."""
    src = sources or Sources()
    command: tuple[str, ...] = getattr(args, "settings_command", ())
    file = read_file(find_file(getattr(args, "settings", None), src.env, src.cwd, src.home), root)
    args.settings = file.path
    from_file = file.values(command)
    by_path = {node.path: node for node in nodes(root)}
    for n in range(len(command) + 1):
        node = by_path.get(command[:n])
        for dest, (action, default) in (node.kept if node is not None else {}).items():
            if getattr(args, dest, None) is not None:
                continue  # a flag
            var = BY_OPTION.get(long_name(action))
            if var is not None and src.env.get(var.name):
                value = from_text(action, src.env[var.name], var.name)
            elif dest in from_file:
                where, raw = from_file[dest]
                value = from_toml(action, raw, where)
            elif default is argparse.SUPPRESS:
                continue  # an option that is absent unless given
            else:
                value = default
                if isinstance(value, str) and callable(action.type):
                    value = action.type(value)  # as argparse converts a text default
            setattr(args, dest, value)
    args.log_level = log_level(args, src.env, from_file)


def log_level(args: argparse.Namespace, env: Mapping[str, str], from_file: Mapping[str, Any]) -> str:
    """The level in force: ``--log-level``, else ``PUG_LOG_LEVEL``, else the file, else the command's
    default; then one step down per ``-v`` and one up per ``-q``."""
    base = getattr(args, "log_level", None)
    if base is None and env.get("PUG_LOG_LEVEL"):
        base = _level(env["PUG_LOG_LEVEL"], "PUG_LOG_LEVEL")
    if base is None and "log_level" in from_file:
        base = from_file["log_level"][1]
    if base is None:
        base = getattr(args, "default_log_level", DEFAULT_LEVEL)
    shift = int(getattr(args, "quiet", 0) or 0) - int(getattr(args, "verbose", 0) or 0)
    return LEVELS[max(0, min(len(LEVELS) - 1, LEVELS.index(base) + shift))]
