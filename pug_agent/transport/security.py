"""The secured profile: who may speak, with Zenoh's own mutual TLS and access control.

    pug secure init DIR [--host H]... [--days N] [--mount PATH] [--ca-key FILE] [--force | --keep]
    pug secure issue DIR ROLE [--name NAME] [--host H]... [--days N] [--mount PATH] [--ca-key FILE]

``init`` makes a certificate authority (``DIR/ca.pem``, its key ``DIR/ca.key`` or ``--ca-key``) and, for
each role, a certificate and key signed by it (``DIR/ROLE.pem``, ``DIR/ROLE.key``) and a Zenoh
configuration (``DIR/ROLE.json5``) that a daemon takes with ``--config``.  ``issue`` signs one more
certificate for a role with the same authority: a second sensor, or a renewal.

The roles, and what a peer of each may send (:data:`PUTS`, the one source of these rules):

===========  =====================================================================
``agent``    puts ``control``, ``events``, ``trace/*``
``sim``      puts ``percepts``, ``world``, ``events`` (real sensors hold this role too)
``log``      puts nothing
``planner``  puts nothing; serves (queryables and their replies) ``plan/*``: ``pug planner``'s
             ``pug/<service>/plan/motion`` and ``.../task`` (:data:`SERVES`)
``tools``    puts ``fault`` (``pug fault``: a push or teleport for ``pug sim``; also ``pug watch``,
             ``pug status``, ``pug run``'s own session)
===========  =====================================================================

Every role may subscribe and query anything under ``pug/``, and declare liveliness tokens, queryables
and the replies of those queryables on keys of its own name, ``pug/<robot>/<what>/<role>``.  A ``tools``
process is a Zenoh client of the process it connects to, which relays for it the others' replies,
tokens, queryables and messages: so the tools' own configuration (:data:`RELAYED`) takes those from
whichever role relays them (a tool only reads; it trusts the daemons it connects to).  A peer is
known by the common name of its certificate (CN = the role), checked by mutual TLS against the
authority.  The rules are enforced where data arrives (ingress): each process filters what its peers
send it, whatever the peer's own configuration says, since a peer holding a valid certificate writes its
own.  What leaves a process (egress) is not filtered.  Certificates: EC P-256 keys in PKCS#8, alternative
names ``localhost``, ``127.0.0.1``, ``::1`` and each ``--host``; key files are written with mode 0600.

Stable interface: ``ROLES``, ``PUTS``, ``access_control()``, ``role_config(role, paths)``,
``init_profile(...) -> Profile``, ``issue(...)``, ``register(sub)`` (the ``pug secure`` command).
``docs/security.md`` is the user's guide.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pug_agent.errors import PugError
from pug_agent.transport.topics import check_chunk

ROLES = ("agent", "sim", "log", "planner", "tools")

# what a peer of each role may put, as key expressions under pug/<robot>/
PUTS: dict[str, tuple[str, ...]] = {
    "agent": ("control", "events", "trace/*"),
    "sim": ("percepts", "world", "events"),
    "log": (),
    "planner": (),
    "tools": ("fault",),  # only a tool moves the simulated robot by hand (docs/security.md)
}

# what a peer of each role may serve besides its own name's keys: queryables and their replies, as key
# expressions under pug/<service>/
SERVES: dict[str, tuple[str, ...]] = {"planner": ("plan/*",)}

# every kind of message Zenoh's access control knows
MESSAGES = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
)
READ = ("declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query")
OWN = ("liveliness_token", "declare_queryable", "reply")
# what a client (a tool) takes from the process it connects to, on behalf of the processes behind it
RELAYED = ("put", "liveliness_token", "declare_queryable", "reply")

DEFAULT_DAYS = 365


def access_control(of_role: str | None = None) -> dict[str, Any]:
    """The ``access_control`` section of the configuration of role ``of_role``: the same for every role,
    but that a ``tools`` process also takes what the process it is a client of relays (:data:`RELAYED`)."""
    rules: list[dict[str, Any]] = [
        _rule("egress", ["egress"], MESSAGES, ["**"]),
        _rule("read", ["ingress"], READ, ["pug/**"]),
    ]
    relayed = of_role == "tools"
    if relayed:
        rules.append(_rule("relayed", ["ingress"], RELAYED, ["pug/**"]))
    policies = []
    for role in ROLES:
        mine = ["egress", "read", f"{role}-own", *(["relayed"] if relayed else [])]
        rules.append(_rule(f"{role}-own", ["ingress"], OWN, [f"pug/*/*/{role}"]))
        if PUTS[role]:
            rules.append(_rule(f"{role}-put", ["ingress"], ("put",), [f"pug/*/{k}" for k in PUTS[role]]))
            mine.append(f"{role}-put")
        if SERVES.get(role):
            serves = [f"pug/*/{k}" for k in SERVES[role]]
            rules.append(_rule(f"{role}-serve", ["ingress"], ("declare_queryable", "reply"), serves))
            mine.append(f"{role}-serve")
        policies.append({"id": role, "rules": mine, "subjects": [role]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": [{"id": role, "cert_common_names": [role]} for role in ROLES],
        "policies": policies,
    }


def _rule(ident: str, flows: list[str], messages: Sequence[str], keys: list[str]) -> dict[str, Any]:
    return {"id": ident, "permission": "allow", "flows": flows, "messages": list(messages), "key_exprs": keys}


@dataclass(frozen=True)
class RolePaths:
    """Where a role's files are, as the process that uses them sees them."""

    ca: str
    certificate: str
    key: str


