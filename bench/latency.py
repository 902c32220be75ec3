"""Latency of the live system, side by side in one run.

    python bench/latency.py [--quick] [--json]

1. Raw Zenoh round trip between two Python processes on loopback (an echo
   child), with a percept-sized msgpack payload (the Figure 1 percepts as
   ``pug_sim`` sends them): back to back, and paced at 20, 50 and 100 Hz.
2. The agent's reaction time: from a percept's publication to the arrival back
   of the first control computed from it (``percept_seq``), with ``pug agent``
   as a child process.  By default the state step runs at once on each new
   belief state, at most and at least at the state rate (20 Hz): percepts at 20 Hz
   are each answered at once, percepts at 50 Hz wait for the ceiling (the newest
   is used); with ``--state-rate 50`` they are answered at once again.  With
   ``--state-on-deadlines`` a percept waits for the next 20 Hz tick, up to one
   period.  The same table gives the agent's own compute per cycle (belief
   processing plus state processing), and the verdict: reaction against
   1.5 times the raw round trip at the same pacing plus that compute.
   The agent runs as by default: its planning in a planner process it starts.
3. The control loop's period jitter (|period - 50 ms|, median, p99 and the worst): the control
   clock's (the newest control sent on its own deadlines, on a thread of its own) and the reactive
   state loop's (on each new belief state, the rate as ceiling and floor), per suspect, side by side:
   a bare 20 Hz Python loop alone in its process (the machine's floor, at the process's priority and
   at nice -10), the agent with the goal planner (no search) and no percepts, with percepts at
   50 Hz, with Python's collector as it is (``--gc-as-is``), with the control thread at the
   process's priority (``--control-nice 0``), and with the motion planner at its 1 Hz and at 5 Hz in
   the planner process (the default) and at 5 Hz on a thread of the agent's interpreter
   (``--planning threads``).  Each agent gets 2 s of percepts to warm up (its first plan, its
   first traces), then its figures are reset (a status query with ``?reset``) and measured.
4. First control: a new agent (with its motion planner) gets Figure 1's percepts at 50 Hz for the
   first time; from the first sample to its first moving control (the provisional fallback, goal
   <= 100 ms), and to the first control of the searched plan.
5. A fleet: 8 robots (``pug sim`` and ``pug agent --planner-at``) sharing 2 planner services (4
   robots each) through a ``pug router``, live, each robot in Figure 1; the plan latency (request to
   reply, as each agent sees it: ``planner_motion_*`` and ``planner_task_*`` of its status) per service
   and for all.

Times are wall-clock on this machine (two cores); they move with which cores
the processes land on, so compare rows of the same run.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import zenoh

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from pug_agent.transport.codec import ControlMsg, EventMsg, PerceptsMsg, StatusMsg, decode, encode  # noqa: E402
from pug_agent.transport.order import new_publisher_id  # noqa: E402
from pug_agent.transport.session import endpoint, free_tcp_port, loopback_config, wait_matched  # noqa: E402
from pug_agent.transport.topics import Topics  # noqa: E402

PING, PONG = "bench/ping", "bench/pong"
PUBLISHER = new_publisher_id("bench")  # the sensor's id in its percepts' envelope
T = Topics("R1")


def percentile(xs: list[float], q: float) -> float:
    if not xs:
        return math.nan
    s = sorted(xs)
    return s[min(len(s) - 1, max(0, math.ceil(q / 100 * len(s)) - 1))]


def figure1_percepts() -> list[Any]:
    from pug_sim.world import load_world, percepts

    state = load_world(ROOT / "knowledge" / "robot2d" / "scenes" / "figure1.world.lisp")
    return list(percepts(state))


def percept_payload(seq: int, entities: list[Any]) -> bytes:
    return encode(PerceptsMsg.of(seq, time.time(), entities, publisher=PUBLISHER))


# --------------------------------------------------------------------------- raw round trip


def echo(listen: str) -> int:
    """The echo child: every ping comes back as a pong, unchanged."""
    stop = threading.Event()
    with zenoh.open(loopback_config([listen], [])) as s:
        pub = s.declare_publisher(PONG)
        sub = s.declare_subscriber(PING, lambda smp: pub.put(smp.payload.to_bytes()))
        token = s.liveliness().declare_token("bench/alive/echo")
        sys.stdout.write("ready\n")
        sys.stdout.flush()
        sys.stdin.read()  # until the parent closes our stdin
        stop.set()
        token.undeclare()
        sub.undeclare()
    return 0


class Pinger:
    def __init__(self, session: zenoh.Session, body: bytes) -> None:
        self.body = body
        self.sent: dict[int, float] = {}
        self.rtt: list[float] = []
        self.got = threading.Event()
        self.lock = threading.Lock()
        self.pub = session.declare_publisher(PING)
        self.sub = session.declare_subscriber(PONG, self._on)

    def _on(self, smp: zenoh.Sample) -> None:
        now = time.perf_counter()
        (seq,) = struct.unpack_from("<Q", smp.payload.to_bytes())
        with self.lock:
            t = self.sent.pop(seq, None)
            if t is not None:
                self.rtt.append(now - t)
        self.got.set()

    def run(self, n: int, rate: float | None) -> list[float]:
        self.rtt = []
        pace = threading.Event()
        period = 1.0 / rate if rate else 0.0
        next_t = time.perf_counter()
        for seq in range(n):
            if rate:
                next_t += period
                pace.wait(max(0.0, next_t - time.perf_counter()))  # pacing, not synchronisation
            self.got.clear()
            with self.lock:
                self.sent[seq] = time.perf_counter()
            self.pub.put(struct.pack("<Q", seq) + self.body)
            if not rate:
                self.got.wait(1.0)
        self.got.wait(0.5)
        return list(self.rtt)


def raw_round_trips(quick: bool) -> list[dict[str, Any]]:
    body = percept_payload(0, figure1_percepts())
    port = free_tcp_port()
    child = subprocess.Popen(
        [sys.executable, __file__, "--echo", endpoint(port)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    rows = []
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "ready"
        with zenoh.open(loopback_config([], [endpoint(port)])) as s:
            pinger = Pinger(s, body)
            if not wait_matched(pinger.pub):
                raise RuntimeError("the echo process never matched")
            pinger.run(200, None)  # warm up
            seconds = 2.0 if quick else 5.0
            for label, n, rate in [
                ("back to back", 500 if quick else 2000, None),
                ("20 Hz", int(20 * seconds), 20.0),
                ("50 Hz", int(50 * seconds), 50.0),
                ("100 Hz", int(100 * seconds), 100.0),
            ]:
                rtt = pinger.run(n, rate)
                rows.append(row("zenoh round trip, raw", label, rtt, f"{len(body) + 8} B msgpack"))
    finally:
        if child.stdin:
            child.stdin.close()
        child.wait(10)
    return rows


def row(what: str, pacing: str, samples: list[float], note: str = "") -> dict[str, Any]:
    return {
        "measurement": what,
        "pacing": pacing,
        "n": len(samples),
        "median_us": round(percentile(samples, 50) * 1e6, 1),
        "p99_us": round(percentile(samples, 99) * 1e6, 1),
        "note": note,
    }


# --------------------------------------------------------------------------- the agent


class AgentProc:
    """``pug agent`` as a child process connected to this process's session."""

    def __init__(self, session: zenoh.Session, listen: str, extra: list[str]) -> None:
        self.session = session
        self.alive = threading.Event()
        self._tok = session.liveliness().declare_subscriber(
            T.alive("agent"), lambda smp: self.alive.set() if smp.kind == zenoh.SampleKind.PUT else None
        )
        self.proc = subprocess.Popen(
            [
                *(sys.executable, "-m", "pug_agent.cli", "agent", "--log-level", "WARNING"),
                *extra,
                *("--mode", "peer", "--no-multicast-scouting", "--connect", listen),
            ],
            stdin=subprocess.DEVNULL,
        )
        if not self.alive.wait(30.0):
            self.stop()
            raise RuntimeError("pug agent did not start")

    def status(self, reset: bool = False) -> StatusMsg:
        """The agent's status (``reset``: then its loops' figures start afresh)."""
        for reply in self.session.get(T.status("agent") + ("?reset" if reset else ""), timeout=3.0):
            if reply.ok is not None:
                msg = decode("status", reply.ok.payload.to_bytes())
                assert isinstance(msg, StatusMsg)
                return msg
        raise RuntimeError("no status from the agent")

    def stop(self) -> None:
        self._tok.undeclare()
        if self.proc.poll() is None:
            self.proc.terminate()  # this child's PID only
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)


