"""Protected mode: a process with no security configuration talks over loopback only.

As Redis does it: unless its Zenoh configuration is secured, or ``--insecure`` is given, a pug process

* takes loopback defaults where neither the file nor the flags say otherwise: it listens on
  ``tcp/127.0.0.1:0`` instead of Zenoh's ``tcp/[::]:0`` (every interface), and multicast scouting is off;
* refuses to start (:class:`UnprotectedError`, a ``ValueError``: the commands exit 2) when it is asked to
  listen on an address that is not loopback, or to scout by multicast (which links it to any peer of the
  network that answers, and lets that peer publish to it).

A configuration is *secured* when every link is mutual TLS: ``transport/link/protocols`` is ``["tls"]``,
``transport/link/tls/enable_mtls`` is true and a root certificate is set, so that
only peers holding a certificate of that authority can link at all (``pug secure init`` writes such
configurations, with access control on top).  Loopback is ``localhost``, ``127.0.0.0/8`` and ``::1``;
Unix sockets are local too.  Any other address, a host name included, counts as beyond loopback.
Connecting out is not restricted: the other end's listener is what protected mode guards.

Stable interface: ``protect(conf, insecure)``, ``is_secured(conf)``, ``exposures(conf)``,
``is_loopback(endpoint)``, ``UnprotectedError``.
"""

from __future__ import annotations

import ipaddress
import json
from typing import Any

import zenoh

from pug_agent.errors import PugError

SECURE_PROTOCOLS = frozenset({"tls"})
LOCAL_PROTOCOLS = frozenset({"unixsock-stream", "unixpipe"})
LOOPBACK_LISTEN = ["tcp/127.0.0.1:0"]

HOW_TO_SECURE = (
    "Secure it: `pug secure init DIR`, then `--config DIR/ROLE.json5` (ROLE: agent, sim, log, planner or "
    "tools) with tls/HOST:PORT endpoints (docs/security.md); or keep to loopback (`--listen "
    "tcp/127.0.0.1:PORT --no-multicast-scouting`); or, on a private network only, pass `--insecure`."
)


class UnprotectedError(PugError, ValueError):
    """The configuration would expose an unsecured process beyond loopback (a ``ValueError`` too: a bad
    setting)."""

    def __str__(self) -> str:  # the message alone, as a ValueError says it
        return self.message


def _get(conf: zenoh.Config, key: str) -> Any:
    return json.loads(conf.get_json(key))


def is_secured(conf: zenoh.Config) -> bool:
    """True when every link the configuration allows is mutual TLS against a root certificate."""
    protocols = _get(conf, "transport/link/protocols")
    tls = _get(conf, "transport/link/tls") or {}
    root = tls.get("root_ca_certificate") or tls.get("root_ca_certificate_base64")
    return (
        isinstance(protocols, list)
        and bool(protocols)
        and set(protocols) <= SECURE_PROTOCOLS
        and tls.get("enable_mtls") is True
        and bool(root)
    )


def is_loopback(endpoint: str) -> bool:
    """True for an endpoint on this machine only: ``tcp/127.0.0.1:7447``, ``tls/[::1]:0``, a Unix socket."""
    proto, sep, rest = endpoint.partition("/")
    if not sep:
        return False
    if proto.lower() in LOCAL_PROTOCOLS:
        return True
    address = rest.split("?", 1)[0].split("#", 1)[0]
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit():
        return False
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:  # a host name, or a scoped address: not known to be loopback
        return False


def listen_endpoints(conf: zenoh.Config) -> list[str]:
    """The endpoints the session will listen on (Zenoh's default for its mode when none is set)."""
    listen = _get(conf, "listen/endpoints")
    if isinstance(listen, dict):  # not set: one default per mode
        mode = _get(conf, "mode") or "peer"
        listen = listen.get(mode, [])
    return [str(e) for e in listen or []]


def exposures(conf: zenoh.Config) -> list[str]:
    """What in ``conf`` reaches beyond loopback, in words; empty when nothing does."""
    out = [f"listen on {e}" for e in listen_endpoints(conf) if not is_loopback(e)]
    if _get(conf, "scouting/multicast/enabled") is not False:  # None: Zenoh's default, on
        out.append("scout by multicast (which links to any peer of the network that answers)")
    return out


def loopback_defaults(conf: zenoh.Config) -> None:
    """Loopback where the configuration says nothing: listen on ``tcp/127.0.0.1:0``, no multicast."""
    if isinstance(_get(conf, "listen/endpoints"), dict):
        conf.insert_json5("listen/endpoints", json.dumps(LOOPBACK_LISTEN))
    if _get(conf, "scouting/multicast/enabled") is None:
        conf.insert_json5("scouting/multicast/enabled", "false")


def protect(conf: zenoh.Config, insecure: bool = False) -> None:
    """Apply protected mode to ``conf`` (in place); :class:`UnprotectedError` if it must refuse to start."""
    if insecure or is_secured(conf):
        return
    loopback_defaults(conf)
    found = exposures(conf)
    if found:
        raise UnprotectedError(
            f"protected mode: no security configuration, and this process would {' and '.join(found)}, so "
            f"anyone who reaches it could publish controls. {HOW_TO_SECURE}"
        )
