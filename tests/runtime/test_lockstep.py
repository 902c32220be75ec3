"""Lockstep: the simulator and the agent share simulated time, so a seeded run is the same run whatever
the machine's load, sample for sample."""

from __future__ import annotations

import itertools
import math
from collections.abc import Collection
from pathlib import Path

import pytest

from pug_agent.runtime.lockstep import Deadlines
from pug_agent.transport.codec import ControlMsg, EventMsg, WorldMsg
from pug_agent.transport.topics import Topics
from tests.transport.loopback import Collector

from .mesh import Mesh
from .test_live import FIGURE1

R1 = Topics("R1")
SECONDS, RATE = 6.0, 50.0  # simulated: Figure 1 is reached in about 4.5 s
Pose = tuple[float, float, float, float]  # (time, x, y, heading)


# --------------------------------------------------------------------------- the schedule


def runs(d: Deadlines, times: list[float], woken: Collection[float] = ()) -> list[float]:
    out = []
    for t in times:
        if d.due(t, t in woken):
            d.ran(t)
            out.append(t)
    return out


def test_deadlines_on_simulated_time_follow_the_periodic_loop_s_rules() -> None:
    samples = [round(0.02 * k, 10) for k in range(30)]  # 50 Hz samples
    # 10 Hz: the first sample, then the first sample at or past each deadline
    assert runs(Deadlines(0.1), samples) == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4, 0.5])
    # woken at 0.24, no sooner than 0.2 s after the previous run: a woken run starts the deadlines again
    assert runs(Deadlines(1.0, 0.2), samples, {0.1, 0.24}) == pytest.approx([0.0, 0.24])
    # on demand only
    assert runs(Deadlines(math.inf), samples, {0.3}) == [0.3]
    # a 12 Hz level on 50 Hz samples: missed deadlines are skipped, the average rate kept
    got = runs(Deadlines(1 / 12), samples)
    assert len(got) == 7 and all(b - a >= 1 / 12 - 0.02 for a, b in itertools.pairwise(got))


# --------------------------------------------------------------------------- live, in lockstep


def lockstep_run(out: Path, *sim_args: str) -> tuple[list[Pose], list[EventMsg], list[ControlMsg]]:
    """Figure 1 for SECONDS simulated seconds, simulator and agent in lockstep: the robot's pose of
    every world sample, the simulator's events and the agent's controls."""
    out.mkdir()
    mesh = Mesh(out)
    try:
        world = Collector(mesh.session, R1.world)
        events = Collector(mesh.session, R1.events)
        controls = Collector(mesh.session, R1.control)
        mesh.spawn("agent", ["agent", "--lockstep"], wait_for=R1.alive("agent"))
        flags = ["--world", str(FIGURE1), "--rate", f"{RATE:g}", "--max-time", f"{SECONDS:g}", *sim_args]
        sim = mesh.spawn("sim", ["sim", "--lockstep", *flags])
        assert sim.proc is not None and sim.proc.wait(timeout=180) == 0, sim.tail()
        n = round(SECONDS * RATE) + 1  # the start and each tick
        assert world.wait_for(lambda c: len(c.messages(WorldMsg)) >= n), len(world.messages(WorldMsg))
        poses = []
        for m in world.messages(WorldMsg):
            r = next(e for e in m.items if e.type == "robot")
            poses.append((m.time, *(float(r.attributes[k]) for k in ("x", "y", "heading"))))
        # the agent's controls come on a key of their own: the last may still be on their way
        assert controls.wait_for(
            lambda c: sum(m.percept_seq is not None for m in c.messages(ControlMsg)) >= n - 1, 30.0
        ), len(controls.messages(ControlMsg))
        sim_events = [m for m in events.messages(EventMsg) if m.source == "sim"]
        return poses, sim_events, controls.messages(ControlMsg)
    finally:
        mesh.close()


def kinds(events: list[EventMsg]) -> list[str]:
    return [m.kind for m in events]


@pytest.mark.live
@pytest.mark.parametrize("noise", [(), ("--noise", "0.05", "3")], ids=["exact", "noisy"])
def test_two_seeded_lockstep_runs_of_figure1_are_the_same_run(tmp_path: Path, noise: tuple[str, ...]) -> None:
    first, events, controls = lockstep_run(tmp_path / "first", "--seed", "5", *noise)
    again, events_again, _ = lockstep_run(tmp_path / "again", "--seed", "5", *noise)
    assert len(first) == len(again) == round(SECONDS * RATE) + 1
    assert first == again  # sample for sample, to the last bit
    assert "collision" not in kinds(events)
    if not noise:  # (whether a noisy run arrives is the knowledge's matter: here, that it repeats)
        assert "arrival" in kinds(events)
    assert kinds(events) == kinds(events_again)
    assert "control-timeout" not in kinds(events)  # every tick had its answer in time
    # every tick answered: a state cycle's controls, or the previous ones held between two cycles
    answered = [m for m in controls if m.percept_seq is not None]
    assert len(answered) >= len(first) - 1 and {m.note for m in answered} <= {"", "held"}
    assert {m.note for m in answered} == {"", "held"}  # 50 Hz samples, 20 Hz state cycles
