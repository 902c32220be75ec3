"""The secured profile: the files ``pug secure`` writes, and what each role may say, enforced on arrival.

The access-control tests run in one process over loopback TLS: a receiver with a role's configuration,
and a sender holding a valid certificate of some role but with no access control of its own (a peer
writes its own configuration), so whatever the receiver drops, it drops by its own rules.  Each sender
ends with a ``get`` answered by the receiver: the reply travels after everything the sender sent
before it, on the same link, and the receiver's callbacks run on Zenoh's own thread in arrival order
(``indirect=False``), so once the reply is in, what was not received never will be.
"""

from __future__ import annotations

import ipaddress
import json
import stat
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import zenoh
from cryptography import x509
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from pug_agent.cli import main
from pug_agent.transport.protected import is_secured
from pug_agent.transport.security import ROLES, Profile, init_profile, issue
from pug_agent.transport.session import endpoint, free_tcp_port, wait_matched

from .secured import Tokens, replies, role_config, until

TOPICS = ("percepts", "world", "control", "events", "trace/beliefs", "fault")

# what a receiver takes from a sender of each role (the issue's table, written out, not derived)
MAY_PUT = {
    "agent": {"control", "events", "trace/beliefs"},
    "sim": {"percepts", "world", "events"},
    "log": set(),
    "planner": set(),
    "tools": {"fault"},  # a push or a teleport for the simulator, by hand
}


@pytest.fixture(scope="module")
def profile(tmp_path_factory: pytest.TempPathFactory) -> Profile:
    return init_profile(tmp_path_factory.mktemp("secure") / "profile", hosts=["robot1.lan", "10.1.2.3"])


def _load(path: Path) -> x509.Certificate:
    return x509.load_pem_x509_certificate(path.read_bytes())


# --------------------------------------------------------------------------- the files


def test_init_writes_an_authority_and_each_roles_files(profile: Profile) -> None:
    names = {p.name for p in profile.folder.iterdir()}
    expected = {"ca.pem", "ca.key"} | {f"{r}.{ext}" for r in ROLES for ext in ("pem", "key", "json5")}
    assert names == expected
    assert stat.S_IMODE(profile.folder.stat().st_mode) == 0o700
    for name in names:
        mode = stat.S_IMODE((profile.folder / name).stat().st_mode)
        assert mode == (0o600 if name.endswith(".key") else 0o644), name
        assert (profile.folder / name).read_text().isascii()
    for role in ROLES:
        assert profile.config(role) == profile.folder / f"{role}.json5"


def test_the_authority_signs_role_certificates_and_nothing_below_them(profile: Profile) -> None:
    ca = _load(profile.folder / "ca.pem")
    constraints = ca.extensions.get_extension_for_class(x509.BasicConstraints)
    assert constraints.critical and constraints.value.ca and constraints.value.path_length == 0
    ca.verify_directly_issued_by(ca)


@pytest.mark.parametrize("role", ROLES)
def test_each_role_certificate(profile: Profile, role: str) -> None:
    ca = _load(profile.folder / "ca.pem")
    cert = _load(profile.folder / f"{role}.pem")
    cert.verify_directly_issued_by(ca)
    assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == role
    assert not cert.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    usage = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
    assert set(usage) == {ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH}
    san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert set(san.get_values_for_type(x509.DNSName)) == {"localhost", "robot1.lan"}
    assert set(san.get_values_for_type(x509.IPAddress)) == {
        ipaddress.ip_address(a) for a in ("127.0.0.1", "::1", "10.1.2.3")
    }
    public = cert.public_key()
    assert isinstance(public, ec.EllipticCurvePublicKey) and public.curve.name == "secp256r1"
    text = (profile.folder / f"{role}.key").read_text()
    assert text.startswith("-----BEGIN PRIVATE KEY-----")  # PKCS#8, not the "EC PRIVATE KEY" of SEC1


@pytest.mark.parametrize("role", ROLES)
def test_each_config_is_a_secured_zenoh_config_naming_the_roles_files(profile: Profile, role: str) -> None:
    conf = zenoh.Config.from_file(str(profile.config(role)))
    assert is_secured(conf)
    tls = conf.get_json("transport/link/tls")
    for name in ("ca.pem", f"{role}.pem", f"{role}.key"):
        assert str(profile.folder / name) in tls
    assert '"deny"' in conf.get_json("access_control/default_permission")


def test_mount_names_the_files_where_the_daemons_see_them(tmp_path: Path) -> None:
    p = init_profile(tmp_path / "s", mount=Path("/secure"), ca_key_path=tmp_path / "offline" / "ca.key")
    assert (tmp_path / "offline" / "ca.key").is_file() and not (tmp_path / "s" / "ca.key").exists()
    tls = zenoh.Config.from_file(str(p.config("sim"))).get_json("transport/link/tls")
    assert "/secure/ca.pem" in tls and "/secure/sim.key" in tls and str(tmp_path) not in tls


