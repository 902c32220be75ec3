"""Zenoh configuration shared by every pug daemon.

Stable interface:

* ``add_zenoh_args(parser, tool=False, mode=True)`` adds the flags of zenoh-python's examples, long forms
  only (so they never clash with a subcommand's short options): ``--mode {peer,client}``, ``--connect
  ENDPOINT`` and ``--listen ENDPOINT`` (repeatable), ``--config FILE`` (a Zenoh JSON5 configuration),
  ``--no-multicast-scouting``, ``--cfg KEY:VALUE`` (any configuration path, VALUE in JSON5), and
  ``--insecure`` (leave protected mode).  Each may also come from a ``PUG_*`` variable or ``pug.toml``
  (:mod:`pug_agent.settings`).  ``tool=True`` is for the commands that look at a running system
  (``pug status``, ``watch``, ``reload``): see :data:`TOOL_CONNECT`.
* ``config_from_args(args) -> zenoh.Config``: the file first, then :func:`pug_defaults`, then each flag
  on top of them, then protected mode (:mod:`.protected`): without a security configuration or
  ``--insecure``, loopback only.
* ``open_session(conf) -> zenoh.Session``: ``zenoh.open``, its failure (a port in use, a bad endpoint,
  nothing to connect to) a one-line :class:`~pug_agent.errors.PugError` (exit 2), never a traceback.
* ``loopback_config(listen, connect, config=None) -> zenoh.Config``: peer mode, multicast scouting off,
  the given ``tcp/127.0.0.1:PORT`` (or ``tls/...``) endpoints, on top of a configuration file if given
  (a role's file of the secured profile) and of :func:`pug_defaults`; what tests and ``pug run`` use.
* ``pug_defaults(conf)``: what every pug session sets over Zenoh's defaults: shared memory off.
* ``free_tcp_port()``: a TCP port on 127.0.0.1 that was free a moment ago; ``endpoint(port, protocol)``.
* ``wait_matched(publisher, timeout) -> bool``: wait until a subscriber matches the publisher, since
  samples put before that are lost.

Zenoh peers do not relay for one another: with several processes, either every process listens on its
own endpoint and connects to the others, or they all connect to one that listens and also listen
themselves so that gossip can link them.  A peer does route for its *clients*, and so does a router
(``pug router``): so a tool is a client, and whichever process it connects to answers for every process
linked to it (docs/configuration.md, "Layouts").

**Shared memory is off** (``transport/shared_memory/enabled: false``) in every pug session. eclipse-zenoh
1.6 and later turn it on by default and copy every payload of 3072 bytes or more (a trajectory trace, the
percepts of a scene of some 30 objects) into a 16 MiB pool of its own per sending session, which the
receiving process maps and locks in memory (``mlock``) on the first such sample. The receiver never
unmaps a pool, not even after the sending process has exited, so a long-lived logger or agent grew by
16 MiB (plus 1.25 MiB of the sender's metadata) for every restart of a peer that sent it one large
message. Off on the receiver is enough: a peer announces at link time whether it reads shared memory,
and a sender only uses it towards peers that do. The cost is one copy through the loopback socket for
large payloads (``bench/zenoh_memory.py`` measures both). The order is the configuration file, then
:func:`pug_defaults`, then the flags: a file's ``shared_memory`` setting is overridden, and
``--cfg transport/shared_memory/enabled:true`` turns it back on for one process.
"""

from __future__ import annotations

import argparse
import json
import re
import socket
import threading

import zenoh

from pug_agent.errors import PugError
from pug_agent.transport.protected import protect

TOOL_MODE = "client"
TOOL_CONNECT = ["tcp/127.0.0.1:7447"]
"""A tool's session, unless a flag, a setting or its Zenoh configuration file says otherwise: a client of
the process listening on Zenoh's usual port on this machine (a peer when it is told to ``--listen``).  A
peer routes for its clients (not for other peers), so a tool connected to any process of a star or a
mesh, or to a router, reaches every process linked to it."""


