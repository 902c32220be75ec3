"""Live faults with the daemons as separate processes: restarts mid-run, signals, reloads.

Each test starts only the daemons it needs, stops them by PID, and waits on liveliness tokens and
message conditions with bounds.  Marked ``live``.
"""

from __future__ import annotations

import shutil
import signal
from pathlib import Path

import pytest

from pug_agent.transport.codec import ControlMsg, EventMsg, WorldMsg
from pug_agent.transport.topics import Topics
from tests.conftest import ROBOT2D
from tests.transport.loopback import Collector

from .feeding import Feeder
from .mesh import Mesh
from .test_live import FIGURE1, arrived, collisions

pytestmark = pytest.mark.live

R1 = Topics("R1")
AGENT, SIM = R1.alive("agent"), R1.alive("sim")
FULL_RATE = 0.3 * 0.545  # move-to's control on Table 1 with the packaged knowledge


def robot_x(m: WorldMsg) -> float:
    return float(next(e for e in m.items if e.type == "robot").attributes["x"])


def kinds(c: Collector, source: str | None = None) -> list[str]:
    return [m.kind for m in c.messages(EventMsg) if source is None or m.source == source]


def past_the_first_obstacle(c: Collector) -> bool:
    return any(robot_x(m) > 3.5 for m in c.messages(WorldMsg))


# --------------------------------------------------------------------------- restarts


def test_a_simulator_killed_and_restarted_mid_run_the_robot_still_arrives_without_collision(
    mesh: Mesh,
) -> None:
    events = Collector(mesh.session, R1.events)
    world = Collector(mesh.session, R1.world)
    mesh.spawn("agent", ["agent"], wait_for=AGENT)
    sim = mesh.spawn("sim", ["sim", "--world", str(FIGURE1)], wait_for=SIM)
    assert world.wait_for(past_the_first_obstacle, timeout=40.0), "the robot did not get going"
    assert not arrived(events) and sim.proc is not None
    stale = kinds(events, "agent").count("stale-percepts")  # one at the start: no percepts yet
    sim.proc.kill()  # SIGKILL to the simulator's PID only, mid-run
    assert mesh.wait(lambda alive: SIM not in alive, timeout=10.0)
    assert events.wait_for(lambda c: kinds(c, "agent").count("stale-percepts") > stale, timeout=10.0)
    restarted_at = len(events.messages(EventMsg))
    mesh.spawn("sim-again", ["sim", "--world", str(FIGURE1)], wait_for=SIM)  # from the start again
    assert events.wait_for(arrived, timeout=60.0), [m.text for m in events.messages(EventMsg)]
    assert collisions(events) == [], [m.text for m in collisions(events)]
    after = [m for m in events.messages(EventMsg)[restarted_at:] if m.source == "agent"]
    kinds_after = [m.kind for m in after]
    # the old plan dropped; the next plan is one made from the new percepts: at once the provisional
    # fallback (the robot is back at the start, where driving at O3 is safe for a few cycles)
    assert "percepts-restarted" in kinds_after
    i = kinds_after.index("percepts-restarted")
    assert "new-plan" in kinds_after[i:]
    first = after[kinds_after.index("new-plan", i)]
    assert "by fallback (provisional" in first.text, first.text
    status = mesh.status("R1", "agent")
    assert status is not None and status["values"]["percept_restarts"] >= 1.0


def test_an_agent_killed_and_restarted_mid_run_the_robot_still_arrives_without_collision(
    mesh: Mesh,
) -> None:
    events = Collector(mesh.session, R1.events)
    world = Collector(mesh.session, R1.world)
    agent = mesh.spawn("agent", ["agent"], wait_for=AGENT)
    mesh.spawn("sim", ["sim", "--world", str(FIGURE1)], wait_for=SIM)
    # killed on its way to the first obstacle: the new agent plans from where the robot stopped
    # (killed later, the planner's plan from there clips O2 in some runs: killed past x = 1.0, in
    # one run in ten, 0.014 inside it; past 0.5, none in ten. A limit of the planner, not of the
    # restart, as it was before the agent could survive restarts)
    assert world.wait_for(lambda c: any(robot_x(m) > 0.5 for m in c.messages(WorldMsg)), timeout=40.0)
    assert agent.proc is not None
    agent.proc.kill()
    assert events.wait_for(lambda c: "control-timeout" in kinds(c, "sim"), timeout=10.0)
    mesh.spawn("agent-again", ["agent"], wait_for=AGENT)
    assert events.wait_for(arrived, timeout=60.0), [m.text for m in events.messages(EventMsg)]
    assert collisions(events) == [], [m.text for m in collisions(events)]


