"""A long-lived receiver's memory per new peer, with and without pug's setting (shared memory off).

    python bench/zenoh_memory.py [--peers N] [--quick] [--json]

1. A receiver (a child process, configured as every pug process is, by ``config_from_args``) subscribes
   to ``pug/R1/**``; new peers, one after another, link to it, send large samples one at a time until
   one comes through shared memory (at most 1000), and close. The peers keep Zenoh's defaults, as a
   foreign sensor or tool would. Each row is a fresh receiver: with pug's setting, or with shared memory
   turned back on (``--cfg transport/shared_memory/enabled:true``, Zenoh's default); the peers are new
   sessions of this process, or new processes (as a restarted agent or simulator is); payloads of
   3,000 bytes (under Zenoh's threshold of 3072) and 30,000 bytes (a trajectory trace). Growth is of
   the receiver's VmRSS and VmLck (memory locked by ``mlock``) from after the first peer to after the
   last, per peer; ``shm_files_mapped``: the ``/dev/shm/*.zenoh`` files the receiver maps at the end.
2. What the setting costs: the round trip of a 30,000-byte payload between this process and an echo
   child, both with shared memory on, then both off (median and p99).

Times are wall-clock on this machine (two cores, shared with other work); compare rows of the same run.
"""

from __future__ import annotations

import argparse
import json
import math
import queue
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

from pug_agent.transport.session import (  # noqa: E402
    SHARED_MEMORY,
    add_zenoh_args,
    config_from_args,
    endpoint,
    free_tcp_port,
    loopback_config,
    wait_matched,
)

KEY, PING, PONG = "pug/R1/trace/motion", "bench/ping", "bench/pong"
SAMPLES = 1000  # at most per peer: a sender's pool is made in the background on its first large payload
SHM_ON = f"{SHARED_MEMORY}:true"


# --------------------------------------------------------------------------- the child processes


def receiver(argv: list[str]) -> int:
    """A pug-configured receiver: ``ready``, then one line per sample (size, through shared memory);
    it also echoes ``bench/ping`` on ``bench/pong``."""
    p = argparse.ArgumentParser()
    add_zenoh_args(p)
    with zenoh.open(config_from_args(p.parse_args(argv))) as s:
        pong = s.declare_publisher(PONG)

        def on_sample(sample: zenoh.Sample) -> None:
            shm = getattr(sample.payload, "as_shm", lambda: None)()
            print(len(sample.payload.to_bytes()), shm is not None, flush=True)

        sub = s.declare_subscriber("pug/R1/**", on_sample)
        echo = s.declare_subscriber(PING, lambda smp: pong.put(smp.payload))
        print("ready", flush=True)
        sys.stdin.read()  # until the parent closes our stdin
        sub.undeclare()
        echo.undeclare()
    return 0