def add_zenoh_args(parser: argparse.ArgumentParser, tool: bool = False, mode: bool = True) -> None:
    """The Zenoh flags; ``tool``: the session of a command that looks at a running system (see
    :data:`TOOL_CONNECT`); ``mode=False`` leaves out ``--mode`` (``pug router`` is always a router)."""
    g = parser.add_argument_group("zenoh (each also from PUG_* and pug.toml: docs/configuration.md)")
    if mode:
        g.add_argument(
            "--mode",
            choices=["peer", "client"],
            help="Zenoh session mode (default: the configuration file's, else "
            + (f"{TOOL_MODE}, or peer with --listen)" if tool else "peer)"),
        )
    connect_default = f"; default {TOOL_CONNECT[0]} in client mode" if tool else ""
    g.add_argument(
        "--connect",
        metavar="ENDPOINT",
        action="append",
        help=f"an endpoint to connect to, tcp/HOST:PORT or tls/HOST:PORT (repeatable{connect_default})",
    )
    g.add_argument(
        "--listen",
        metavar="ENDPOINT",
        action="append",
        help="an endpoint to listen on (repeatable; default tcp/127.0.0.1:0, any free port on loopback)",
    )
    g.add_argument(
        "--config", metavar="FILE", help="a Zenoh configuration file (JSON5), the flags on top of it"
    )
    g.add_argument(
        "--no-multicast-scouting",
        dest="no_multicast_scouting",
        action="store_true",
        help="disable multicast scouting (discover peers only through --connect/--listen; off already "
        "in protected mode)",
    )
    g.add_argument(
        "--cfg",
        metavar="KEY:VALUE",
        action="append",
        help="set a Zenoh configuration path to a JSON5 value, e.g. --cfg 'transport/link/tx/lease:2000' "
        "(repeatable)",
    )
    g.add_argument(
        "--insecure",
        action="store_true",
        help="with no security configuration, still listen beyond loopback or scout by multicast (only on "
        "a private network; see `pug secure` and docs/security.md)",
    )
    if tool:
        parser.set_defaults(zenoh_tool=True)


SHARED_MEMORY = "transport/shared_memory/enabled"


def pug_defaults(conf: zenoh.Config) -> None:
    """Set, in place, what every pug session changes from Zenoh's defaults: shared memory off.

    Zenoh's receiver keeps each sending session's 16 MiB shared-memory pool mapped and locked for its own
    lifetime (see the module's docstring), so a long-lived process would grow with every peer restart.
    """
    conf.insert_json5(SHARED_MEMORY, "false")


def config_from_args(args: argparse.Namespace) -> zenoh.Config:
    """A Zenoh configuration from the flags of :func:`add_zenoh_args`; ``ValueError`` if one is bad."""
    path = getattr(args, "config", None)
    try:
        conf = zenoh.Config.from_file(path) if path else zenoh.Config()
    except zenoh.ZError as exc:
        raise ValueError(f"--config {path}: {_one_line(exc)}") from None
    pug_defaults(conf)
    settings: list[tuple[str, str]] = []
    if getattr(args, "mode", None):
        settings.append(("mode", json.dumps(args.mode)))
    if getattr(args, "connect", None):
        settings.append(("connect/endpoints", json.dumps(args.connect)))
    if getattr(args, "listen", None):
        settings.append(("listen/endpoints", json.dumps(args.listen)))
    if getattr(args, "no_multicast_scouting", False):
        settings.append(("scouting/multicast/enabled", "false"))
    for item in getattr(args, "cfg", None) or []:
        key, sep, value = item.partition(":")
        if not sep or not key:
            raise ValueError(f"--cfg: expected KEY:VALUE, got {item!r}")
        settings.append((key, value))
    for key, value in settings:
        try:
            conf.insert_json5(key, value)
        except zenoh.ZError as exc:
            raise ValueError(f"zenoh configuration {key}={value}: {_one_line(exc)}") from None
    _command_defaults(conf, args)
    protect(conf, insecure=bool(getattr(args, "insecure", False)))
    return conf


