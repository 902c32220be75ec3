"""The motion level publishes each new plan's simulated trajectory (``trace/trajectory``)."""

from __future__ import annotations

from typing import Any

from pug_agent.knowledge import read_percepts
from pug_agent.memory import Entity
from pug_agent.runtime.trace import TRAJECTORY_ITEMS, trajectory_items
from pug_agent.simulation import Trajectory
from pug_agent.transport.codec import MAX_PAYLOAD, TraceItem, TraceMsg, encode
from tests.conftest import TABLE1
from tests.transport.test_codec import PUB

from .scenes import planned


def test_a_new_plan_comes_with_its_predicted_percepts(robot_kb: Any) -> None:
    out, msg = planned(robot_kb, percept_seq=12)
    plans = [t for t in out.traces if t[0] == "plans"]
    assert len(plans) == 1 and msg.level == "trajectory" and msg.cycle == plans[0][1] == 1
    head, *items = msg.items
    assert head.kind == "trajectory"
    assert head.values["version"] == 1.0 and head.values["percept_seq"] == 12.0
    steps = int(head.values["steps"])
    assert 50 < steps < 200  # the robot reaches O3 well within the horizon
    assert {i.kind for i in items} == {"simulated"}
    first = [i for i in items if i.values["step"] == 0.0]
    assert [(i.name, i.args) for i in first] == [(e.type, (e.id,)) for e in read_percepts(TABLE1)]
    assert first[3].values["distance"] == 6.0  # O3, as perceived
    last = max(i.values["step"] for i in items)
    assert last == steps  # the final percepts, after the last step
    o3_last = next(i for i in items if i.values["step"] == last and i.args == ("O3",))
    assert float(o3_last.values["distance"]) < 1.0
    assert len(encode(msg)) < MAX_PAYLOAD // 2


def test_a_long_trajectory_is_thinned_to_fit_one_message() -> None:
    many = [Entity("object", f"O{k}", {"distance": float(k), "angle": 0.0}) for k in range(40)]

    class Step:
        def __init__(self, n: int) -> None:
            self.percepts = many
            self.total = float(n)

    traj = Trajectory((), [Step(n) for n in range(200)], many, None, "horizon")  # type: ignore[arg-type,list-item]
    items = trajectory_items(traj, 3, 0)
    simulated = [i for i in items if i[0] == "simulated"]
    steps = sorted({i[3]["step"] for i in simulated})
    assert len(simulated) <= TRAJECTORY_ITEMS and steps[0] == 0.0 and steps[-1] == 200.0
    msg = TraceMsg(0, 0.0, "trajectory", 3, tuple(TraceItem(*i) for i in items), publisher=PUB)
    assert len(encode(msg)) < MAX_PAYLOAD
