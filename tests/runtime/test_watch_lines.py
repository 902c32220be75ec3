"""``pug watch`` prints a short line per message, or JSON with ``--json``, and says who is here."""

from __future__ import annotations

import io
import json
import threading
from typing import Any

from pug_agent.runtime.watch import Watcher, format_event, format_trace
from pug_agent.transport import shown
from pug_agent.transport.codec import EventMsg, TraceItem, TraceMsg
from tests.schema_util import validate
from tests.transport.test_codec import PUB

from .feeding import Feeder, start_node

MORE = len(" ... (+999 more)")


def trajectory(steps: int) -> TraceMsg:
    """What the agent publishes on trace/trajectory: the plan, then one item per simulated state."""
    items = [TraceItem("trajectory", "plan", (), {"version": 1.0, "steps": float(steps), "utility": 10.0})]
    items += [
        TraceItem("simulated", "robot", ("R1",), {"step": float(n), "x": n * 0.05, "y": 0.0})
        for n in range(steps)
    ]
    return TraceMsg(0, 1.0, "trajectory", 3, tuple(items), publisher=PUB)


def beliefs(n: int) -> TraceMsg:
    items = tuple(
        TraceItem(
            "belief", "robot-at", ("R1", f"O{i}"), {"distance": 1.5 * i, "veracity": 0.8, "utility": 0.0}
        )
        for i in range(n)
    )
    return TraceMsg(0, 1.0, "beliefs", 9, items, publisher=PUB)


def test_a_trajectory_of_256_states_is_shown_as_its_count() -> None:
    line = format_trace(trajectory(255))
    assert line == "[trajectory 3] trajectory: (plan) version 1 steps 255 utility 10; simulated: 255 items"
    assert len(format_trace(trajectory(255), None)) > 20 * shown.WIDTH  # --full: every state


def test_a_long_message_is_cut_at_an_item_and_says_how_many_it_leaves_out() -> None:
    line = format_trace(beliefs(12))
    assert len(line) <= shown.WIDTH + MORE
    assert line.startswith("[beliefs 9] belief: (robot-at R1 O0) distance 0 veracity 0.8 utility 0, ")
    shown_items = line.count("(robot-at ")
    assert line.endswith(f" ... (+{12 - shown_items} more)") and 0 < shown_items < 12
    full = format_trace(beliefs(12), None)
    assert full.count("(robot-at ") == 12 and "more)" not in full
    assert format_trace(beliefs(2)).count("(robot-at ") == 2  # a short one whole


def test_an_event_s_long_text_is_cut() -> None:
    event = EventMsg(0, 1.0, "note", "agent", "x" * 1000, publisher=PUB)
    assert len(format_event(event)) == shown.WIDTH and format_event(event).endswith("...")
    assert len(format_event(event, None)) > 1000


class Notes(io.StringIO):
    """stderr of the watcher: lines, with an event per line that says so."""

    def __init__(self) -> None:
        super().__init__()
        self.cond = threading.Condition()

    def write(self, text: str) -> int:
        with self.cond:
            n = super().write(text)
            self.cond.notify_all()
            return n

    def wait_for(self, text: str, timeout: float = 20.0) -> bool:
        with self.cond:
            return self.cond.wait_for(lambda: text in self.getvalue(), timeout)


def test_json_lines_and_who_is_here(sessions: Any, robot_kb: Any) -> None:
    agent_session, test_session = sessions
    out, notes = io.StringIO(), Notes()
    watcher = Watcher(test_session, "R1", out, ("beliefs",), False, count=3, as_json=True, note=notes)
    assert notes.getvalue() == "pug watch: no process of R1 here yet: waiting\n"  # not silence
    node = start_node(agent_session, robot_kb)
    feeder = Feeder(test_session)
    try:
        assert notes.wait_for("pug watch: agent of R1 is here\n")
        assert watcher.done.wait(20.0)
        lines = out.getvalue().splitlines()
        assert len(lines) == 3
        for line in lines:
            obj = json.loads(line)
            validate(obj, "cli/watch.json")
            assert obj["key"] == "pug/R1/trace/beliefs" and obj["message"]["schema"] == "pug.trace"
    finally:
        feeder.close()
        node.stop()
    assert notes.wait_for("pug watch: agent of R1 is gone\n")  # its token withdrawn at stop
    watcher.close()


class ClosedPipe(io.StringIO):
    """stdout whose reader went away (``pug watch | head``)."""

    def write(self, text: str) -> int:
        raise BrokenPipeError(32, "Broken pipe")


def test_a_closed_pipe_stops_the_watch(sessions: Any, robot_kb: Any) -> None:
    # the line is printed on Zenoh's thread: the watcher stops and tells its caller, whose main() then
    # ends quietly with 141 (as for every other command's output into a closed pipe)
    agent_session, test_session = sessions
    watcher = Watcher(test_session, "R1", ClosedPipe(), ("beliefs",), False)
    node = start_node(agent_session, robot_kb)
    feeder = Feeder(test_session)
    try:
        assert watcher.done.wait(20.0)
        assert watcher.pipe_closed and watcher.lines == 0
    finally:
        feeder.close()
        node.stop()
        watcher.close()
