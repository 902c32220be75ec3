"""``pug status`` lists every process in each documented layout, 10 tries out of 10.

Each layout is started as its documentation writes it (the README's star around the agent, the secured
mesh of docs/security.md, the compose file's mesh and the systemd units' mesh with their endpoints moved
to free ports of loopback, and docs/configuration.md's router), with the ports and folders replaced by
the test's.  The test waits for every process's liveliness token as a tool would see it, then runs the
documented ``pug status`` line ten times, each a new session: every time, every process answers.
"""

from __future__ import annotations

import json
import re
import shlex
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml

from pug_agent import cli
from pug_agent.transport.security import init_profile
from pug_agent.transport.session import config_from_args, free_tcp_port, open_session
from tests import routes

from ..conftest import ROOT

PUG = [sys.executable, "-m", "pug_agent.cli"]
TRIES = 10
ROBOT = "R1"


def block(path: Path, after: str) -> list[str]:
    """The shell commands of the first ```sh block after the line ``after`` (continuations joined,
    comments cut), as lists of words."""
    text = path.read_text()
    start = text.index(after)
    body = text[text.index("```sh\n", start) + 6 :]
    body = body[: body.index("```")].replace("\\\n", " ")
    return [shlex.split(line.split("  #")[0]) for line in body.splitlines() if line.strip()]


