"""The secured profile, live: strangers cannot move the robot, the agent role can, and ``pug run --secure``.

``pug sim`` runs as a child process with ``--config DIR/sim.json5`` and a ``tls/`` listen endpoint; the
test's own session holds the tools role.  The strangers send their controls first, one after the other;
then a peer of the agent role sends its own.  The simulator's subscriber takes samples in arrival order,
so once its status counts all of the agent's controls, every control that reached it before them is
counted too: exactly the agent's number means not one stranger's got in.  Waits are on liveliness
tokens, matching subscribers and replies, each with a bound.
"""

from __future__ import annotations

import argparse
import io
import json
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import zenoh

from pug_agent.cli import parse_args
from pug_agent.runtime.children import Child, mesh_flags
from pug_agent.transport.codec import ControlMsg, StatusMsg, WorldMsg, decode, encode, to_wire
from pug_agent.transport.order import new_publisher_id
from pug_agent.transport.security import Profile, init_profile
from pug_agent.transport.session import endpoint, free_tcp_port, wait_matched
from pug_agent.transport.topics import Topics
from pug_sim.run import Runner
from tests.schema_util import validate
from tests.transport.loopback import Collector
from tests.transport.secured import (
    Tokens,
    foreign_certificate,
    plain_tcp,
    role_config,
    tls_without_certificate,
)

from .mesh import PUG

pytestmark = pytest.mark.live

R1 = Topics("R1")
CONTROLS = 20


@dataclass
class SecuredSim:
    profile: Profile
    session: zenoh.Session  # the test's, role tools
    sim_endpoint: str
    world: Collector
    child: Child

    def pose(self) -> tuple[float, float, float]:
        last = self.world.messages(WorldMsg)[-1]
        robot = next(e for e in last.items if e.type == "robot")
        return tuple(float(robot.attributes[k]) for k in ("x", "y", "heading"))  # type: ignore[return-value]


@pytest.fixture
def secured_sim(tmp_path: Path) -> Iterator[SecuredSim]:
    profile = init_profile(tmp_path / "secure")
    own = endpoint(free_tcp_port(), "tls")
    sim_ep = endpoint(free_tcp_port(), "tls")
    with zenoh.open(role_config(profile, "tools", [own], [])) as session:
        tokens = Tokens(session)
        world = Collector(session, R1.world)
        flags = mesh_flags(sim_ep, [own], profile.config("sim"))
        child = Child("sim", [*PUG, "sim", "--rate", "50", *flags], tmp_path / "sim.txt")
        child.start()
        try:
            assert tokens.wait(R1.alive("sim")), f"the simulator did not start:\n{child.tail()}"
            assert world.wait_for(lambda c: bool(c.messages(WorldMsg)))
            yield SecuredSim(profile, session, sim_ep, world, child)
        finally:
            child.stop()


def control_counts(status: StatusMsg) -> dict[str, Any]:
    wire = to_wire(status)["counters"]
    return {"accepted": 0, "rejected": 0, **wire.get(R1.control, {})}


def sim_status(session: zenoh.Session, timeout: float = 3.0) -> StatusMsg | None:
    for reply in session.get(R1.status("sim"), timeout=timeout):
        if reply.ok is not None:
            msg = decode("status", reply.ok.payload.to_bytes())
            assert isinstance(msg, StatusMsg)
            return msg
    return None


def send_controls(session: zenoh.Session, n: int = CONTROLS, matched: bool = True) -> None:
    """``n`` full-speed controls for R1, once a subscriber matches (unless ``matched`` is False)."""
    pub = session.declare_publisher(R1.control, congestion_control=zenoh.CongestionControl.BLOCK)
    pid = new_publisher_id("test")  # each sender its own publisher, its seq from 0
    if matched:
        assert wait_matched(pub, 10.0), "no subscriber of the controls"
    for i in range(n):
        pub.put(encode(ControlMsg(i, time.time(), "R1", {"move-rate": 1.0, "turn-rate": 0.5}, publisher=pid)))


