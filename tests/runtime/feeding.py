"""An in-process agent and a percept feeder over loopback Zenoh, for the runtime tests."""

from __future__ import annotations

import threading
import time
from typing import Any

import zenoh

from pug_agent.knowledge import read_percepts
from pug_agent.runtime.agent_node import AgentNode
from pug_agent.skills import Intention, parse_intentions
from pug_agent.transport.codec import PerceptsMsg, encode
from pug_agent.transport.order import new_publisher_id
from pug_agent.transport.session import wait_matched
from pug_agent.transport.topics import Topics
from tests.conftest import TABLE1


def fixed_plan(*_: object, **__: object) -> list[Intention]:
    return parse_intentions("(move-to R1 O3) (turn-to R1 O3)")


class Feeder:
    """Publishes Table 1's percepts at a fixed rate from its own thread until stopped."""

    def __init__(self, session: zenoh.Session, rate: float = 50.0, robot: str = "R1") -> None:
        self.pub = session.declare_publisher(Topics(robot).percepts)
        assert wait_matched(self.pub)
        self.percepts = read_percepts(TABLE1)
        self.rate = rate
        self.stop = threading.Event()
        self.sent: dict[int, float] = {}
        self.extra: list[bytes] = []  # payloads to slip in between valid ones
        self.publisher = new_publisher_id("feeder")
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        seq = 0
        period = 1.0 / self.rate
        next_t = time.monotonic()
        while not self.stop.is_set():
            if self.extra:  # a bad payload takes the place of a good one: it is the newest for a period
                self.pub.put(self.extra.pop(0))
            else:
                self.sent[seq] = time.monotonic()
                msg = PerceptsMsg.of(seq, time.time(), self.percepts, publisher=self.publisher)
                self.pub.put(encode(msg))
                seq += 1
            next_t += period
            self.stop.wait(max(0.0, next_t - time.monotonic()))  # pacing the publisher

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2.0)
        self.pub.undeclare()


def start_node(session: zenoh.Session, robot_kb: Any, **kw: Any) -> AgentNode:
    kw.setdefault("planner", fixed_plan)
    node = AgentNode(robot_kb, "R1", session, **kw)
    node.start()
    return node