class Reactions:
    def __init__(self, session: zenoh.Session) -> None:
        self.sent: dict[int, float] = {}
        self.reaction: list[float] = []
        self.lock = threading.Lock()
        self.pub = session.declare_publisher(T.percepts)
        self.sub = session.declare_subscriber(T.control, self._on)

    def _on(self, smp: zenoh.Sample) -> None:
        now = time.perf_counter()
        try:
            msg = decode("control", smp.payload.to_bytes())
        except Exception:  # the bench only counts valid controls
            return
        if isinstance(msg, ControlMsg) and msg.percept_seq is not None:
            with self.lock:
                t = self.sent.pop(msg.percept_seq, None)  # the first control from this percept
                if t is not None:
                    self.reaction.append(now - t)

    def run(self, seconds: float, rate: float, entities: list[Any], seq0: int) -> list[float]:
        self.reaction = []
        pace = threading.Event()
        n = int(seconds * rate)
        next_t = time.perf_counter()
        for k in range(n):
            next_t += 1.0 / rate
            pace.wait(max(0.0, next_t - time.perf_counter()))  # pacing the sensor
            payload = percept_payload(seq0 + k, entities)
            with self.lock:
                self.sent[seq0 + k] = time.perf_counter()
            self.pub.put(payload)
        pace.wait(0.2)
        with self.lock:
            self.sent.clear()
            return list(self.reaction)