Stranger = Callable[[Profile, Profile, list[str]], zenoh.Config]
STRANGERS: dict[str, tuple[Stranger, bool]] = {  # name: (its configuration, whether it links at all)
    "plain TCP peer": (lambda p, f, c: plain_tcp([c[0].replace("tls/", "tcp/")]), False),
    "TLS peer without a certificate": (lambda p, f, c: tls_without_certificate(p, c), False),
    "agent certificate of another authority": (lambda p, f, c: foreign_certificate(p, f, "agent", c), False),
    "valid tools certificate": (lambda p, f, c: role_config(p, "tools", [], c, own_rules=False), True),
    "valid sim certificate": (lambda p, f, c: role_config(p, "sim", [], c, own_rules=False), True),
}


def test_strangers_cannot_move_the_robot_and_the_agent_role_can(
    secured_sim: SecuredSim, tmp_path: Path
) -> None:
    s = secured_sim
    foreign = init_profile(tmp_path / "foreign")
    start = s.pose()
    for name, (make, links) in STRANGERS.items():
        with zenoh.open(make(s.profile, foreign, [s.sim_endpoint])) as stranger:
            assert bool(list(stranger.info.peers_zid())) is links, name
            send_controls(stranger, matched=links)  # a linked stranger sees the subscriber, then sends
            reached = sim_status(stranger) is not None  # reading is every role's right, not a stranger's
            assert reached is links, name
    status = sim_status(s.session)
    assert status is not None
    assert (control_counts(status)["accepted"], status.values["controls"]) == (0, "timed-out")
    assert s.pose() == start

    # the channel works: a peer of the agent role, with no rules of its own either, moves the robot
    agent_conf = role_config(s.profile, "agent", [], [s.sim_endpoint], own_rules=False)
    with zenoh.open(agent_conf) as agent:
        send_controls(agent)
        counts = control_counts(status)
        deadline = time.monotonic() + 10.0
        while counts["accepted"] + counts["rejected"] < CONTROLS and time.monotonic() < deadline:
            status = sim_status(agent)
            assert status is not None
            counts = control_counts(status)
    assert (counts["accepted"], counts["rejected"]) == (CONTROLS, 0), counts  # the agent's, and no other
    assert s.world.wait_for(lambda c: s.pose()[:2] != start[:2]), "the agent's controls did not move it"


def test_pug_run_secure_reaches_the_target_over_mutual_tls(tmp_path: Path) -> None:
    # in lockstep, so that arriving without collision does not depend on the machine's load
    argv = ["run", "--secure", "--lockstep", "--json", "--out", str(tmp_path), "--timeout", "45"]
    args: argparse.Namespace = parse_args(argv)
    out = io.StringIO()
    runner = Runner(args, out)
    assert runner.run() == 0, out.getvalue()
    result = json.loads(out.getvalue())
    validate(result, "cli/run.json")
    assert result["reached"] is True and result["collisions"] == []
    assert result["control_loop"] is not None  # the agent answered its status over TLS
    assert all(code == 0 for code in result["exit_codes"].values()), result["exit_codes"]
    assert {c.name for c in runner.children} == {"logger", "agent", "sim"}
    role = {"logger": "log", "agent": "agent", "sim": "sim"}
    for child in runner.children:
        argv = child.argv
        assert argv[argv.index("--config") + 1] == str(tmp_path / "secure" / f"{role[child.name]}.json5")
        assert argv[argv.index("--listen") + 1].startswith("tls/127.0.0.1:")
        assert all(argv[i + 1].startswith("tls/") for i, a in enumerate(argv) if a == "--connect")
    # the agent planned with its own planner process, linked over mutual TLS with the planner role's file
    agent_output = (tmp_path / "agent.txt").read_text()
    assert "event planner-up: planner@R1 answers" in agent_output
    assert "by planner@R1" in agent_output and "planning on the agent's threads" not in agent_output