# --------------------------------------------------------------------------- signals and reloads


def fresh(c: Collector) -> list[ControlMsg]:
    return [m for m in c.messages(ControlMsg) if m.percept_seq is not None and m.note == ""]


def test_sighup_reloads_and_is_never_fatal(mesh: Mesh, tmp_path: Path) -> None:
    kb_dir = tmp_path / "kb"
    shutil.copytree(ROBOT2D, kb_dir)
    skills = kb_dir / "skills.lisp"
    events = Collector(mesh.session, R1.events)
    controls = Collector(mesh.session, R1.control)
    agent = mesh.spawn("agent", ["agent", str(kb_dir), "--planner", "goals"], wait_for=AGENT)
    assert agent.proc is not None
    feeder = Feeder(mesh.session)
    try:
        assert controls.wait_for(lambda c: len(fresh(c)) >= 3, timeout=20.0)
        assert fresh(controls)[-1].controls["move-rate"] == pytest.approx(FULL_RATE)

        def hup_until(kind: str, count: int) -> None:
            agent.proc.send_signal(signal.SIGHUP)  # type: ignore[union-attr]
            assert events.wait_for(lambda c: kinds(c, "agent").count(kind) >= count, timeout=20.0), kinds(
                events
            )

        hup_until("knowledge-unchanged", 1)
        skills.write_text(skills.read_text().replace("(* 0.3 $mismatch)", "(* 0.15 $mismatch)"))
        hup_until("knowledge-loaded", 1)
        loaded = next(m for m in events.messages(EventMsg) if m.kind == "knowledge-loaded")
        first_new = int(loaded.data["control_seq"]) + 1
        assert controls.wait_for(lambda c: any(m.seq >= first_new for m in fresh(c)), timeout=10.0)
        assert all(m.controls["move-rate"] == pytest.approx(FULL_RATE / 2) for m in fresh(controls)
                   if m.seq >= first_new)  # fmt: skip
        skills.write_text("(skills\n  ((move-to ?r ?o)\n")  # cut short
        hup_until("reload-failed", 1)
        errors = [m.text for m in events.messages(EventMsg) if m.kind == "knowledge-error"]
        assert any(t.startswith(f"{skills}:2:3: error:") for t in errors), errors
        for _ in range(20):  # a storm of SIGHUPs: reloads coalesce, none is fatal
            agent.proc.send_signal(signal.SIGHUP)
        assert events.wait_for(lambda c: kinds(c, "agent").count("reload-failed") >= 2, timeout=20.0)
        n = len(fresh(controls))
        assert controls.wait_for(lambda c: len(fresh(c)) >= n + 5, timeout=10.0)  # still controlling
        assert fresh(controls)[-1].controls["move-rate"] == pytest.approx(FULL_RATE / 2)  # the last good
        status = mesh.status("R1", "agent")
        assert status is not None and status["values"]["knowledge_generation"] == 2.0
        assert agent.alive() and AGENT in mesh.alive()
    finally:
        feeder.close()
    agent.proc.send_signal(signal.SIGTERM)
    assert agent.proc.wait(timeout=20) == 0
    assert controls.wait_for(lambda c: c.messages(ControlMsg)[-1].note == "agent-stopping", timeout=5.0)


@pytest.mark.parametrize("sig", [signal.SIGQUIT, signal.SIGUSR1, signal.SIGXCPU], ids=lambda s: s.name)
def test_every_stop_signal_sends_the_final_zero_control(mesh: Mesh, sig: signal.Signals) -> None:
    controls = Collector(mesh.session, R1.control)
    agent = mesh.spawn("agent", ["agent", "--planner", "goals"], wait_for=AGENT)
    assert agent.proc is not None
    feeder = Feeder(mesh.session)
    try:
        assert controls.wait_for(lambda c: any(m.controls.get("move-rate") for m in fresh(c)), timeout=20.0)
        agent.proc.send_signal(sig)
        assert agent.proc.wait(timeout=20) == 0, agent.tail()
    finally:
        feeder.close()
    assert controls.wait_for(lambda c: c.messages(ControlMsg)[-1].note == "agent-stopping", timeout=5.0)
    last = controls.messages(ControlMsg)[-1]
    assert set(last.controls.values()) == {0.0}
    assert mesh.wait(lambda alive: AGENT not in alive, timeout=10.0)