class Layout:
    """Daemons started from argv lists in a folder of their own, stopped by their PIDs."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.procs: list[tuple[str, subprocess.Popen[bytes]]] = []

    def start(self, argv: list[str]) -> None:
        assert argv[0] == "pug", argv
        name = "-".join(argv[1:3]).replace("/", "_")
        out = (self.folder / f"{name}-{len(self.procs)}.txt").open("wb")
        proc = subprocess.Popen([*PUG, *argv[1:]], cwd=self.folder, stdout=out, stderr=subprocess.STDOUT)
        self.procs.append((name, proc))

    def output(self) -> str:
        return "\n".join(p.read_text(errors="replace")[-2000:] for p in sorted(self.folder.glob("*.txt")))

    def stop(self) -> None:
        for _, proc in reversed(self.procs):
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for _, proc in self.procs:
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(10)


@pytest.fixture
def layout(tmp_path: Path) -> Iterator[Layout]:
    lay = Layout(tmp_path)
    try:
        yield lay
    finally:
        lay.stop()


def listed(status: list[str], capsys: pytest.CaptureFixture[str]) -> list[str]:
    """The processes one ``pug status ... --json`` lists (a new session each time)."""
    capsys.readouterr()
    code = cli.main([*status[1:], "--json"])
    out = capsys.readouterr().out
    assert code == 0, out
    return sorted(m["process"] for m in json.loads(out))


def every_process_listed(
    layout: Layout, status: list[str], expected: set[str], capsys: pytest.CaptureFixture[str]
) -> None:
    """Wait for every process's token, through the endpoint and with the configuration of the status
    line (but as a peer, which waits for a listener that is not up yet), then 10 tries."""
    conf = config_from_args(cli.parse_args([*status[1:], "--mode", "peer"]))
    with open_session(conf) as session:
        for process in sorted(expected):
            try:
                routes.token(session, f"pug/{ROBOT}/alive/{process}")
            except AssertionError:
                pytest.fail(f"no token of {process}:\n{layout.output()}")
    tries = [listed(status, capsys) for _ in range(TRIES)]
    assert tries == [sorted(expected)] * TRIES, layout.output()


def moved(commands: list[list[str]], documented: dict[str, str]) -> list[list[str]]:
    """``commands`` with each documented port moved to a free one (the same one everywhere), and each
    ``documented`` text replaced as given."""
    fresh = {
        port: str(free_tcp_port())
        for argv in commands
        for w in argv
        for port in re.findall(r":(\d{4,5})\b", w)
    }
    out = []
    for argv in commands:
        words = []
        for w in argv:
            w = re.sub(r":(\d{4,5})\b", lambda m: f":{fresh[m[1]]}", w)
            for old, new in documented.items():
                w = w.replace(old, new)
            words.append(w)
        out.append(words)
    return out


# --------------------------------------------------------------------------- the layouts


def test_the_readme_s_star_around_the_agent(layout: Layout, capsys: pytest.CaptureFixture[str]) -> None:
    """As the README writes it: the agent listens, the simulator and the logger connect to it, and the
    tools connect to the agent (Zenoh peers do not route for each other; the agent routes for its
    clients)."""
    commands = moved(block(ROOT / "README.md", "## The live system"), {})
    by_name = {" ".join(argv[:2]): argv for argv in commands}
    for daemon in ("pug agent", "pug sim", "pug log"):
        layout.start(by_name[daemon])
    every_process_listed(layout, by_name["pug status"], {"agent", "sim", "log"}, capsys)
    # the README's watch, as written, shows the agent's messages (and says who is here)
    capsys.readouterr()
    assert cli.main([*by_name["pug watch"][1:], "--count", "3"]) == 0
    out, err = capsys.readouterr()
    assert len(out.splitlines()) == 3 and "agent, log, sim of R1 here" in err


def test_the_secured_mesh_of_docs_security(
    layout: Layout, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    profile = init_profile(tmp_path / "secure")
    documented = block(ROOT / "docs" / "security.md", "for the three processes on one machine")
    commands = moved(documented, {"DIR/": f"{profile.folder}/"})
    daemons, status = commands[:-1], commands[-1]
    assert [argv[1] for argv in daemons] == ["log", "agent", "sim"] and status[1] == "status"
    for argv in daemons:
        layout.start(argv)
    every_process_listed(layout, status, {"agent", "sim", "log"}, capsys)


def _compose_argv(command: list[Any], endpoints: dict[str, str], logs: Path) -> list[str]:
    """A service's command on this machine: endpoints by service name moved to loopback ports, the log
    volume to a folder."""
    out = []
    for w in map(str, command):
        m = re.fullmatch(r"tcp/(\w+|0\.0\.0\.0):7447", w)
        out.append(endpoints[m[1]] if m else w.replace("/logs/", f"{logs}/"))
    return ["pug", *out]


def test_the_compose_file_s_mesh(layout: Layout, capsys: pytest.CaptureFixture[str]) -> None:
    """docker/compose.yaml's services on loopback: each listens on its own port (0.0.0.0:7447 in its
    container) and connects to the others by name; a tool connects to any one of them."""
    compose = yaml.safe_load((ROOT / "docker" / "compose.yaml").read_text())
    services = ("logger", "agent", "sim")
    endpoints = {name: f"tcp/127.0.0.1:{free_tcp_port()}" for name in services}
    for name in services:
        own = {**endpoints, "0.0.0.0": endpoints[name]}
        layout.start(_compose_argv(compose["services"][name]["command"], own, layout.folder))
    for name in services:  # through each one in turn
        status = ["pug", "status", "--robot", ROBOT, "--connect", endpoints[name]]
        every_process_listed(layout, status, {"agent", "sim", "log"}, capsys)


def test_the_systemd_units_mesh(layout: Layout, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """deploy/systemd's units as deploy/README.md documents them, with the secured profile in a folder
    of the test's and the ports moved; the health check line of deploy/README.md lists all three."""
    from tests.deploy.test_systemd import environment, expand, read_unit

    profile = init_profile(tmp_path / "secure")
    moved = {port: free_tcp_port() for port in (7447, 7448, 7449)}
    for name in ("agent", "sim", "log"):
        service = read_unit(ROOT / "deploy" / "systemd" / f"pug-{name}.service")["Service"]
        env = environment(service)
        env["PUG_CONFIG"] = str(profile.config(name))
        env["PUG_LOG_FILE"] = str(tmp_path / "R1.mcap")
        for old, new in moved.items():
            env["PUG_ZENOH_ARGS"] = env["PUG_ZENOH_ARGS"].replace(f":{old}", f":{new}")
        (command,) = service["ExecStart"]
        argv = expand(command, env)
        layout.start(["pug", *argv[1:]])
    tools = str(profile.config("tools"))
    status = ["pug", "status", "--config", tools, "--connect", f"tls/127.0.0.1:{moved[7447]}"]
    every_process_listed(layout, status, {"agent", "sim", "log"}, capsys)


def test_a_router_and_its_clients(layout: Layout, capsys: pytest.CaptureFixture[str]) -> None:
    """docs/configuration.md's router layout, on loopback: no daemon listens; the router links them."""
    documented = block(ROOT / "docs" / "configuration.md", "**A router**")
    router, *daemons, status = moved(documented, {"0.0.0.0": "127.0.0.1", "hub.lan": "127.0.0.1"})
    assert (router[1], status[1]) == ("router", "status")
    layout.start(router)  # first, as documented: a client whose router does not answer exits 2
    every_process_listed(layout, status, {"router"}, capsys)
    for argv in daemons:
        layout.start(argv)
    every_process_listed(layout, status, {"router", "agent", "sim", "log"}, capsys)