def agent_rows(quick: bool) -> list[dict[str, Any]]:
    port = free_tcp_port()
    listen = endpoint(port)
    entities = figure1_percepts()
    seconds = 3.0 if quick else 8.0
    rng = random.Random(4)
    rows: list[dict[str, Any]] = []
    with zenoh.open(loopback_config([listen], [])) as s:
        react = Reactions(s)
        seq = 0
        modes = [
            ("default", [], (20.0, 50.0)),
            ("default, --state-rate 50", ["--state-rate", "50"], (50.0,)),
            ("--state-on-deadlines", ["--state-on-deadlines"], (20.0, 50.0)),
        ]
        for mode, extra, rates in modes:
            agent = AgentProc(s, listen, extra)
            try:
                if not wait_matched(react.pub):
                    raise RuntimeError("the agent never subscribed")
                react.run(1.0, 20.0, entities, seq)  # warm up
                seq += 1000
                for rate in rates:
                    note = "percept out -> control back"
                    if "--state-on-deadlines" not in extra:
                        r = react.run(seconds, rate, entities, seq)
                        seq += 10_000
                    else:
                        # percepts wait for the next tick: at 20 Hz the phase between the two clocks stays
                        # fixed for a run, so sample it in chunks of 1 s, each at a random phase
                        note += "; waits for the next tick"
                        r = []
                        for _ in range(int(seconds)):
                            threading.Event().wait(rng.uniform(0.0, 0.05))
                            r += react.run(1.0, rate, entities, seq)
                            seq += 1000
                    rows.append(row(f"agent reaction, {mode}", f"{rate:.0f} Hz", r, note))
                st = agent.status()
                belief = st.loops["belief"].get("step_median_ms", math.nan)
                state = st.loops["state"].get("step_median_ms", math.nan)
                rows.append(
                    {
                        "measurement": f"agent compute per cycle, {mode}",
                        "pacing": "",
                        "n": int(st.loops["state"].get("runs", 0)),
                        "median_us": round((float(belief) + float(state)) * 1000, 1),
                        "p99_us": round(
                            (
                                float(st.loops["belief"].get("step_p99_ms", math.nan))
                                + float(st.loops["state"].get("step_p99_ms", math.nan))
                            )
                            * 1000,
                            1,
                        ),
                        "note": "belief + state step",
                    }
                )
            finally:
                agent.stop()
    return rows