def test_init_never_overwrites_a_profile_by_accident(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "s"
    assert main(["secure", "init", str(folder)]) == 0
    before = (folder / "ca.pem").read_bytes()
    assert main(["secure", "init", str(folder)]) == 2
    assert "already holds a profile" in capsys.readouterr().err
    assert main(["secure", "init", str(folder), "--keep"]) == 0
    assert (folder / "ca.pem").read_bytes() == before
    assert main(["secure", "init", str(folder), "--force"]) == 0
    assert (folder / "ca.pem").read_bytes() != before
    (folder / "log.key").unlink()
    assert main(["secure", "init", str(folder), "--keep"]) == 2  # a partial profile is not kept
    assert "holds part of a profile" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--host", "bad host!"], "--host must be an IP address or a DNS name"),
        (["--days", "0"], "--days must be at least 1"),
    ],
)
def test_bad_arguments_exit_2_and_write_nothing(
    tmp_path: Path, argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["secure", "init", str(tmp_path / "s"), *argv]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "s").exists()


def test_issue_signs_another_certificate_of_a_role_with_the_same_authority(tmp_path: Path) -> None:
    p = init_profile(tmp_path / "s")
    config = issue(p.folder, "sim", name="lidar", hosts=["lidar.lan"])
    assert config == p.folder / "lidar.json5"
    cert = _load(p.folder / "lidar.pem")
    cert.verify_directly_issued_by(_load(p.folder / "ca.pem"))
    assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == "sim"
    assert stat.S_IMODE((p.folder / "lidar.key").stat().st_mode) == 0o600
    assert str(p.folder / "lidar.key") in config.read_text()
    old = (p.folder / "agent.pem").read_bytes()
    issue(p.folder, "agent")  # a renewal, in place
    assert (p.folder / "agent.pem").read_bytes() != old


def test_issue_without_an_authority_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["secure", "issue", str(tmp_path), "sim"]) == 2
    assert "ca.pem" in capsys.readouterr().err


# --------------------------------------------------------------------------- who may speak


