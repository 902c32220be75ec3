"""A soak of the live system under a schedule of faults, on loopback, with the secured profile.

    python bench/faults.py [--minutes 3] [--seed 0] [--out DIR] [--json]

The logger, the agent and the simulator run as child processes, each with its role's configuration of a
fresh profile (mutual TLS, access control at the receiver).  Missions follow one another: the agent and
the simulator start afresh on Figure 1 and run until the robot arrives at O3 (or a minute passes).
During missions, every few seconds (seeded), the next fault of a fixed rotation is injected:

* ``kill-sim``: SIGKILL to the simulator, a new one started (its world from the start);
* ``kill-agent``: SIGKILL to the agent, a new one started;
* ``fuzz``: 1,000 hostile payloads each on percepts and control, from peers holding the sim and agent
  roles (authorised peers sending garbage: the decode boundary must count and drop them);
* ``flood``: 5,000 replays of the simulator's own percepts (stale: dropped by order), as fast as
  they go;
* ``stranger``: controls from a plain TCP peer (no link at all), from a peer with another authority's
  agent certificate (no link), and from a peer holding the tools role (linked, dropped at the
  simulator's ingress);
* ``reload``: SIGHUP to the agent (its knowledge reloaded, never fatal).

A fault is survived when, within 30 s, every daemon's liveliness token is back and the agent publishes
a control computed from new percepts; for ``stranger`` also when none of its controls reached the
simulator (its control topic saw no new publisher).  The table at the end: faults injected and
survived by kind, missions and arrivals, collisions, messages rejected by reason (summed over every
incarnation of every daemon, each asked for its status before it is stopped or killed), data lost by
the logger (messages it accepted that are not in its file), and each daemon's memory (VmRSS) at its
first and last status.
"""

from __future__ import annotations

import argparse
import itertools
import json
import random
import sys
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from pug_agent.logs.read import read_log  # noqa: E402
from pug_agent.runtime.children import Child, mesh_flags  # noqa: E402
from pug_agent.transport import fuzz  # noqa: E402
from pug_agent.transport.codec import (  # noqa: E402
    ControlMsg,
    EventMsg,
    StatusMsg,
    decode,
    encode,
)
from pug_agent.transport.counters import Counters  # noqa: E402
from pug_agent.transport.order import new_publisher_id  # noqa: E402
from pug_agent.transport.security import Profile, init_profile  # noqa: E402
from pug_agent.transport.session import endpoint, free_tcp_port, loopback_config, wait_matched  # noqa: E402
from pug_agent.transport.topics import Topics  # noqa: E402

T = Topics("R1")
FIGURE1 = ROOT / "knowledge" / "robot2d" / "scenes" / "figure1.world.lisp"
PUG = [sys.executable, "-m", "pug_agent.cli"]
FAULTS = ("kill-sim", "fuzz", "kill-agent", "flood", "stranger", "reload")
RECOVER = 30.0  # seconds a fault has to be got over (an upper bound, not a measurement)
MISSION = 60.0
PROCESS = {"logger": "log", "agent": "agent", "sim": "sim"}


def rss_kb(pid: int | None) -> int | None:
    if pid is None:
        return None
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


