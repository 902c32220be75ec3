"""Helpers for tests of the secured profile: role sessions, strangers, and bounded waits on events."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable

import zenoh

from pug_agent.transport.security import Profile
from pug_agent.transport.session import loopback_config


def role_config(
    profile: Profile, role: str, listen: list[str], connect: list[str], *, own_rules: bool = True
) -> zenoh.Config:
    """A role's configuration from the profile; ``own_rules=False`` is a peer that holds the role's
    certificate but wrote its own configuration: no access control at all on its side."""
    conf = loopback_config(listen, connect, str(profile.config(role)))
    if not own_rules:
        conf.insert_json5("access_control/enabled", "false")
    return conf


def plain_tcp(connect: list[str]) -> zenoh.Config:
    """A stranger with no credentials at all, speaking plain TCP."""
    return loopback_config([], connect)


def tls_without_certificate(profile: Profile, connect: list[str]) -> zenoh.Config:
    """A stranger speaking TLS, trusting our authority (its certificate is public), with no certificate."""
    conf = loopback_config([], connect)
    conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(profile.folder / "ca.pem")))
    return conf


def foreign_certificate(profile: Profile, foreign: Profile, role: str, connect: list[str]) -> zenoh.Config:
    """A stranger holding a certificate of the right role, signed by another authority."""
    conf = loopback_config([], connect, str(foreign.config(role)))
    conf.insert_json5("access_control/enabled", "false")
    conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(profile.folder / "ca.pem")))
    return conf


class Tokens:
    """The liveliness tokens a session sees, with a bounded wait for a condition on them."""

    def __init__(self, session: zenoh.Session, key: str = "pug/**") -> None:
        self.alive: set[str] = set()
        self._cond = threading.Condition()
        self.sub = session.liveliness().declare_subscriber(key, self._on, history=True)

    def _on(self, sample: zenoh.Sample) -> None:
        with self._cond:
            if sample.kind == zenoh.SampleKind.PUT:
                self.alive.add(str(sample.key_expr))
            else:
                self.alive.discard(str(sample.key_expr))
            self._cond.notify_all()

    def wait(self, key: str, timeout: float = 20.0) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: key in self.alive, timeout)

    def now(self) -> set[str]:
        with self._cond:
            return set(self.alive)


def until(condition: Callable[[], bool], timeout: float = 10.0) -> bool:
    """Poll ``condition`` (a state Zenoh offers no event for, such as a peer's link) up to ``timeout``."""
    deadline = time.monotonic() + timeout
    pause = threading.Event()
    while not condition():
        if time.monotonic() >= deadline:
            return False
        pause.wait(0.02)
    return True


def replies(session: zenoh.Session, key: str, timeout: float = 5.0) -> list[tuple[str, bytes]]:
    """Every reply to one ``get`` (bounded by ``timeout``): (key, payload)."""
    out = []
    for reply in session.get(key, timeout=timeout):
        if reply.ok is not None:
            out.append((str(reply.ok.key_expr), reply.ok.payload.to_bytes()))
    return out