def role_config(role: str, paths: RolePaths) -> dict[str, Any]:
    """A Zenoh configuration for a process of ``role``: peer mode (a tool: client mode), mutual TLS only,
    access control.

    No endpoints: a daemon adds its own with ``--listen tls/HOST:PORT`` and ``--connect tls/HOST:PORT``.
    """
    return {
        "mode": "client" if role == "tools" else "peer",
        "scouting": {"multicast": {"enabled": False}},
        "listen": {"endpoints": []},
        "connect": {"endpoints": []},
        "transport": {
            "link": {
                "protocols": ["tls"],
                "tls": {
                    "root_ca_certificate": paths.ca,
                    "listen_certificate": paths.certificate,
                    "listen_private_key": paths.key,
                    "connect_certificate": paths.certificate,
                    "connect_private_key": paths.key,
                    "enable_mtls": True,
                    "verify_name_on_connect": True,
                    "close_link_on_expiration": True,
                },
            }
        },
        "access_control": access_control(role),
    }


def config_text(role: str, name: str, paths: RolePaths) -> str:
    head = (
        f"// pug secured profile: the Zenoh configuration of {name!r}, role {role!r}\n"
        f"// (written by `pug secure`; docs/security.md says what each role may do).\n"
        f"// Run a daemon with --config THIS_FILE --listen tls/HOST:PORT --connect tls/HOST:PORT.\n"
    )
    return head + json.dumps(role_config(role, paths), indent=2) + "\n"


# --------------------------------------------------------------------------- the folder


@dataclass(frozen=True)
class Profile:
    """A folder made by :func:`init_profile`: the configuration file of each role."""

    folder: Path
    configs: dict[str, Path]
    kept: bool = False  # True when ``keep`` left a profile already there

    def config(self, role: str) -> Path:
        return self.configs[role]


def profile_files(folder: Path, ca_key: Path) -> list[Path]:
    """Every file of a profile: the authority's certificate and key, then each role's three files."""
    out = [folder / "ca.pem", ca_key]
    for role in ROLES:
        out += [folder / f"{role}.pem", folder / f"{role}.key", folder / f"{role}.json5"]
    return out