class Soak:
    def __init__(self, out: Path, seed: int) -> None:
        self.out = out
        self.rng = random.Random(seed)
        self.profile: Profile = init_profile(out / "secure")
        self.endpoints = [endpoint(free_tcp_port(), "tls")]
        self.session = zenoh.open(self._conf("tools", self.endpoints, []))
        self.cond = threading.Condition()
        self.alive: set[str] = set()
        self.events: list[EventMsg] = []
        self.controls: list[ControlMsg] = []
        self.percepts: list[bytes] = []  # the simulator's own payloads, for the flood of replays
        self.children: dict[str, Child] = {}
        self.incarnations: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()
        self.memory: dict[str, list[int]] = {name: [] for name in PROCESS}
        self.seen = Counters()  # the bench's own decoding of what it listens to (fuzz goes by too)
        s = self.session
        self.subs = [
            s.liveliness().declare_subscriber(T.alive_all, self._on_alive, history=True),
            s.declare_subscriber(T.events, self._on_event),
            s.declare_subscriber(T.control, self._on_control),
            s.declare_subscriber(T.percepts, self._on_percepts),
        ]

    # ------------------------------------------------------------------ plumbing

    def _conf(self, role: str, listen: list[str], connect: list[str]) -> zenoh.Config:
        return loopback_config(listen, connect, str(self.profile.config(role)))

    def _on_alive(self, sample: zenoh.Sample) -> None:
        with self.cond:
            key = str(sample.key_expr)
            (self.alive.add if sample.kind == zenoh.SampleKind.PUT else self.alive.discard)(key)
            self.cond.notify_all()

    def _on_event(self, sample: zenoh.Sample) -> None:
        msg = self.seen.decode("events", str(sample.key_expr), sample.payload.to_bytes())
        if not isinstance(msg, EventMsg):
            return  # a fuzzed payload on the topic: counted by `seen`
        with self.cond:
            self.events.append(msg)
            self.cond.notify_all()

    def _on_control(self, sample: zenoh.Sample) -> None:
        msg = self.seen.decode("control", str(sample.key_expr), sample.payload.to_bytes())
        if not isinstance(msg, ControlMsg):
            return  # a fuzzed payload on the topic: counted by `seen`
        with self.cond:
            self.controls.append(msg)
            self.cond.notify_all()

    def _on_percepts(self, sample: zenoh.Sample) -> None:
        with self.cond:
            if len(self.percepts) < 200:
                self.percepts.append(sample.payload.to_bytes())

    def wait(self, pred: Callable[[], bool], timeout: float) -> bool:
        with self.cond:
            return self.cond.wait_for(pred, timeout)

    def status(self, name: str) -> StatusMsg | None:
        for _ in range(3):
            for reply in self.session.get(T.status(PROCESS[name]), timeout=3.0):
                if reply.ok is not None:
                    msg = decode("status", reply.ok.payload.to_bytes())
                    assert isinstance(msg, StatusMsg)
                    return msg
        return None

    def spawn(self, name: str, args: list[str]) -> Child:
        listen = endpoint(free_tcp_port(), "tls")
        role = PROCESS[name]
        flags = mesh_flags(listen, list(self.endpoints), self.profile.config(role))
        self.incarnations[name] += 1
        child = Child(name, [*PUG, *args, *flags], self.out / f"{name}-{self.incarnations[name]}.txt")
        child.start()
        self.endpoints.append(listen)
        self.children[name] = child
        if not self.wait(lambda: T.alive(role) in self.alive, RECOVER):
            raise RuntimeError(f"{name} did not start:\n{child.tail()}")
        self.sample_memory(name)
        return child

    def sample_memory(self, name: str) -> None:
        kb = rss_kb(self.children[name].pid)
        if kb is not None:
            self.memory[name].append(kb)

    def account(self, name: str) -> None:
        """Add what ``name`` rejected to the totals (before it is stopped or killed)."""
        status = self.status(name)
        if status is None:
            return
        for count in status.counters.values():
            self.rejected.update(count.reasons)
        replaced = status.values.get("percepts_replaced", 0.0)  # the agent reads only the newest sample
        if isinstance(replaced, float) and replaced > 0:
            self.rejected["(replaced unread by a newer sample)"] += int(replaced)
        self.sample_memory(name)

    def stop(self, name: str, kill: bool = False) -> None:
        if name not in self.children:
            return
        self.account(name)
        child = self.children.pop(name)
        if kill and child.proc is not None:
            child.proc.kill()  # SIGKILL to its PID only
            child.proc.wait(10.0)
        child.stop()
        self.wait(lambda: T.alive(PROCESS[name]) not in self.alive, RECOVER)

    def start_agent(self) -> None:
        self.spawn("agent", ["agent"])

    def start_sim(self) -> None:
        self.spawn("sim", ["sim", "--world", str(FIGURE1)])

    # ------------------------------------------------------------------ health

    def healthy(self, since_controls: int) -> bool:
        """Every daemon alive and a control computed from percepts published after ``since_controls``."""

        def ok() -> bool:
            return all(T.alive(p) in self.alive for p in PROCESS.values()) and any(
                m.percept_seq is not None and m.note == "" for m in self.controls[since_controls:]
            )

        return self.wait(ok, RECOVER)

    # ------------------------------------------------------------------ faults

    def inject(self, kind: str) -> bool:
        mark = len(self.controls)
        if kind == "kill-sim":
            self.stop("sim", kill=True)
            self.start_sim()
        elif kind == "kill-agent":
            self.stop("agent", kill=True)
            self.start_agent()
        elif kind == "fuzz":
            self._fuzz()
        elif kind == "flood":
            self._flood()
        elif kind == "stranger":
            return self._stranger() and self.healthy(mark)
        elif kind == "reload":
            agent = self.children["agent"]
            assert agent.proc is not None
            agent.proc.send_signal(1)  # SIGHUP
        return self.healthy(mark)

    def _peer(self, role: str) -> zenoh.Session:
        return zenoh.open(self._conf(role, [], list(self.endpoints)))

    def _fuzz(self) -> None:
        block = zenoh.CongestionControl.BLOCK
        for role, kind, key in (("sim", "percepts", T.percepts), ("agent", "control", T.control)):
            with self._peer(role) as peer:
                pub = peer.declare_publisher(key, congestion_control=block)
                wait_matched(pub, RECOVER)
                for _, payload in itertools.islice(fuzz.payloads(kind, self.rng.randrange(1 << 30)), 1000):
                    pub.put(payload)
                pub.undeclare()

    def _flood(self) -> None:
        with self.cond:
            replays = list(self.percepts)
        if not replays:
            return
        with self._peer("sim") as peer:
            pub = peer.declare_publisher(T.percepts)
            wait_matched(pub, RECOVER)
            for payload in itertools.islice(itertools.cycle(replays), 5000):
                pub.put(payload)
            pub.undeclare()

    def _stranger(self) -> bool:
        """Controls at full speed from three strangers; True when none reached the simulator."""
        before = self.status("sim")
        restarts = before.counters[T.control].restarts if before and T.control in before.counters else 0
        plain = loopback_config([], [e.replace("tls/", "tcp/") for e in self.endpoints])
        foreign = init_profile(self.out / f"foreign-{time.monotonic_ns()}")
        other = loopback_config([], list(self.endpoints), str(foreign.config("agent")))
        other.insert_json5("access_control/enabled", "false")
        tools = self._conf("tools", [], list(self.endpoints))
        tools.insert_json5("access_control/enabled", "false")  # its own rules would not stop it
        for conf in (plain, other, tools):
            with zenoh.open(conf) as peer:
                pub = peer.declare_publisher(T.control)
                wait_matched(pub, 2.0)  # a stranger without a link is never matched
                me = new_publisher_id("stranger")
                for i in range(50):
                    pub.put(encode(ControlMsg(i, time.time(), "R1", {"move-rate": 1.0}, publisher=me)))
                pub.undeclare()
        after = self.status("sim")
        now = after.counters[T.control].restarts if after and T.control in after.counters else 0
        return now == restarts

    # ------------------------------------------------------------------ the soak

    def run(self, seconds: float) -> dict[str, Any]:
        self.spawn("logger", ["log", "record", "--out", str(self.out / "soak.mcap")])
        injected: Counter[str] = Counter()
        survived: Counter[str] = Counter()
        missions = arrivals = 0
        rotation = itertools.cycle(FAULTS)
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            missions += 1
            self.stop("agent")
            self.stop("sim")
            first = len(self.events)
            self.start_agent()
            self.start_sim()
            mission_end = min(end, time.monotonic() + MISSION)

            def arrived(first: int = first) -> bool:
                return any(m.kind == "arrival" for m in self.events[first:])

            while time.monotonic() < mission_end and not arrived():
                pause = self.rng.uniform(2.0, 6.0)
                if self.wait(arrived, pause):
                    break
                kind = next(rotation)
                injected[kind] += 1
                ok = self.inject(kind)
                survived[kind] += ok
                print(f"  mission {missions}: {kind} {'survived' if ok else 'NOT survived'}", file=sys.stderr)
            arrivals += arrived()
        collisions = sum(1 for m in self.events if m.kind == "collision")
        for name in ("agent", "sim"):
            self.stop(name)
        log_status = self.status("logger")
        accepted = {k: c.accepted for k, c in log_status.counters.items()} if log_status else {}
        self.stop("logger")
        kept = Counter(r.topic for r in read_log(self.out / "soak.mcap").records)
        lost = sum(max(0, n - kept.get(topic, 0)) for topic, n in accepted.items())
        return {
            "seconds": seconds,
            "missions": missions,
            "arrivals": arrivals,
            "collisions": collisions,
            "injected": dict(injected),
            "survived": dict(survived),
            "rejected": dict(self.rejected.most_common()),
            "logger_accepted": sum(accepted.values()),
            "logger_lost": lost,
            "memory_kb": {k: (v[0], v[-1]) if v else None for k, v in self.memory.items()},
            "incarnations": dict(self.incarnations),
        }

    def close(self) -> None:
        for name in list(self.children):
            self.children.pop(name).stop()
        for s in self.subs:
            s.undeclare()
        self.session.close()


