"""Restarts and reloads of the live system, with the daemons as child processes on loopback.

    python bench/restarts.py [--trials N] [--json]

1. The simulator killed (SIGKILL) past x = 3.5 m on Figure 1 and started again (the world from its
   start): does the robot arrive, how many collisions, how many state cycles the agent spent sending
   zero controls while waiting for a plan made from the new percepts, and how long from the new
   simulator's first percepts to the agent's first control computed from a plan (wall-clock ms).
2. The agent killed past x = 1.0 m and started again: arrival and collisions.
3. Reloads by SIGHUP of an agent driven by Table 1's percepts: good knowledge (one skill's gain
   halved) and bad knowledge (a file cut short), from the signal to the agent's event (ms), and the
   controls computed after the event with the new knowledge.

Times are wall-clock on this machine (two cores, shared); compare rows of the same run.
"""

from __future__ import annotations

import argparse
import json
import shutil
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from pug_agent.knowledge import read_percepts  # noqa: E402
from pug_agent.runtime.children import Child, Children  # noqa: E402
from pug_agent.transport.codec import (  # noqa: E402
    ControlMsg,
    EventMsg,
    PerceptsMsg,
    StatusMsg,
    WorldMsg,
    decode,
    encode,
    to_wire,
)
from pug_agent.transport.session import endpoint, free_tcp_port, loopback_config, wait_matched  # noqa: E402
from pug_agent.transport.topics import Topics  # noqa: E402

T = Topics("R1")
KB = ROOT / "knowledge" / "robot2d"
FIGURE1 = KB / "scenes" / "figure1.world.lisp"
TABLE1 = KB / "scenes" / "table1.percepts.lisp"
PUG = [sys.executable, "-m", "pug_agent.cli"]


class Net:
    """A loopback mesh: the bench's session listens first; children connect to all before them."""

    def __init__(self, out: Path) -> None:
        self.out = out
        out.mkdir(parents=True, exist_ok=True)
        own = endpoint(free_tcp_port())
        self.session = zenoh.open(loopback_config([own], []))
        self.children = Children(self.session, own, out)
        self.cond = threading.Condition()
        self.events: list[tuple[float, EventMsg]] = []
        self.controls: list[tuple[float, ControlMsg]] = []
        self.world: list[WorldMsg] = []
        self.world_at: list[float] = []  # arrival times of the world messages
        s = self.session
        self.subs = [
            s.declare_subscriber(T.events, self._on(self.events, "events")),
            s.declare_subscriber(T.control, self._on(self.controls, "control")),
            s.declare_subscriber(T.world, self._on_world),
        ]

    def _on(self, into: list[Any], kind: str) -> Callable[[zenoh.Sample], None]:
        def on(sample: zenoh.Sample) -> None:
            msg = decode(kind, sample.payload.to_bytes())
            with self.cond:
                into.append((time.monotonic(), msg))
                self.cond.notify_all()

        return on

    def _on_world(self, sample: zenoh.Sample) -> None:
        msg = decode("world", sample.payload.to_bytes())
        assert isinstance(msg, WorldMsg)
        with self.cond:
            self.world.append(msg)
            self.world_at.append(time.monotonic())
            self.cond.notify_all()

    def wait(self, pred: Callable[[], bool], timeout: float) -> bool:
        with self.cond:
            return self.cond.wait_for(pred, timeout)

    def spawn(self, name: str, args: list[str], token: str) -> Child:
        child = self.children.spawn(name, [*PUG, *args])
        if not self.children.started(child, token, 30.0):
            raise RuntimeError(f"{name} did not start:\n{child.tail()}")
        return child

    @property
    def alive(self) -> set[str]:
        return self.children.alive()

    def kinds(self, since: int = 0) -> list[str]:
        return [m.kind for _, m in self.events[since:]]

    def status(self) -> dict[str, Any]:
        for reply in self.session.get(T.status("agent"), timeout=3.0):
            if reply.ok is not None:
                msg = decode("status", reply.ok.payload.to_bytes())
                assert isinstance(msg, StatusMsg)
                return to_wire(msg)
        return {}

    def close(self) -> None:
        self.children.close()
        for s in self.subs:
            s.undeclare()
        self.session.close()


def robot_x(m: WorldMsg) -> float:
    return float(next(e for e in m.items if e.type == "robot").attributes["x"])


def collisions(net: Net) -> int:
    return sum(1 for _, m in net.events if m.kind == "collision")


def arrived(net: Net) -> bool:
    return any(m.kind == "arrival" for _, m in net.events)


def sim_restart(out: Path) -> dict[str, Any]:
    net = Net(out)
    try:
        net.spawn("agent", ["agent"], T.alive("agent"))
        sim = net.spawn("sim", ["sim", "--world", str(FIGURE1)], T.alive("sim"))
        assert net.wait(lambda: any(robot_x(m) > 3.5 for m in net.world), 60.0)
        assert sim.proc is not None
        stale = net.kinds().count("stale-percepts")  # one at the start: no percepts yet
        sim.proc.kill()
        assert net.children.wait(lambda alive: T.alive("sim") not in alive, 10.0)
        assert net.wait(lambda: net.kinds().count("stale-percepts") > stale, 10.0)
        waiting_before = net.status()["values"].get("awaiting_plan_cycles", 0.0)
        n_world, n_controls = len(net.world), len(net.controls)
        net.spawn("sim-again", ["sim", "--world", str(FIGURE1)], T.alive("sim"))
        assert net.wait(lambda: len(net.world) > n_world, 10.0)
        first_percepts = net.world_at[n_world]  # the new simulator's first tick
        ok = net.wait(lambda: arrived(net), 60.0)
        fresh = [t for t, m in net.controls[n_controls:] if m.note == "" and m.percept_seq is not None]
        waiting = net.status()["values"].get("awaiting_plan_cycles", 0.0) - waiting_before
        return {
            "arrived": ok,
            "collisions": collisions(net),
            "awaiting_plan_cycles": waiting,
            "to_first_planned_control_ms": round((fresh[0] - first_percepts) * 1000.0, 1) if fresh else None,
        }
    finally:
        net.close()