class Receiver:
    """A process of role ``log`` (it hears everything): what arrives from its peers."""

    def __init__(self, profile: Profile) -> None:
        self.endpoint = endpoint(free_tcp_port(), "tls")
        self.session = zenoh.open(role_config(profile, "log", [self.endpoint], []))
        self.puts: list[tuple[str, bytes]] = []
        self._lock = threading.Lock()
        self.tokens = Tokens(self.session)
        # callbacks on Zenoh's thread, in arrival order: a reply goes out after every earlier put is in
        direct = zenoh.handlers.Callback(self._on_put, indirect=False)
        answer = zenoh.handlers.Callback(_answer("log"), indirect=False)
        self.subs = [self.session.declare_subscriber("pug/**", direct)]
        self.queryable = self.session.declare_queryable("pug/R1/status/log", answer)
        self.token = self.session.liveliness().declare_token("pug/R1/alive/log")

    def _on_put(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self.puts.append((str(sample.key_expr), sample.payload.to_bytes()))

    def received(self) -> list[tuple[str, bytes]]:
        with self._lock:
            return list(self.puts)

    def close(self) -> None:
        self.session.close()


@pytest.fixture
def receiver(profile: Profile) -> Iterator[Receiver]:
    r = Receiver(profile)
    try:
        yield r
    finally:
        r.close()


@pytest.mark.parametrize("role", ROLES)
def test_a_role_puts_only_on_its_topics(profile: Profile, receiver: Receiver, role: str) -> None:
    with zenoh.open(role_config(profile, role, [], [receiver.endpoint], own_rules=False)) as sender:
        assert Tokens(sender).wait("pug/R1/alive/log"), "no link to the receiver"
        for topic in TOPICS:
            pub = sender.declare_publisher(
                f"pug/R1/{topic}", congestion_control=zenoh.CongestionControl.BLOCK
            )
            assert wait_matched(pub), topic  # the sender knows the receiver's subscriber: it sends
            for _ in range(3):
                pub.put(f"{role}:{topic}".encode())
        assert replies(sender, "pug/R1/status/log") == [("pug/R1/status/log", b"log")]
        got = {key.removeprefix("pug/R1/") for key, _ in receiver.received()}
        assert got == MAY_PUT[role]
        assert len(receiver.received()) == 3 * len(MAY_PUT[role])


@pytest.mark.parametrize("role", ROLES)
def test_a_role_declares_tokens_and_queryables_only_in_its_own_name(
    profile: Profile, receiver: Receiver, role: str
) -> None:
    """On robot R2, where the receiver declares nothing of its own."""
    with zenoh.open(role_config(profile, role, [], [receiver.endpoint], own_rules=False)) as sender:
        others = [r for r in ROLES if r != role]
        answer = _answer(role)
        _queryables = [sender.declare_queryable(f"pug/R2/status/{r}", answer) for r in [*others, role]]
        _tokens = [sender.liveliness().declare_token(f"pug/R2/alive/{r}") for r in [*others, role]]
        assert receiver.tokens.wait(f"pug/R2/alive/{role}")  # declared last, after the others
        assert {k for k in receiver.tokens.now() if k.startswith("pug/R2/")} == {f"pug/R2/alive/{role}"}
        assert replies(receiver.session, f"pug/R2/status/{role}") == [
            (f"pug/R2/status/{role}", role.encode())
        ]
        for r in others:
            assert replies(receiver.session, f"pug/R2/status/{r}", timeout=2.0) == [], r


@pytest.mark.parametrize("role", ROLES)
def test_only_a_planner_serves_plans(profile: Profile, receiver: Receiver, role: str) -> None:
    """A queryable on pug/<service>/plan/motion answers the receiver only from a peer of the planner
    role: no other role can pose as a planner service and hand an agent its plans."""
    with zenoh.open(role_config(profile, role, [], [receiver.endpoint], own_rules=False)) as sender:
        _served = sender.declare_queryable("pug/fleet/plan/motion", _answer(role))
        _token = sender.liveliness().declare_token(f"pug/R2/alive/{role}")
        assert receiver.tokens.wait(f"pug/R2/alive/{role}")  # linked, its declarations sent before it
        got = replies(receiver.session, "pug/fleet/plan/motion", timeout=2.0)
        assert got == ([("pug/fleet/plan/motion", b"planner")] if role == "planner" else []), role


def _answer(role: str) -> Callable[[zenoh.Query], None]:
    def answer(query: zenoh.Query) -> None:
        query.reply(query.key_expr, role.encode())

    return answer


def test_every_role_may_listen_and_ask(profile: Profile, receiver: Receiver) -> None:
    """The receiver's rules let a peer of any role subscribe and query (reading is not restricted)."""
    got: dict[str, threading.Event] = {r: threading.Event() for r in ROLES}
    sessions = []
    try:
        for role in ROLES:
            s = zenoh.open(role_config(profile, role, [], [receiver.endpoint], own_rules=False))
            sessions.append(s)
            s.declare_subscriber("pug/R1/world", lambda _smp, e=got[role]: e.set())
            assert replies(s, "pug/R1/status/log") == [("pug/R1/status/log", b"log")], role
        pub = receiver.session.declare_publisher("pug/R1/world")
        for _ in range(50):
            pub.put(b"w")
            if all(e.wait(0.1) for e in got.values()):
                break
        assert all(e.is_set() for e in got.values()), {r: e.is_set() for r, e in got.items()}
    finally:
        for s in sessions:
            s.close()


def test_a_sensor_with_an_issued_sim_certificate_is_heard_as_the_simulator(
    profile: Profile, receiver: Receiver
) -> None:
    config = issue(profile.folder, "sim", name="lidar")
    try:
        conf = zenoh.Config.from_file(str(config))  # as a program of the user's would take it
        conf.insert_json5("connect/endpoints", json.dumps([receiver.endpoint]))
        with zenoh.open(conf) as sensor:
            pub = sensor.declare_publisher(
                "pug/R1/percepts", congestion_control=zenoh.CongestionControl.BLOCK
            )
            assert wait_matched(pub)
            pub.put(b"lidar")
            assert replies(sensor, "pug/R1/status/log") == [("pug/R1/status/log", b"log")]
        assert receiver.received() == [("pug/R1/percepts", b"lidar")]
    finally:
        for ext in ("pem", "key", "json5"):
            (profile.folder / f"lidar.{ext}").unlink()


def test_a_certificate_of_the_authority_with_no_role_links_and_may_do_nothing(
    profile: Profile, receiver: Receiver, tmp_path: Path
) -> None:
    from pug_agent.transport.certificates import cert_pem, issue_certificate, key_pem, load_ca

    ca_key, ca_cert = load_ca(profile.folder / "ca.pem", profile.folder / "ca.key")
    key, cert = issue_certificate(ca_key, ca_cert, "robot-owner")  # CN of no role
    (tmp_path / "odd.key").write_bytes(key_pem(key))
    (tmp_path / "odd.pem").write_bytes(cert_pem(cert))
    conf = role_config(profile, "tools", [], [receiver.endpoint], own_rules=False)
    for side in ("listen", "connect"):
        conf.insert_json5(f"transport/link/tls/{side}_certificate", json.dumps(str(tmp_path / "odd.pem")))
        conf.insert_json5(f"transport/link/tls/{side}_private_key", json.dumps(str(tmp_path / "odd.key")))
    with zenoh.open(conf) as odd:
        assert list(odd.info.peers_zid()), "a certificate of the authority links"
        _token = odd.liveliness().declare_token("pug/R2/alive/robot-owner")
        pub = odd.declare_publisher("pug/R1/control", congestion_control=zenoh.CongestionControl.BLOCK)
        for _ in range(3):
            pub.put(b"odd")
        assert replies(odd, "pug/R1/status/log", timeout=2.0) == []  # not even a query gets through
        zid = str(odd.info.zid())
    # the link's close comes after its puts, handled in order on the receiver's thread: once the peer
    # is gone, whatever it sent has been handled
    assert until(lambda: zid not in {str(z) for z in receiver.session.info.peers_zid()})
    assert receiver.received() == []
    assert not any(k.startswith("pug/R2/") for k in receiver.tokens.now())