def jitter_rows(quick: bool) -> list[dict[str, Any]]:
    """The control loop's jitter per suspect (section 3): the floor's two rows, then the agent's."""
    port = free_tcp_port()
    listen = endpoint(port)
    entities = figure1_percepts()
    jitter_seconds = 4.0 if quick else 20.0  # per configuration
    out = [floor_row(nice, jitter_seconds) for nice in (0, -10)]
    with zenoh.open(loopback_config([listen], [])) as s:
        react = Reactions(s)
        seq = 0
        for label, extra, rate in JITTER_CONFIGS:
            agent = AgentProc(s, listen, extra)
            try:
                wait_matched(react.pub)
                if rate > 0:  # the percepts go on across the reset: the figures are of the steady state
                    sensor = threading.Thread(
                        target=react.run, args=(WARM_UP + jitter_seconds, rate, entities, seq)
                    )
                    sensor.start()
                    threading.Event().wait(WARM_UP)  # the first plan, the first traces
                    agent.status(reset=True)
                    sensor.join()
                    seq += 100_000
                else:  # no percepts: the state level idles
                    threading.Event().wait(WARM_UP)
                    agent.status(reset=True)
                    threading.Event().wait(jitter_seconds)
                out.append(jitter_row(label, rate, agent.status()))
            finally:
                agent.stop()
    return out


WARM_UP = 2.0  # seconds of percepts before an agent's loop figures are reset and measured
JITTER_CONFIGS: list[tuple[str, list[str], float]] = [  # what the agent runs, percepts' rate (0: none)
    ("goal planner, no percepts", ["--planner", "goals"], 0.0),
    ("goal planner", ["--planner", "goals"], 50.0),
    ("goal planner, --gc-as-is", ["--planner", "goals", "--gc-as-is"], 50.0),
    (
        "goal planner, process priority",
        ["--planner", "goals", "--control-realtime", "0", "--control-nice", "0"],
        50.0,
    ),
    ("motion 1 Hz, planner process", [], 50.0),
    ("motion 5 Hz, planner process", ["--motion-rate", "5"], 50.0),
    ("same, --control-realtime 0", ["--motion-rate", "5", "--control-realtime", "0"], 50.0),
    (
        "same, and --switch-interval 1",
        ["--motion-rate", "5", "--control-realtime", "0", "--switch-interval", "1"],
        50.0,
    ),
    ("motion 5 Hz, agent's threads", ["--motion-rate", "5", "--planning", "threads"], 50.0),
]


def jitter_row(label: str, rate: float, st: StatusMsg) -> dict[str, Any]:
    sl, cl, ml = st.loops["state"], st.loops.get("control", {}), st.loops["motion"]
    busy = float(ml.get("step_median_ms", 0.0)) * float(ml.get("rate_hz") or 0.0) / 1000
    v = st.values
    return {
        "planning": label,
        "percepts_hz": rate,
        "runs": int(cl.get("runs", 0)),
        "control_median_ms": cl.get("jitter_median_ms"),
        "control_p99_ms": cl.get("jitter_p99_ms"),
        "control_max_ms": cl.get("jitter_max_ms"),
        "state_median_ms": sl.get("jitter_median_ms"),
        "state_p99_ms": sl.get("jitter_p99_ms"),
        "state_max_ms": sl.get("jitter_max_ms"),
        "gc_pause_max_ms": v.get("gc_pause_max_ms"),
        "control_nice": v.get("control_nice"),
        "plan_ms_median": ml.get("step_median_ms"),
        "planner_busy": round(busy, 2),
    }


