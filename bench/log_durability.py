"""What a SIGKILLed logger loses, and what `pug log recover` gives back, side by side in one run.

    python bench/log_durability.py [--runs N] [--rate HZ] [--seconds S] [--flush S ...]

For each flush interval and run: a `pug log record` child process on loopback, percepts published to it
at RATE Hz for S seconds (on deadlines), then `kill -9` right after the last one.  The table gives the
messages sent, kept in the cut file (read with the streaming reader), lost, the time between the last
kept message and the kill (the window a crash loses), and the messages the indexed reader
(`mcap.reader.make_reader`, as Foxglove reads) gets before and after `pug log recover`.

Times are wall-clock on this machine; the loss window moves with the flush interval and with where
the kill falls in it, so compare rows of the same run.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import zenoh
from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from pug_agent.logs.read import read_log  # noqa: E402
from pug_agent.logs.recover import recover  # noqa: E402
from pug_agent.transport.codec import PerceptsMsg, encode  # noqa: E402
from pug_agent.transport.session import endpoint, free_tcp_port, loopback_config, wait_matched  # noqa: E402
from pug_agent.transport.topics import Topics  # noqa: E402

T = Topics("R1")
TABLE1 = ROOT / "knowledge" / "robot2d" / "scenes" / "table1.percepts.lisp"


def indexed_count(path: Path) -> int | str:
    try:
        with open(path, "rb") as f:
            return sum(1 for _, c, _ in make_reader(f).iter_messages() if c.topic == T.percepts)
    except Exception as exc:  # the indexed reader refuses a cut file
        return f"refused ({type(exc).__name__})"


def one_run(folder: Path, rate: float, seconds: float, flush: float) -> dict[str, object]:
    from pug_agent.knowledge import read_percepts

    items = PerceptsMsg.of(0, time.time(), read_percepts(TABLE1)).items
    port = free_tcp_port()
    path = folder / f"killed-{flush}.mcap"
    appeared = threading.Event()
    with zenoh.open(loopback_config([endpoint(port)], [])) as session:
        tokens = session.liveliness().declare_subscriber(
            T.alive("log"), lambda s: s.kind == zenoh.SampleKind.PUT and appeared.set()
        )
        argv = [sys.executable, "-m", "pug_agent.cli", "log", "record", "--out", str(path), "--overwrite",
                "--flush", str(flush), "--connect", endpoint(port), "--no-multicast-scouting"]  # fmt: skip
        proc = subprocess.Popen(argv, stderr=subprocess.DEVNULL, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        try:
            if not appeared.wait(30.0):
                raise SystemExit("the logger never appeared")
            pub = session.declare_publisher(T.percepts)
            wait_matched(pub, 10.0)
            sent: list[float] = []
            start = time.monotonic()
            for i in range(int(rate * seconds)):
                threading.Event().wait(max(0.0, start + i / rate - time.monotonic()))
                pub.put(encode(PerceptsMsg(i, time.time(), items)))
                sent.append(time.time())
            proc.send_signal(signal.SIGKILL)
            killed = time.time()
            proc.wait(10.0)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(10.0)
        tokens.undeclare()
    kept = [r for r in read_log(path).records if r.topic == T.percepts]
    before = indexed_count(path)
    recover(path)
    after = indexed_count(path)
    window = killed - sent[len(kept) - 1] if kept else float("nan")
    return {
        "sent": len(sent),
        "kept": len(kept),
        "window_ms": window * 1000,
        "before": before,
        "after": after,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--rate", type=float, default=200.0)
    p.add_argument("--seconds", type=float, default=2.0)
    p.add_argument("--flush", type=float, nargs="+", default=[0.1, 0.05])
    args = p.parse_args()
    print(
        f"SIGKILLed `pug log record`, percepts at {args.rate:g} Hz for {args.seconds:g} s (shared machine)\n"
    )
    print("| flush s | run | sent | kept | lost | loss window ms | make_reader before recover | after |")
    print("|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory(prefix="pug-bench-log-") as d:
        for flush in args.flush:
            for run in range(1, args.runs + 1):
                r = one_run(Path(d), args.rate, args.seconds, flush)
                lost = int(str(r["sent"])) - int(str(r["kept"]))
                print(f"| {flush:g} | {run} | {r['sent']} | {r['kept']} | {lost} | {r['window_ms']:.0f} | "
                      f"{r['before']} | {r['after']} |")  # fmt: skip


if __name__ == "__main__":
    main()
