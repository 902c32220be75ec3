"""What the secured profile costs, side by side in one run.

    python bench/security.py [--quick] [--json]

1. Round trip of a percept-sized msgpack payload between two Python processes on loopback, back to
   back: the pinger puts on ``pug/B/control`` (as the agent would), an echo child puts it back on
   ``pug/B/percepts`` (as the simulator would).  Three links, measured in alternating rounds: plain TCP;
   the secured profile (mutual TLS, the pinger holding the agent role and the echo the sim role, with
   access control on both sides); mutual TLS with access control switched off (what TLS alone costs).
2. ``pug secure init`` (an authority and four role certificates, keys and configurations).

Times are wall-clock on this machine (two cores, shared); compare rows of the same run.
"""

from __future__ import annotations

import argparse
import json
import math
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import zenoh

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from pug_agent.transport.codec import PerceptsMsg, encode  # noqa: E402
from pug_agent.transport.security import init_profile  # noqa: E402
from pug_agent.transport.session import endpoint, free_tcp_port, loopback_config, wait_matched  # noqa: E402

PING, PONG = "pug/B/control", "pug/B/percepts"
LINKS = ("plain TCP", "secured profile", "mutual TLS, no access control")


def percentile(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, max(0, math.ceil(q / 100 * len(s)) - 1))] if s else math.nan


def config(link: str, folder: Path, role: str, listen: list[str], connect: list[str]) -> zenoh.Config:
    if link == "plain TCP":
        return loopback_config(listen, connect)
    conf = loopback_config(listen, connect, str(folder / f"{role}.json5"))
    if link != "secured profile":
        conf.insert_json5("access_control/enabled", "false")
    return conf


def echo(link: str, folder: str, listen: str) -> int:
    """The echo child: every ping comes back, unchanged, until its stdin closes."""
    with zenoh.open(config(link, Path(folder), "sim", [listen], [])) as s:
        pub = s.declare_publisher(PONG)
        s.declare_subscriber(PING, lambda smp: pub.put(smp.payload.to_bytes()))
        s.liveliness().declare_token("pug/B/alive/sim")
        sys.stdout.write("ready\n")
        sys.stdout.flush()
        sys.stdin.read()
    return 0


class Link:
    """The pinger's side of one link to its own echo child."""

    def __init__(self, link: str, folder: Path, body: bytes) -> None:
        proto = "tcp" if link == "plain TCP" else "tls"
        ep = endpoint(free_tcp_port(), proto)
        self.child = subprocess.Popen(
            [sys.executable, __file__, "--echo", link, str(folder), ep],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        assert self.child.stdout is not None and self.child.stdout.readline().strip() == "ready"
        self.session = zenoh.open(config(link, folder, "agent", [], [ep]))
        self.body = body
        self.got = threading.Event()
        self.back: float = 0.0
        self.pub = self.session.declare_publisher(PING)
        self.sub = self.session.declare_subscriber(PONG, self._on)
        if not wait_matched(self.pub, 10.0):
            raise RuntimeError(f"{link}: the echo never matched")

    def _on(self, smp: zenoh.Sample) -> None:
        self.back = time.perf_counter()
        self.got.set()

    def round_trips(self, n: int) -> list[float]:
        out = []
        for seq in range(n):
            self.got.clear()
            sent = time.perf_counter()
            self.pub.put(struct.pack("<Q", seq) + self.body)
            if self.got.wait(2.0):
                out.append(self.back - sent)
        return out

    def close(self) -> None:
        self.session.close()
        if self.child.stdin is not None:
            self.child.stdin.close()
        self.child.wait(10.0)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--json", action="store_true")
    p.add_argument("--echo", nargs=3, metavar=("LINK", "DIR", "ENDPOINT"), help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.echo:
        return echo(*args.echo)
    from pug_sim.world import load_world, percepts

    world = load_world(ROOT / "knowledge" / "robot2d" / "scenes" / "figure1.world.lisp")
    body = encode(PerceptsMsg.of(0, time.time(), list(percepts(world)), publisher="bench-0123456789abcdef"))
    rounds, per_round = (1, 300) if args.quick else (3, 500)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "secure"
        inits = []
        for i in range(3):
            t = time.perf_counter()
            init_profile(folder, force=i > 0)
            inits.append(time.perf_counter() - t)
        links = {name: Link(name, folder, body) for name in LINKS}
        try:
            for link in links.values():
                link.round_trips(200)  # warm up
            rtt: dict[str, list[float]] = {name: [] for name in LINKS}
            for r in range(rounds * len(LINKS)):  # alternating, each first in turn, to spread the noise
                for name in LINKS[r % len(LINKS) :] + LINKS[: r % len(LINKS)]:
                    rtt[name] += links[name].round_trips(per_round)
        finally:
            for link in links.values():
                link.close()
    base = percentile(rtt["plain TCP"], 50)
    rows = [
        {
            "link": name,
            "n": len(xs),
            "median_us": round(percentile(xs, 50) * 1e6, 1),
            "p99_us": round(percentile(xs, 99) * 1e6, 1),
            "median_vs_tcp": round(percentile(xs, 50) / base, 2),
        }
        for name, xs in rtt.items()
    ]
    result = {"payload_bytes": len(body), "round_trips": rows, "secure_init_s": round(min(inits), 3)}
    if args.json:
        json.dump(result, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    print(f"round trip, {len(body)}-byte percepts, back to back, two processes on loopback (shared machine)")
    print(f"  {'link':<32} {'n':>6} {'median us':>10} {'p99 us':>10} {'median / TCP':>13}")
    for r in rows:
        print(
            f"  {r['link']:<32} {r['n']:>6} {r['median_us']:>10} {r['p99_us']:>10} {r['median_vs_tcp']:>13}"
        )
    print(f"pug secure init (CA + 4 roles): {result['secure_init_s'] * 1000:.0f} ms (best of 3)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
