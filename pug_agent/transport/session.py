"""Zenoh configuration shared by every pug daemon.

Stable interface:

* ``add_zenoh_args(parser)`` adds the flags of zenoh-python's examples, long forms only (so they never
  clash with a subcommand's short options): ``--mode {peer,client}``, ``--connect ENDPOINT`` and
  ``--listen ENDPOINT`` (repeatable), ``--config FILE`` (a Zenoh JSON5 configuration),
  ``--no-multicast-scouting``, ``--cfg KEY:VALUE`` (any configuration path, VALUE in JSON5), and
  ``--insecure`` (leave protected mode).
* ``config_from_args(args) -> zenoh.Config``: the file first, then each flag on top of it, then protected
  mode (:mod:`.protected`): without a security configuration or ``--insecure``, loopback only.
* ``loopback_config(listen, connect, config=None) -> zenoh.Config``: peer mode, multicast scouting off,
  the given ``tcp/127.0.0.1:PORT`` (or ``tls/...``) endpoints, on top of a configuration file if given
  (a role's file of the secured profile); what tests and ``pug run`` use.
* ``free_tcp_port()``: a TCP port on 127.0.0.1 that was free a moment ago; ``endpoint(port, protocol)``.
* ``wait_matched(publisher, timeout) -> bool``: wait until a subscriber matches the publisher, since
  samples put before that are lost.

Zenoh peers do not relay for one another: with several processes, either every process listens on its
own endpoint and connects to the others, or they all connect to one that listens and also listen
themselves so that gossip can link them.
"""

from __future__ import annotations

import argparse
import json
import socket
import threading

import zenoh

from pug_agent.transport.protected import protect


def add_zenoh_args(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("zenoh")
    g.add_argument("--mode", choices=["peer", "client"], help="Zenoh session mode (default: peer)")
    g.add_argument(
        "--connect", metavar="ENDPOINT", action="append", help="endpoint to connect to (tcp/HOST:PORT)"
    )
    g.add_argument("--listen", metavar="ENDPOINT", action="append", help="endpoint to listen on")
    g.add_argument("--config", metavar="FILE", help="a Zenoh configuration file (JSON5)")
    g.add_argument(
        "--no-multicast-scouting",
        dest="no_multicast_scouting",
        action="store_true",
        help="disable multicast scouting (discover peers only through --connect/--listen)",
    )
    g.add_argument(
        "--cfg",
        metavar="KEY:VALUE",
        action="append",
        default=[],
        help="set a Zenoh configuration path to a JSON5 value, e.g. --cfg 'transport/link/tx/lease:2000'",
    )
    g.add_argument(
        "--insecure",
        action="store_true",
        help="with no security configuration, still listen beyond loopback or scout by multicast (only on "
        "a private network; see `pug secure` and docs/security.md)",
    )


def config_from_args(args: argparse.Namespace) -> zenoh.Config:
    """A Zenoh configuration from the flags of :func:`add_zenoh_args`; ``ValueError`` if one is bad."""
    path = getattr(args, "config", None)
    try:
        conf = zenoh.Config.from_file(path) if path else zenoh.Config()
    except zenoh.ZError as exc:
        raise ValueError(f"--config {path}: {exc}") from None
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
            raise ValueError(f"zenoh configuration {key}={value}: {exc}") from None
    protect(conf, insecure=bool(getattr(args, "insecure", False)))
    return conf


def loopback_config(listen: list[str], connect: list[str], config: str | None = None) -> zenoh.Config:
    """Peer mode, multicast scouting off, listening on ``listen`` and connecting to ``connect``.

    ``config`` is a Zenoh configuration file to start from (e.g. a role's file of the secured profile).
    """
    conf = zenoh.Config.from_file(config) if config else zenoh.Config()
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
        # zenoh's stub types matching_status as bool; at run time it is a MatchingStatus object
        return bool(publisher.matching_status.matching) or done.wait(timeout)  # type: ignore[attr-defined]
    finally:
        listener.undeclare()
