"""A Zenoh session that cannot open (a port in use, a bad port, nothing to connect to, a configuration
file that is not there) is a one-line error and exit 2 in every command that opens one: never a
``zenoh.ZError`` traceback."""

from __future__ import annotations

import socket
from collections.abc import Iterator
from pathlib import Path

import pytest

from pug_agent.cli import main
from pug_agent.transport.session import endpoint, free_tcp_port

# every command that opens a session, with what it needs to get that far
COMMANDS = {
    "agent": ["agent"],
    "sim": ["sim"],
    "log record": ["log", "record", "--out", "{tmp}/x.mcap"],
    "view": ["view", "--port", "0"],
    "router": ["router"],
    "watch": ["watch", "--mode", "peer"],
    "status": ["status", "--mode", "peer"],
    "status --check": ["status", "--mode", "peer", "--check", "agent"],
    "reload": ["reload", "--mode", "peer"],
}


@pytest.fixture
def taken() -> Iterator[str]:
    """An endpoint of loopback another socket listens on."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        yield endpoint(s.getsockname()[1])


def run(argv: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> str:
    """The command's stderr; it must have exited 2 with one line."""
    code = main([a.replace("{tmp}", str(tmp_path)) for a in argv])
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert ".rs:" not in err  # no place in Zenoh's Rust sources
    return lines[0]


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_a_port_in_use(command: str, taken: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    line = run([*COMMANDS[command], "--listen", taken], tmp_path, capsys)
    assert line.startswith(
        f"error: cannot open a Zenoh session (mode {'router' if command == 'router' else 'peer'}"
    )
    assert "Address already in use" in line and "another process listens there" in line


@pytest.mark.parametrize("command", ["agent", "status", "router"])
def test_a_bad_port(command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    line = run([*COMMANDS[command], "--listen", "tcp/127.0.0.1:99999"], tmp_path, capsys)
    assert "invalid port" in line and "a port from 1 to 65535" in line


@pytest.mark.parametrize("command", ["status", "watch", "reload", "sim"])
def test_nothing_to_connect_to(command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    nobody = endpoint(free_tcp_port())
    argv = [*[a for a in COMMANDS[command] if a not in ("--mode", "peer")], "--mode", "client"]
    line = run([*argv, "--connect", nobody], tmp_path, capsys)
    assert f"connect {nobody}): Unable to connect to any of [{nobody}]" in line
    assert "nothing answers there" in line


def test_a_configuration_file_that_is_not_there(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    line = run(["status", "--config", str(tmp_path / "none.json5")], tmp_path, capsys)
    assert line.startswith(f"error: --config {tmp_path / 'none.json5'}: ")


def test_the_tools_default_endpoint_is_named_when_nothing_listens_there(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    # pug status with no flag is a client of tcp/127.0.0.1:7447; if nothing listens there, it says so
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        if probe.connect_ex(("127.0.0.1", 7447)) == 0:
            pytest.skip("a process of this machine listens on 7447")
    line = run(["status"], tmp_path, capsys)
    assert "connect tcp/127.0.0.1:7447" in line and "Unable to connect" in line