def _check(hosts: Sequence[str], days: int) -> None:
    from pug_agent.transport.certificates import alt_names

    if days < 1:
        raise ValueError(f"--days must be at least 1, got {days}")
    alt_names(hosts)  # ValueError on a bad host, before any file is written


def init_profile(
    folder: Path,
    hosts: Sequence[str] = (),
    days: int = DEFAULT_DAYS,
    mount: Path | None = None,
    ca_key_path: Path | None = None,
    force: bool = False,
    keep: bool = False,
) -> Profile:
    """Make the authority, each role's certificate and key, and each role's configuration in ``folder``.

    ``mount`` is the folder's path as the daemons will see it (a container's mount point); the
    configurations name files there.  A folder that already holds a profile is an error
    (``FileExistsError``) unless ``force`` (replace everything: a new authority) or ``keep`` (leave a
    complete profile as it is).
    """
    from pug_agent.transport.certificates import CA_DAYS, cert_pem, key_pem, make_ca, write_file

    folder = folder.absolute()
    ca_key_path = (ca_key_path or folder / "ca.key").absolute()
    _check(hosts, days)
    files = profile_files(folder, ca_key_path)
    present = [p for p in files if p.exists()]
    configs = {role: folder / f"{role}.json5" for role in ROLES}
    if present and not force:
        if keep and len(present) == len(files):
            return Profile(folder, configs, kept=True)
        names = ", ".join(p.name for p in present[:3]) + (", ..." if len(present) > 3 else "")
        what = "holds part of a profile" if keep else "already holds a profile"
        raise FileExistsError(
            f"{folder} {what} ({names}): --force replaces all of it (a new authority: every process must "
            f"then restart with the new files), --keep leaves a complete one as it is"
        )
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    ca_key_path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    authority = make_ca(max(days, CA_DAYS))
    write_file(ca_key_path, key_pem(authority[0]), 0o600)
    write_file(folder / "ca.pem", cert_pem(authority[1]))
    for role in ROLES:
        _write_role(folder, mount or folder, authority, role, role, hosts, days)
    return Profile(folder, configs)


def _write_role(
    folder: Path,
    mount: Path,
    authority: tuple[Any, Any],
    role: str,
    name: str,
    hosts: Sequence[str],
    days: int,
) -> Path:
    from pug_agent.transport.certificates import cert_pem, issue_certificate, key_pem, write_file

    key, cert = issue_certificate(authority[0], authority[1], role, hosts, days)
    write_file(folder / f"{name}.key", key_pem(key), 0o600)
    write_file(folder / f"{name}.pem", cert_pem(cert))
    config = folder / f"{name}.json5"
    paths = RolePaths(str(mount / "ca.pem"), str(mount / f"{name}.pem"), str(mount / f"{name}.key"))
    write_file(config, config_text(role, name, paths).encode())
    return config


def issue(
    folder: Path,
    role: str,
    name: str | None = None,
    hosts: Sequence[str] = (),
    days: int = DEFAULT_DAYS,
    mount: Path | None = None,
    ca_key_path: Path | None = None,
) -> Path:
    """Sign one more certificate of ``role`` with the folder's authority, as ``NAME.{pem,key,json5}``.

    With ``name`` the role's own (the default), this renews that role's certificate in place.
    """
    from pug_agent.transport.certificates import load_ca

    folder = folder.absolute()
    if role not in ROLES:
        raise ValueError(f"the role must be one of {', '.join(ROLES)}, got {role!r}")
    name = check_chunk(name or role, "--name")
    if name == "ca":
        raise ValueError("--name ca would overwrite the authority's certificate")
    _check(hosts, days)
    ca_key_path = (ca_key_path or folder / "ca.key").absolute()
    try:
        authority = load_ca(folder / "ca.pem", ca_key_path)
    except OSError as exc:
        raise FileNotFoundError(
            f"{exc.filename}: {exc.strerror} (make the folder with `pug secure init`)"
        ) from None
    except ValueError as exc:
        raise ValueError(f"{folder}: not a pug authority: {exc}") from None
    return _write_role(folder, mount or folder, authority, role, name, hosts, days)