def zenoh_defaults(connect: str) -> zenoh.Config:
    """A foreign peer's configuration: Zenoh's defaults (shared memory on), loopback only."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("connect/endpoints", json.dumps([connect]))
    return conf


def sender(connect: str, size: int) -> int:
    """A peer process: ``ready`` once matched, then one sample per line read from stdin, until EOF."""
    with zenoh.open(zenoh_defaults(connect)) as s:
        pub = s.declare_publisher(KEY)
        if not wait_matched(pub, 10.0):
            return 1
        print("ready", flush=True)
        for _ in sys.stdin:
            pub.put(b"z" * size)
        pub.undeclare()
    return 0


# --------------------------------------------------------------------------- the receiver's memory


class Receiver:
    def __init__(self, shm_on: bool) -> None:
        self.endpoint = endpoint(free_tcp_port())
        argv = ["--listen", self.endpoint, "--no-multicast-scouting", *(["--cfg", SHM_ON] if shm_on else [])]
        self.proc = subprocess.Popen(
            [sys.executable, __file__, "--receiver", *argv],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        self.lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._pump, daemon=True).start()
        if self.line() != "ready":
            raise RuntimeError("the receiver did not start")

    def _pump(self) -> None:
        assert self.proc.stdout is not None
        for row in self.proc.stdout:
            self.lines.put(row.strip())

    def line(self) -> str:
        try:
            return self.lines.get(timeout=30.0)
        except queue.Empty:
            raise RuntimeError("the receiver said nothing for 30 s") from None

    def sample(self, size: int) -> bool:
        """Wait for one sample; whether it came through shared memory."""
        got, shm = self.line().split()
        if int(got) != size:
            raise RuntimeError(f"the receiver got {got} bytes, not {size}")
        return shm == "True"

    def status_kib(self, field: str) -> int:
        for row in Path(f"/proc/{self.proc.pid}/status").read_text().splitlines():
            if row.startswith(field + ":"):
                return int(row.split()[1])
        return 0

    def shm_files(self) -> int:
        """How many ``/dev/shm/*.zenoh`` files the receiver maps (its own small ones included)."""
        rows = (m.split() for m in Path(f"/proc/{self.proc.pid}/maps").read_text().splitlines())
        return len({r[5] for r in rows if len(r) >= 6 and r[5].endswith(".zenoh")})

    def close(self) -> None:
        if self.proc.stdin:
            self.proc.stdin.close()
        self.proc.wait(10)


def session_peer(r: Receiver, size: int) -> bool:
    with zenoh.open(zenoh_defaults(r.endpoint)) as s:
        pub = s.declare_publisher(KEY)
        if not wait_matched(pub, 10.0):
            raise RuntimeError("a peer never matched the receiver")
        for _ in range(SAMPLES):
            pub.put(b"z" * size)
            if r.sample(size):
                return True
        pub.undeclare()
    return False


def process_peer(r: Receiver, size: int) -> bool:
    child = subprocess.Popen(
        [sys.executable, __file__, "--sender", r.endpoint, str(size)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert child.stdin is not None and child.stdout is not None
    try:
        if child.stdout.readline().strip() != "ready":
            raise RuntimeError("a peer process never matched the receiver")
        for _ in range(SAMPLES):
            child.stdin.write("\n")
            child.stdin.flush()
            if r.sample(size):
                return True
        return False
    finally:
        child.stdin.close()
        child.wait(10)


def memory_row(shm_on: bool, kind: str, size: int, peers: int) -> dict[str, Any]:
    peer = session_peer if kind == "session" else process_peer
    r = Receiver(shm_on)
    try:
        peer(r, size)  # the first peer pays one-time costs
        rss0, lck0 = r.status_kib("VmRSS"), r.status_kib("VmLck")
        through = sum(peer(r, size) for _ in range(peers))
        rss, lck = r.status_kib("VmRSS"), r.status_kib("VmLck")
        files = r.shm_files()
    finally:
        r.close()
    return {
        "receiver": "Zenoh default (shm on)" if shm_on else "pug (shm off)",
        "new peer": kind,
        "payload_B": size,
        "peers": peers,
        "through_shm": through,
        "rss_kib_per_peer": round((rss - rss0) / peers),
        "locked_kib_per_peer": round((lck - lck0) / peers),
        "shm_files_mapped": files,
    }


# --------------------------------------------------------------------------- what it costs


def percentile(xs: list[float], q: float) -> float:
    if not xs:
        return math.nan
    s = sorted(xs)
    return s[min(len(s) - 1, max(0, math.ceil(q / 100 * len(s)) - 1))]


def round_trips(shm_on: bool, n: int) -> dict[str, Any]:
    r = Receiver(shm_on)
    body = b"z" * 30_000
    got: queue.Queue[float] = queue.Queue()
    try:
        conf = loopback_config([], [r.endpoint])
        if shm_on:
            conf.insert_json5(SHARED_MEMORY, "true")
        with zenoh.open(conf) as s:
            sub = s.declare_subscriber(PONG, lambda smp: got.put(time.perf_counter()))
            pub = s.declare_publisher(PING)
            if not wait_matched(pub, 10.0):
                raise RuntimeError("the echo never matched")
            rtt = []
            for i in range(n + 100):  # the first 100 warm up (and let the sender's pool be made)
                t0 = time.perf_counter()
                pub.put(struct.pack("<Q", i) + body)
                t1 = got.get(timeout=5.0)
                if i >= 100:
                    rtt.append(t1 - t0)
            sub.undeclare()
    finally:
        r.close()
    return {
        "shared memory": "on (both ends)" if shm_on else "off (both ends)",
        "payload_B": len(body) + 8,
        "n": n,
        "median_us": round(percentile(rtt, 50) * 1e6, 1),
        "p99_us": round(percentile(rtt, 99) * 1e6, 1),
    }


# --------------------------------------------------------------------------- output


def table(rows: list[dict[str, Any]]) -> str:
    cols = list(rows[0])
    width = [max(len(c), *(len(str(r[c])) for r in rows)) for c in cols]
    out = ["| " + " | ".join(c.ljust(w) for c, w in zip(cols, width, strict=True)) + " |"]
    out.append("|" + "|".join("-" * (w + 2) for w in width) + "|")
    out += [
        "| " + " | ".join(str(r[c]).ljust(w) for c, w in zip(cols, width, strict=True)) + " |" for r in rows
    ]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--receiver"]:
        return receiver(argv[1:])
    if argv[:1] == ["--sender"]:
        return sender(argv[1], int(argv[2]))
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--peers", type=int, default=5, help="new peers measured per row, after the first (5)")
    p.add_argument("--quick", action="store_true", help="3 peers, 300 round trips")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    peers = 3 if args.quick else args.peers
    memory = [
        memory_row(shm_on, kind, size, peers)
        for kind in ("session", "process")
        for size in (3_000, 30_000)
        for shm_on in (False, True)
    ]
    cost = [round_trips(shm_on, 300 if args.quick else 1000) for shm_on in (True, False)]
    if args.json:
        print(json.dumps({"memory": memory, "round_trip": cost}, indent=2))
        return 0
    import importlib.metadata

    print(
        f"eclipse-zenoh {importlib.metadata.version('eclipse-zenoh')}; the receiver's growth per new peer\n"
    )
    print(table(memory))
    print("\nround trip of a 30 KB payload to an echo child\n")
    print(table(cost))
    return 0


if __name__ == "__main__":
    sys.exit(main())