def floor(nice: int, seconds: float) -> int:
    """The floor child: a bare loop on 20 Hz deadlines (its thread at ``nice`` when it may), nothing
    else in the process; prints its jitter figures as JSON."""
    from pug_agent.runtime.control_clock import raise_priority
    from pug_agent.runtime.loops import PeriodicLoop

    got, _ = raise_priority(nice)
    loop = PeriodicLoop("floor", 0.05, lambda: None, threading.Event())
    stats = loop.run(int(seconds / 0.05)).summary()
    print(json.dumps({**stats, "nice": got}))
    return 0


def floor_row(nice: int, seconds: float) -> dict[str, Any]:
    out = subprocess.run(
        [sys.executable, __file__, "--floor", str(nice), "--seconds", f"{seconds:g}"],
        capture_output=True, text=True, timeout=seconds * 3 + 30, check=True,
    )  # fmt: skip
    f = json.loads(out.stdout)
    return {
        "planning": f"bare loop, own process, nice {f['nice']:g}",
        "percepts_hz": 0.0,
        "runs": f["runs"],
        "control_median_ms": f["jitter_median_ms"],
        "control_p99_ms": f["jitter_p99_ms"],
        "control_max_ms": f["jitter_max_ms"],
        "state_median_ms": None,
        "state_p99_ms": None,
        "state_max_ms": None,
        "gc_pause_max_ms": None,
        "control_nice": f["nice"],
        "plan_ms_median": None,
        "planner_busy": 0.0,
    }


# --------------------------------------------------------------------------- first control


class FirstControl:
    """A sensor that starts publishing Figure 1's percepts at 50 Hz to an agent that has seen none, and
    when the first control computed from a plan (note "", not all zero) and the searched plan's first
    control (after the first new plan not by the fallback) come back."""

    def __init__(self, session: zenoh.Session) -> None:
        self.lock = threading.Lock()
        self.first_sent: float | None = None
        self.first_control: float | None = None
        self.searched_at: float | None = None  # the searched plan's new-plan event
        self.searched_control: float | None = None
        self.pub = session.declare_publisher(T.percepts)
        self.subs = [
            session.declare_subscriber(T.control, self._on_control),
            session.declare_subscriber(T.events, self._on_event),
        ]

    def _on_control(self, smp: zenoh.Sample) -> None:
        now = time.perf_counter()
        try:
            msg = decode("control", smp.payload.to_bytes())
        except Exception:  # the bench only counts valid controls
            return
        if not isinstance(msg, ControlMsg) or msg.note or not any(msg.controls.values()):
            return
        with self.lock:
            if self.first_control is None:
                self.first_control = now
            if self.searched_at is not None and self.searched_control is None:
                self.searched_control = now

    def _on_event(self, smp: zenoh.Sample) -> None:
        now = time.perf_counter()
        try:
            msg = decode("events", smp.payload.to_bytes())
        except Exception:  # the bench only counts valid events
            return
        # a searched plan: the motion planner's or the task plan's first segment, not the provisional fallback
        if isinstance(msg, EventMsg) and msg.kind == "new-plan" and "by fallback" not in msg.text:
            with self.lock:
                if self.searched_at is None:
                    self.searched_at = now

    def run(self, entities: list[Any], bound: float = 20.0) -> tuple[float, float]:
        """(first control, searched plan's first control) after the first percepts, in seconds."""
        pace = threading.Event()
        start = next_t = time.perf_counter()
        seq = 0
        while time.perf_counter() - start < bound:
            payload = percept_payload(seq, entities)
            with self.lock:
                if self.first_sent is None:
                    self.first_sent = time.perf_counter()
                done = self.searched_control is not None
            if done:
                break
            self.pub.put(payload)
            seq += 1
            next_t += 0.02
            pace.wait(max(0.0, next_t - time.perf_counter()))  # pacing the sensor: 50 Hz
        with self.lock:
            t0, a, b = self.first_sent, self.first_control, self.searched_control
        if t0 is None or a is None or b is None:
            raise RuntimeError("the agent did not act on its first percepts")
        return a - t0, b - t0

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()
        self.pub.undeclare()


