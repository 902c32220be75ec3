"""A long-lived pug process does not grow with each new peer that sends it large samples.

With Zenoh's defaults (shared memory on), the receiver keeps every sending session's 16 MiB pool mapped
and locked for good; pug's sessions turn shared memory off (``pug_defaults``).  The peers here keep
Zenoh's defaults, as a foreign sensor or tool would: only the receiver's configuration is pug's.
"""

from __future__ import annotations

import argparse
import json
import queue
import subprocess
import sys
import textwrap
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import zenoh

from pug_agent.transport.session import (
    SHARED_MEMORY,
    add_zenoh_args,
    config_from_args,
    endpoint,
    free_tcp_port,
    loopback_config,
    wait_matched,
)

# a pug-configured receiver: one line on stdout when ready, then one per sample: its size, and whether it
# came through shared memory
RECEIVER = textwrap.dedent(
    """
    import argparse, sys, threading, zenoh
    from pug_agent.transport.session import add_zenoh_args, config_from_args
    p = argparse.ArgumentParser()
    add_zenoh_args(p)
    with zenoh.open(config_from_args(p.parse_args())) as s:
        def on_sample(sample):
            shm = getattr(sample.payload, "as_shm", lambda: None)()  # before 1.6: no shared memory
            print(len(sample.payload.to_bytes()), shm is not None, flush=True)
        sub = s.declare_subscriber("pug/R1/**", on_sample)
        print("ready", flush=True)
        threading.Event().wait(120)  # until stopped
    """
)
PAYLOAD = 30_000  # a trajectory trace's size; Zenoh's shared memory takes payloads of 3072 bytes and up
WARMUP, PEERS = 1, 3
SAMPLES = 1000  # at most, per peer (see one_peer)
BOUND_KIB = 2048  # per peer; with shared memory on it was 16,400


@dataclass
class Receiver:
    proc: subprocess.Popen[str]
    lines: queue.Queue[str]
    endpoint: str

    def line(self) -> str:
        try:
            return self.lines.get(timeout=15.0)  # an upper bound only: fails a test that would hang
        except queue.Empty:
            raise AssertionError("the receiver said nothing for 15 s") from None

    def status_kib(self, field: str) -> int:
        with open(f"/proc/{self.proc.pid}/status") as f:
            for row in f:
                if row.startswith(field + ":"):
                    return int(row.split()[1])
        raise AssertionError(f"no {field} in /proc/{self.proc.pid}/status")


@pytest.fixture
def receiver() -> Iterator[Receiver]:
    ep = endpoint(free_tcp_port())
    argv = [sys.executable, "-c", RECEIVER, "--listen", ep, "--no-multicast-scouting"]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True)
    lines: queue.Queue[str] = queue.Queue()

    def pump() -> None:
        assert proc.stdout is not None
        for row in proc.stdout:
            lines.put(row.strip())

    threading.Thread(target=pump, daemon=True).start()
    r = Receiver(proc, lines, ep)
    try:
        assert r.line() == "ready"
        yield r
    finally:
        proc.terminate()
        proc.wait(10)


def zenoh_defaults(connect: str) -> zenoh.Config:
    """A foreign peer's configuration: Zenoh's defaults (shared memory on), loopback only."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("connect/endpoints", json.dumps([connect]))
    return conf


def one_peer(r: Receiver) -> int:
    """A new peer session: it links, sends large samples one at a time (each seen to arrive) until one
    comes through shared memory or ``SAMPLES`` have, and closes; 1 if one came through shared memory.

    A sender makes its pool on its first large payload, in the background, and sends by copy meanwhile:
    with shared memory on at the receiver, some ten samples go before one comes through it.
    """
    with zenoh.open(zenoh_defaults(r.endpoint)) as s:
        pub = s.declare_publisher("pug/R1/trace/motion")
        assert wait_matched(pub, 10.0)
        for _ in range(SAMPLES):
            pub.put(b"z" * PAYLOAD)
            size, shm = r.line().split()
            assert size == str(PAYLOAD)
            if shm == "True":
                return 1
        pub.undeclare()
    return 0


def test_every_pug_session_has_shared_memory_off(tmp_path: Path) -> None:
    p = argparse.ArgumentParser()
    add_zenoh_args(p)
    assert json.loads(config_from_args(p.parse_args([])).get_json(SHARED_MEMORY)) is False
    assert json.loads(loopback_config([], []).get_json(SHARED_MEMORY)) is False
    on = tmp_path / "on.json5"
    on.write_text("{transport: {shared_memory: {enabled: true}}}")  # a file's setting is overridden
    assert json.loads(config_from_args(p.parse_args(["--config", str(on)])).get_json(SHARED_MEMORY)) is False
    assert json.loads(loopback_config([], [], str(on)).get_json(SHARED_MEMORY)) is False
    back_on = p.parse_args(["--cfg", f"{SHARED_MEMORY}:true"])  # a flag still wins
    assert json.loads(config_from_args(back_on).get_json(SHARED_MEMORY)) is True


def test_new_peers_with_large_samples_leave_a_pug_receiver_s_memory_bounded(receiver: Receiver) -> None:
    for _ in range(WARMUP):  # the first peer pays one-time costs (buffers, Zenoh's lazy state)
        one_peer(receiver)
    rss0, locked0 = receiver.status_kib("VmRSS"), receiver.status_kib("VmLck")
    through_shm = sum(one_peer(receiver) for _ in range(PEERS))
    rss, locked = receiver.status_kib("VmRSS"), receiver.status_kib("VmLck")
    per_peer = (rss - rss0) / PEERS
    assert per_peer < BOUND_KIB, (
        f"the receiver grew by {per_peer:.0f} KiB per new peer (VmRSS {rss0} -> {rss} KiB, locked in "
        f"memory {locked0} -> {locked} KiB; {through_shm} of {PEERS} peers sent through shared memory)"
    )
    assert through_shm == 0