def _command_defaults(conf: zenoh.Config, args: argparse.Namespace) -> None:
    """A command's own Zenoh defaults, where neither the flags nor the file set them: a tool's mode and
    endpoint (:data:`TOOL_CONNECT`); a router's mode (always) and listener (``set_defaults`` of
    ``zenoh_mode`` and ``zenoh_listen``)."""
    forced = getattr(args, "zenoh_mode", None)
    if forced is not None:
        conf.insert_json5("mode", json.dumps(forced))
    if getattr(args, "zenoh_tool", False):
        if json.loads(conf.get_json("mode")) is None:
            # a tool told to listen is a peer (a client listens nowhere); else a client
            listens = not isinstance(json.loads(conf.get_json("listen/endpoints")), dict)
            conf.insert_json5("mode", json.dumps("peer" if listens else TOOL_MODE))
        if json.loads(conf.get_json("mode")) == "client" and not json.loads(
            conf.get_json("connect/endpoints")
        ):
            conf.insert_json5("connect/endpoints", json.dumps(TOOL_CONNECT))
    listen = getattr(args, "zenoh_listen", None)
    if listen and isinstance(json.loads(conf.get_json("listen/endpoints")), dict):  # a dict: not set
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))


def _endpoints(conf: zenoh.Config, key: str) -> list[str]:
    value = json.loads(conf.get_json(key))
    if isinstance(value, dict):  # not set: one default per mode
        value = value.get(json.loads(conf.get_json("mode")) or "peer", [])
    return [str(e) for e in value or []]


_RUST_PLACE = re.compile(r"\s*\bat \S+\.rs:\d+\.?")  # " at /root/.cargo/.../unicast.rs:338."
_SINGLE = re.compile(r"Single\(([^()]*)\)")


def _one_line(exc: BaseException) -> str:
    """A Zenoh error's text on one line, without the places in Zenoh's Rust sources it names."""
    text = _SINGLE.sub(r"\1", _RUST_PLACE.sub("", str(exc)))
    return " ".join(text.split()).rstrip(".!") or type(exc).__name__


def open_failure(exc: BaseException, conf: zenoh.Config) -> str:
    """Why ``zenoh.open(conf)`` failed, in one line, with what to do about it."""
    reason = _one_line(exc)
    mode = json.loads(conf.get_json("mode")) or "peer"
    listen = [] if mode == "client" else _endpoints(conf, "listen/endpoints")  # a client listens nowhere
    connect = _endpoints(conf, "connect/endpoints")
    hint = ""
    if "in use" in reason:
        hint = "another process listens there: give another --listen, or stop that process"
    elif "Unable to connect" in reason:
        hint = "nothing answers there: start the process that listens, or give its --connect ENDPOINT"
    elif "port" in reason.lower():
        hint = "an endpoint is PROTOCOL/HOST:PORT with a port from 1 to 65535"
    where = f"mode {mode}, listen {' '.join(listen) or 'nowhere'}, connect {' '.join(connect) or 'nowhere'}"
    return f"cannot open a Zenoh session ({where}): {reason}" + (f"; {hint}" if hint else "")


def open_session(conf: zenoh.Config) -> zenoh.Session:
    """``zenoh.open(conf)``; a failure to open is a :class:`PugError` of one line (the commands exit 2)."""
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        raise PugError(open_failure(exc, conf)) from None


def loopback_config(listen: list[str], connect: list[str], config: str | None = None) -> zenoh.Config:
    """Peer mode, multicast scouting off, listening on ``listen`` and connecting to ``connect``.

    ``config`` is a Zenoh configuration file to start from (e.g. a role's file of the secured profile).
    """
    conf = zenoh.Config.from_file(config) if config else zenoh.Config()
    pug_defaults(conf)
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    return conf


def free_tcp_port() -> int:
    """A port on 127.0.0.1 free at the time of the call (another process may take it afterwards)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def endpoint(port: int, protocol: str = "tcp") -> str:
    return f"{protocol}/127.0.0.1:{port}"


def wait_matched(publisher: zenoh.Publisher, timeout: float = 5.0) -> bool:
    """True once some subscriber matches ``publisher``; False if none did within ``timeout`` seconds."""
    done = threading.Event()

    def on_status(status: zenoh.MatchingStatus) -> None:
        if status.matching:
            done.set()

    listener = publisher.declare_matching_listener(on_status)
    try:
        status = publisher.matching_status
        return bool(status.matching) or done.wait(timeout)  # type: ignore[attr-defined]  # a MatchingStatus (the stub: bool)
    finally:
        listener.undeclare()