def agent_restart(out: Path) -> dict[str, Any]:
    net = Net(out)
    try:
        agent = net.spawn("agent", ["agent"], T.alive("agent"))
        net.spawn("sim", ["sim", "--world", str(FIGURE1)], T.alive("sim"))
        assert net.wait(lambda: any(robot_x(m) > 1.0 for m in net.world), 60.0)
        assert agent.proc is not None
        agent.proc.kill()
        assert net.wait(lambda: "control-timeout" in net.kinds(), 10.0)
        net.spawn("agent-again", ["agent"], T.alive("agent"))
        ok = net.wait(lambda: arrived(net), 60.0)
        return {"arrived": ok, "collisions": collisions(net)}
    finally:
        net.close()


def reloads(out: Path) -> dict[str, Any]:
    kb = out / "kb"
    shutil.copytree(KB, kb)  # creates `out` too
    skills = kb / "skills.lisp"
    net = Net(out)
    pub = net.session.declare_publisher(T.percepts)
    stop = threading.Event()
    percepts = read_percepts(TABLE1)

    def feed() -> None:
        seq = 0
        while not stop.wait(0.02):
            pub.put(encode(PerceptsMsg.of(seq, time.time(), percepts)))
            seq += 1

    feeder = threading.Thread(target=feed, daemon=True)
    try:
        agent = net.spawn("agent", ["agent", str(kb), "--planner", "goals"], T.alive("agent"))
        assert agent.proc is not None and wait_matched(pub)
        feeder.start()
        assert net.wait(lambda: any(m.note == "" for _, m in net.controls), 20.0)
        rows = {}
        for name, edit, kind in (
            ("good", lambda t: t.replace("(* 0.3 $mismatch)", "(* 0.15 $mismatch)"), "knowledge-loaded"),
            ("bad", lambda t: t[: len(t) // 2], "reload-failed"),
        ):
            skills.write_text(edit(skills.read_text()))
            rows[name] = reload_once(net, agent, kind)
        return rows
    finally:
        stop.set()
        if feeder.is_alive():
            feeder.join(2.0)
        pub.undeclare()
        net.close()


def reload_once(net: Net, agent: Child, kind: str) -> dict[str, Any]:
    """SIGHUP the agent and wait for the event ``kind``."""
    assert agent.proc is not None
    since = len(net.events)
    sent = time.monotonic()
    agent.proc.send_signal(signal.SIGHUP)
    assert net.wait(lambda: kind in net.kinds(since), 30.0)
    at, msg = next((t, m) for t, m in net.events[since:] if m.kind == kind)
    row: dict[str, Any] = {"signal_to_event_ms": round((at - sent) * 1000.0, 1)}
    if kind == "knowledge-loaded":
        first_new = int(msg.data["control_seq"]) + 1
        assert net.wait(lambda: any(m.seq >= first_new + 20 for _, m in net.controls), 10.0)
        after = [m for _, m in net.controls if m.seq >= first_new and m.note == ""]
        row["rates_after"] = sorted({round(m.controls["move-rate"], 6) for m in after})
    else:
        row["errors"] = sum(1 for _, m in net.events[since:] if m.kind == "knowledge-error")
    row["alive"] = agent.alive()
    return row


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--no-reload", action="store_true", help="restarts only")
    args = ap.parse_args()
    out = Path(tempfile.mkdtemp(prefix="pug-bench-restarts-"))
    results: dict[str, Any] = {"sim_restart": [], "agent_restart": []}
    for i in range(args.trials):
        results["sim_restart"].append(sim_restart(out / f"sim-{i}"))
        results["agent_restart"].append(agent_restart(out / f"agent-{i}"))
    results["reload"] = {} if args.no_reload else reloads(out / "reload")
    if args.json:
        print(json.dumps(results, indent=2))
        return 0
    print("restart mid-run  trial  arrived  collisions  cycles awaiting a plan  first planned control ms")
    for kind in ("sim_restart", "agent_restart"):
        for i, r in enumerate(results[kind]):
            waiting = r.get("awaiting_plan_cycles", "-")
            first = r.get("to_first_planned_control_ms", "-")
            line = f"{kind:<16} {i:>5}  {r['arrived']!s:>7}  {r['collisions']:>10}"
            print(f"{line}  {waiting!s:>22}  {first!s:>24}")
    if not results["reload"]:
        return 0
    print()
    print("reload by SIGHUP  signal -> event (ms)  agent alive  after")
    for name, r in results["reload"].items():
        after = f"move-rate {r['rates_after']}" if "rates_after" in r else f"{r['errors']} errors reported"
        print(f"{name:<16}  {r['signal_to_event_ms']:>20}  {r['alive']!s:>11}  {after}")
    shutil.rmtree(out, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