def first_control_rows(quick: bool) -> list[dict[str, Any]]:
    """Each trial a new agent (its first percepts ever): the fallback's first control, and the searched
    plan's."""
    port = free_tcp_port()
    listen = endpoint(port)
    entities = figure1_percepts()
    first, searched = [], []
    with zenoh.open(loopback_config([listen], [])) as s:
        for _ in range(3 if quick else 8):
            probe = FirstControl(s)
            agent = AgentProc(s, listen, [])
            try:
                if not wait_matched(probe.pub):
                    raise RuntimeError("the agent never subscribed")
                a, b = probe.run(entities)
                first.append(a)
                searched.append(b)
            finally:
                agent.stop()
                probe.close()
    note = "a new agent's first percepts -> its first moving control"
    return [
        row("first control (provisional fallback)", "50 Hz", first, note),
        row("first control of the searched plan", "50 Hz", searched, note),
    ]


# --------------------------------------------------------------------------- a fleet


def fleet_rows(quick: bool, robots: int = 8, services: int = 2) -> list[dict[str, Any]]:
    """``robots`` robots sharing ``services`` planner services through a router, live: per service and
    for all, the plan latency as the agents see it (median of the robots' medians, worst robot's p99)."""
    import tempfile

    from pug_agent.runtime.children import Child

    hub = endpoint(free_tcp_port())
    client = ["--mode", "client", "--no-multicast-scouting", "--connect", hub, "--config", ""]
    pug = [sys.executable, "-m", "pug_agent.cli"]
    world = ROOT / "knowledge" / "robot2d" / "scenes" / "figure1.world.lisp"
    seconds = 6.0 if quick else 12.0
    names = [f"R{k + 1}" for k in range(robots)]
    service_of = {r: f"fleet-{k % services + 1}" for k, r in enumerate(names)}
    children: list[Child] = []
    out = Path(tempfile.mkdtemp(prefix="pug-bench-fleet-"))

    def start(name: str, args: list[str]) -> Child:
        child = Child(name, [*pug, *args, "--log-level", "WARNING"], out / f"{name}.txt")
        child.start()
        children.append(child)
        return child

    def status(session: zenoh.Session, robot: str, process: str, bound: float = 30.0) -> StatusMsg:
        deadline = time.monotonic() + bound
        while time.monotonic() < deadline:
            for reply in session.get(Topics(robot).status(process), timeout=2.0):
                if reply.ok is not None:
                    msg = decode("status", reply.ok.payload.to_bytes())
                    assert isinstance(msg, StatusMsg)
                    return msg
            threading.Event().wait(0.1)  # a retry's pacing; the deadline bounds it
        raise RuntimeError(f"no status from {robot}/{process}")

    rows = []
    try:
        start(
            "router",
            ["router", "--robot", "fleet", "--listen", hub, "--no-multicast-scouting", "--config", ""],
        )
        conf = loopback_config([], [hub])
        conf.insert_json5("mode", '"client"')
        conf.insert_json5("listen/endpoints", "[]")
        with open_when_up(conf, 30.0) as s:  # the router listens: its clients may start
            for k in range(services):
                start(f"planner-{k + 1}", ["planner", "--service", f"fleet-{k + 1}", *client])
            for k in range(services):
                status(s, f"fleet-{k + 1}", "planner")
            for r in names:
                start(f"agent-{r}", ["agent", "--robot", r, "--planner-at", service_of[r], *client])
            for r in names:
                status(s, r, "agent")
            for r in names:
                start(
                    f"sim-{r}",
                    ["sim", "--robot", r, "--world", str(world), "--max-time", f"{seconds:g}", *client],
                )
            for c in children:
                if c.name.startswith("sim-") and c.proc is not None:
                    c.proc.wait(seconds * 4 + 30)
            per: dict[str, list[tuple[float, float, float, float, float]]] = {}
            for r in names:
                v = status(s, r, "agent").values
                m50, m99, t50, t99 = (
                    float(v[f"planner_{k}_ms"])
                    for k in ("motion_median", "motion_p99", "task_median", "task_p99")
                )
                per.setdefault(service_of[r], []).append((m50, m99, t50, t99, float(v["planner_answers"])))
            for service, got in [*sorted(per.items()), ("all", [g for v in per.values() for g in v])]:
                rows.append(
                    {
                        "service": service,
                        "robots": len(got),
                        "requests": int(sum(g[4] for g in got)),
                        "motion_median_ms": round(percentile([g[0] for g in got], 50), 1),
                        "motion_p99_ms": round(max(g[1] for g in got), 1),
                        "task_median_ms": round(percentile([g[2] for g in got], 50), 1),
                        "task_p99_ms": round(max(g[3] for g in got), 1),
                    }
                )
    finally:
        for c in reversed(children):
            c.stop(5.0)
    return rows