# --------------------------------------------------------------------------- command line


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "secure",
        help="make the secured profile: a certificate authority, role certificates, Zenoh configurations",
        description="Mutual TLS and access control for pug's processes (docs/security.md).",
    )
    inner = p.add_subparsers(dest="secure_command", metavar="{init,issue}")

    def common(q: argparse.ArgumentParser) -> None:
        q.add_argument(
            "--host",
            action="append",
            default=[],
            metavar="H",
            help="one more name or address of the certificates, besides localhost, 127.0.0.1, ::1 "
            "(repeatable): what peers put in tls/HOST:PORT",
        )
        q.add_argument(
            "--days",
            type=int,
            default=DEFAULT_DAYS,
            metavar="N",
            help=f"certificates valid N days ({DEFAULT_DAYS})",
        )
        q.add_argument(
            "--mount",
            metavar="PATH",
            help="the folder's path as the daemons see it, e.g. a container's mount point (default: DIR)",
        )
        q.add_argument("--ca-key", metavar="FILE", help="the authority's private key (default: DIR/ca.key)")

    q = inner.add_parser(
        "init",
        help="make a new authority and every role's certificate and configuration",
        description="Make a certificate authority in DIR (ca.pem, ca.key or --ca-key) and, for each role "
        "(agent, sim, log, planner, tools), a certificate, its key and a Zenoh configuration, ROLE.json5, "
        "that a process takes with --config.  docs/security.md",
    )
    q.add_argument("dir", metavar="DIR", help="the folder to write (made with mode 0700 if missing)")
    common(q)
    g = q.add_mutually_exclusive_group()
    g.add_argument("--force", action="store_true", help="replace a profile already in DIR")
    g.add_argument("--keep", action="store_true", help="leave a complete profile already in DIR as it is")
    q.set_defaults(func=cmd_init)

    q = inner.add_parser(
        "issue",
        help="sign one more certificate for a role (a sensor, or a renewal)",
        description="Sign one more certificate of ROLE with DIR's authority, as NAME.pem, NAME.key and "
        "NAME.json5: a second sensor, or a renewal (NAME is the role's own).",
    )
    q.add_argument("dir", metavar="DIR", help="a folder made by `pug secure init`")
    q.add_argument("role", choices=ROLES, help="the role the certificate grants")
    q.add_argument("--name", metavar="NAME", help="the files' name, NAME.{pem,key,json5} (default: ROLE)")
    common(q)
    q.set_defaults(func=cmd_issue)

    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def _opt_path(value: str | None) -> Path | None:
    return Path(value) if value else None


def cmd_init(args: argparse.Namespace) -> int:
    try:
        profile = init_profile(
            Path(args.dir),
            args.host,
            args.days,
            _opt_path(args.mount),
            _opt_path(args.ca_key),
            force=args.force,
            keep=args.keep,
        )
    except (OSError, ValueError) as exc:
        raise PugError(str(exc)) from None
    print(f"secured profile in {profile.folder}{' (kept as it was)' if profile.kept else ''}:")
    for role in ROLES:
        print(f"  {role:<6} --config {profile.config(role)}")
    print("listen and connect with tls/HOST:PORT endpoints; docs/security.md says what each role may do")
    return 0


def cmd_issue(args: argparse.Namespace) -> int:
    try:
        config = issue(
            Path(args.dir),
            args.role,
            args.name,
            args.host,
            args.days,
            _opt_path(args.mount),
            _opt_path(args.ca_key),
        )
    except (OSError, ValueError) as exc:
        raise PugError(str(exc)) from None
    print(f"{args.role} certificate: --config {config}")
    return 0


if __name__ == "__main__":
    from pug_agent.cli import main

    sys.exit(main(["secure", *sys.argv[1:]]))
