"""Protected mode: with no security configuration, a process keeps to loopback unless ``--insecure``.

Listening "beyond loopback" is tested with ``tcp/0.0.0.0:PORT#iface=lo``: to protected mode it is the
wildcard address, which it must refuse, while the socket Zenoh binds with ``--insecure`` is tied to the
loopback device, so no test traffic leaves the machine.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import threading
from pathlib import Path

import pytest
import zenoh

from pug_agent.cli import main
from pug_agent.transport.protected import (
    UnprotectedError,
    exposures,
    is_loopback,
    is_secured,
    protect,
)
from pug_agent.transport.security import init_profile
from pug_agent.transport.session import (
    add_zenoh_args,
    config_from_args,
    endpoint,
    free_tcp_port,
    loopback_config,
)
from pug_agent.transport.topics import Topics


def _parse(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_zenoh_args(p)
    return p.parse_args(argv)


def _get(conf: zenoh.Config, key: str) -> object:
    return json.loads(conf.get_json(key))


def wide(port: int) -> str:
    """The wildcard address to protected mode; the loopback device to the kernel."""
    return f"tcp/0.0.0.0:{port}#iface=lo"


@pytest.mark.parametrize(
    ("ep", "loopback"),
    [
        ("tcp/127.0.0.1:7447", True),
        ("tcp/127.3.2.1:0", True),
        ("tls/[::1]:7447", True),
        ("tls/localhost:7447", True),
        ("tcp/LOCALHOST:7447?rel=1", True),
        ("unixsock-stream//tmp/pug.sock", True),
        ("tcp/0.0.0.0:7447", False),
        ("tcp/[::]:0", False),
        ("tcp/192.168.1.20:7447", False),
        ("tls/robot.local:7447", False),  # a name is not known to be loopback
        ("tcp/0.0.0.0:7447#iface=lo", False),  # interface bindings are not taken into account
        ("udp/[fe80::1%eth0]:7447", False),
        ("tcp/127.0.0.1", False),  # no port: not an endpoint we understand
        ("nonsense", False),
    ],
)
def test_which_endpoints_are_loopback(ep: str, loopback: bool) -> None:
    assert is_loopback(ep) is loopback


def test_without_flags_a_process_listens_on_loopback_and_does_not_scout() -> None:
    conf = config_from_args(_parse([]))
    assert _get(conf, "listen/endpoints") == ["tcp/127.0.0.1:0"]
    assert _get(conf, "scouting/multicast/enabled") is False
    assert exposures(conf) == []


def test_insecure_keeps_zenohs_own_defaults() -> None:
    conf = config_from_args(_parse(["--insecure"]))
    assert isinstance(_get(conf, "listen/endpoints"), dict)  # Zenoh's per-mode default, tcp/[::]:0
    assert _get(conf, "scouting/multicast/enabled") is None
    assert exposures(conf)  # what protected mode would have refused


@pytest.mark.parametrize(
    ("argv", "what"),
    [
        (["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting"], "listen on tcp/0.0.0.0:7447"),
        (["--listen", "tcp/127.0.0.1:7447", "--listen", "tcp/[::]:7448", "--no-multicast-scouting"],
         "listen on tcp/[::]:7448"),
        (["--listen", "tcp/127.0.0.1:7447", "--cfg", "scouting/multicast/enabled:true"],
         "scout by multicast"),
    ],
)  # fmt: skip
def test_an_open_listen_or_multicast_is_refused_unless_insecure(argv: list[str], what: str) -> None:
    with pytest.raises(UnprotectedError) as err:
        config_from_args(_parse(argv))
    text = str(err.value)
    assert what in text
    for hint in ("pug secure init", "--config", "tls/", "--insecure", "docs/security.md"):
        assert hint in text
    config_from_args(_parse([*argv, "--insecure"]))  # accepted as asked


def test_a_file_is_checked_like_flags(tmp_path: Path) -> None:
    quiet = tmp_path / "quiet.json5"
    quiet.write_text("{ mode: 'peer' }\n")  # says nothing of listening or scouting: loopback defaults
    conf = config_from_args(_parse(["--config", str(quiet)]))
    assert _get(conf, "listen/endpoints") == ["tcp/127.0.0.1:0"]
    assert _get(conf, "scouting/multicast/enabled") is False
    loud = tmp_path / "loud.json5"
    loud.write_text("{listen: {endpoints: ['tcp/0.0.0.0:7447']}, scouting: {multicast: {enabled: true}}}")
    with pytest.raises(UnprotectedError) as err:
        config_from_args(_parse(["--config", str(loud)]))
    assert "listen on tcp/0.0.0.0:7447 and scout by multicast" in str(err.value)


def test_a_secured_configuration_may_listen_anywhere(tmp_path: Path) -> None:
    profile = init_profile(tmp_path / "secure")
    for role in ("agent", "sim", "log", "tools"):
        args = _parse(["--config", str(profile.config(role)), "--listen", "tls/0.0.0.0:7447"])
        conf = config_from_args(args)
        assert is_secured(conf)
        assert _get(conf, "listen/endpoints") == ["tls/0.0.0.0:7447"]


@pytest.mark.parametrize(
    "change",
    [
        ("transport/link/tls/enable_mtls", "false"),  # TLS, but anyone may link
        ("transport/link/protocols", '["tls", "tcp"]'),  # plain TCP allowed beside it
        ("transport/link/tls/root_ca_certificate", "null"),  # no authority to check peers against
    ],
)
def test_what_is_not_secured(tmp_path: Path, change: tuple[str, str]) -> None:
    profile = init_profile(tmp_path / "secure")
    conf = loopback_config(["tls/0.0.0.0:7447"], [], str(profile.config("agent")))
    assert is_secured(conf)
    conf.insert_json5(*change)
    assert not is_secured(conf)
    with pytest.raises(UnprotectedError):
        protect(conf)


@pytest.mark.parametrize("daemon", [["sim"], ["agent"], ["log", "record", "--out", "unused.mcap"]])
def test_each_daemon_refuses_an_open_listen_with_exit_2(daemon: list[str], tmp_path: Path) -> None:
    argv = [sys.executable, "-m", "pug_agent.cli", *daemon, "--listen", wide(free_tcp_port()),
            "--no-multicast-scouting"]  # fmt: skip
    # a daemon that wrongly starts runs until the bound, and the test fails on the timeout
    proc = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith("error: protected mode: no security configuration")
    assert "--insecure" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "unused.mcap").exists()


def test_with_insecure_the_daemon_starts_on_the_open_listen() -> None:
    port = free_tcp_port()
    argv = ["sim", "--insecure", "--listen", wide(port), "--no-multicast-scouting",
            "--rate", "100", "--max-time", "2"]  # fmt: skip
    token = Topics("R1").alive("sim")
    appeared = threading.Event()
    rc: list[int] = []
    thread = threading.Thread(target=lambda: rc.append(main(argv)), daemon=True)
    thread.start()
    with zenoh.open(loopback_config([], [endpoint(port)])) as session:  # connects once the sim listens
        sub = session.liveliness().declare_subscriber(
            token, lambda s: s.kind == zenoh.SampleKind.PUT and appeared.set(), history=True
        )
        try:
            assert appeared.wait(20.0), "the simulator did not come up on its --insecure listen"
        finally:
            thread.join(20.0)
            sub.undeclare()
    assert rc == [0]