def open_when_up(conf: zenoh.Config, bound: float) -> zenoh.Session:
    """A client session of a router that is starting: opened as soon as the router listens."""
    deadline = time.monotonic() + bound
    while True:
        try:
            return zenoh.open(conf)
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            threading.Event().wait(0.2)  # a retry's pacing; the deadline bounds it


def print_fleet(rows: list[dict[str, Any]]) -> None:
    head = (
        f"{'fleet: plan latency, service':<30} {'robots':>6} {'requests':>9} {'motion med':>11} "
        f"{'motion p99':>11} {'task med':>11} {'task p99':>11}"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        print(
            f"{r['service']:<30} {r['robots']:>6} {r['requests']:>9} {r['motion_median_ms']:>8.1f} ms "
            f"{r['motion_p99_ms']:>8.1f} ms {r['task_median_ms']:>8.1f} ms {r['task_p99_ms']:>8.1f} ms"
        )
    print(
        "(median: of the robots' medians; p99: the worst robot's p99; request to reply, as the agents see it)"
    )


# --------------------------------------------------------------------------- output


def print_tables(rows: list[dict[str, Any]]) -> None:
    head = f"{'measurement':<44} {'pacing':>12} {'n':>6} {'median':>10} {'p99':>10}  note"
    print(head)
    print("-" * len(head))
    for r in rows:
        med = f"{r['median_us']:.0f} us" if r["median_us"] < 10_000 else f"{r['median_us'] / 1000:.1f} ms"
        p99 = f"{r['p99_us']:.0f} us" if r["p99_us"] < 10_000 else f"{r['p99_us'] / 1000:.1f} ms"
        print(f"{r['measurement']:<44} {r['pacing']:>12} {r['n']:>6} {med:>10} {p99:>10}  {r['note']}")


def print_jitter(jitter: list[dict[str, Any]]) -> None:
    head = (
        f"{'20 Hz loop jitter (ms) while':<38} {'percepts':>8} {'runs':>5} | {'control clock: med':>18} "
        f"{'p99':>6} {'max':>6} | {'state loop: med':>15} {'p99':>6} {'max':>6} | {'gc max':>6} "
        f"{'nice':>4} {'plan ms':>7} {'busy':>5}"
    )
    print(head)
    print("-" * len(head))

    def ms(x: object) -> str:
        return "-" if x is None else f"{float(str(x)):.2f}"

    for j in jitter:
        rate = f"{j['percepts_hz']:.0f} Hz" if j["percepts_hz"] else "none"
        nice = "-" if j["control_nice"] is None else f"{j['control_nice']:.0f}"
        plan = "-" if j["plan_ms_median"] is None else f"{j['plan_ms_median']:.0f}"
        print(
            f"{j['planning']:<38} {rate:>8} {j['runs']:>5} | {ms(j['control_median_ms']):>18} "
            f"{ms(j['control_p99_ms']):>6} {ms(j['control_max_ms']):>6} | {ms(j['state_median_ms']):>15} "
            f"{ms(j['state_p99_ms']):>6} {ms(j['state_max_ms']):>6} | {ms(j['gc_pause_max_ms']):>6} "
            f"{nice:>4} {plan:>7} {j['planner_busy']:>5}"
        )
    print("(the floor's rows: the bare loop's own jitter; the agent's: the control clock, the control loop")
    print(" that sends on time, and the reactive state loop, whose period follows the percepts)")


def print_jitter_verdict(jitter: list[dict[str, Any]]) -> None:
    p99 = [j for j in jitter if j["planning"] == "motion 5 Hz, planner process"]
    if p99:
        ok = float(p99[0]["control_p99_ms"]) < 2.0
        print(f"control loop p99 jitter < 2 ms while motion planning runs at 5 Hz: {'yes' if ok else 'NO'}")


def verdicts(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Each reaction of the reactive state loop against 1.5 x the raw round trip at the same pacing plus
    the agent's compute per cycle in that mode (medians)."""
    raw = {r["pacing"]: r["median_us"] for r in rows if r["measurement"] == "zenoh round trip, raw"}
    out = []
    for r in rows:
        head, _, mode = r["measurement"].partition(", ")
        if head != "agent reaction" or not mode.startswith("default") or r["pacing"] not in raw:
            continue
        compute = next(c["median_us"] for c in rows if c["measurement"] == f"agent compute per cycle, {mode}")
        goal = 1.5 * raw[r["pacing"]] + compute
        met = r["median_us"] <= goal
        out.append(
            {
                "mode": mode,
                "pacing": r["pacing"],
                "reaction_us": r["median_us"],
                "goal_us": round(goal, 1),
                "met": met,
            }
        )
    return out


def print_verdicts(vs: list[dict[str, Any]]) -> None:
    head = f"{'reaction (median) of':<28} {'pacing':>7} {'reaction':>10} {'1.5 raw + compute':>18}  met"
    print(head)
    print("-" * len(head))
    for v in vs:
        print(
            f"{v['mode']:<28} {v['pacing']:>7} {v['reaction_us']:>7.0f} us {v['goal_us']:>15.0f} us  "
            f"{'yes' if v['met'] else 'NO'}"
        )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="fewer samples (for a smoke run)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--echo", metavar="ENDPOINT", help=argparse.SUPPRESS)
    p.add_argument("--floor", type=int, metavar="NICE", help=argparse.SUPPRESS)
    p.add_argument("--seconds", type=float, default=4.0, help=argparse.SUPPRESS)
    p.add_argument("--only", choices=["jitter"], help="only this part (the control loop's jitter, section 3)")
    args = p.parse_args(argv)
    if args.echo:
        return echo(args.echo)
    if args.floor is not None:
        return floor(args.floor, args.seconds)
    if args.only == "jitter":
        jitter = jitter_rows(args.quick)
        if args.json:
            json.dump({"control_loop": jitter}, sys.stdout, indent=2)
            print()
        else:
            print_jitter(jitter)
            print_jitter_verdict(jitter)
        return 0
    rows = raw_round_trips(args.quick)
    rows += agent_rows(args.quick)
    jitter = jitter_rows(args.quick)
    firsts = first_control_rows(args.quick)
    fleet = fleet_rows(args.quick)
    rows += firsts
    vs = verdicts(rows)
    fast = firsts[0]["median_us"] <= 100_000 and firsts[0]["p99_us"] <= 100_000
    if args.json:
        out = {
            "latency": rows,
            "control_loop": jitter,
            "reaction_goal": vs,
            "first_control_within_100ms": fast,
            "fleet": fleet,
        }
        json.dump(out, sys.stdout, indent=2)
        print()
    else:
        print_tables(rows)
        print()
        print_jitter(jitter)
        print()
        print_verdicts(vs)
        print(
            f"first control within 100 ms of the first percepts (median and p99): {'yes' if fast else 'NO'}"
        )
        print_jitter_verdict(jitter)
        print()
        print_fleet(fleet)
    return 0


if __name__ == "__main__":
    sys.exit(main())