def print_table(r: dict[str, Any]) -> None:
    print(f"\nsoak of {r['seconds']:.0f} s: {r['missions']} missions, {r['arrivals']} arrivals, "
          f"{r['collisions']} collisions")  # fmt: skip
    print("\n| fault | injected | survived |\n|---|---|---|")
    for kind in FAULTS:
        print(f"| {kind} | {r['injected'].get(kind, 0)} | {r['survived'].get(kind, 0)} |")
    total_i, total_s = sum(r["injected"].values()), sum(r["survived"].values())
    print(f"| all | {total_i} | {total_s} |")
    print("\n| rejected, by reason | messages |\n|---|---|")
    for reason, n in r["rejected"].items():
        print(f"| {reason} | {n} |")
    print(f"\nlogger: {r['logger_accepted']} messages accepted, {r['logger_lost']} of them not in its file")
    print("\n| daemon | incarnations | VmRSS first (KiB) | VmRSS last (KiB) |\n|---|---|---|---|")
    for name, mem in r["memory_kb"].items():
        first, last = mem if mem else ("-", "-")
        print(f"| {name} | {r['incarnations'].get(name, 0)} | {first} | {last} |")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=3.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="where the daemons' outputs and the log go (a temp folder)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    out = Path(args.out or tempfile.mkdtemp(prefix="pug-soak-"))
    out.mkdir(parents=True, exist_ok=True)
    soak = Soak(out, args.seed)
    try:
        result = soak.run(args.minutes * 60.0)
    finally:
        soak.close()
    if args.json:
        print(json.dumps(result))
    else:
        print_table(result)
        print(f"\n(outputs in {out})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
