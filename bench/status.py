"""How often ``pug status`` lists every process, and how long it takes, in the README's star layout.

    python bench/status.py [--tries N]

The README's layout runs on loopback (the agent listens; the simulator and the logger connect to it),
and ``pug status`` is asked N times, each a new Zenoh session, three ways:

* ``peer, one query``: what it did before the tools became clients, a peer that sends its query once
  (Zenoh peers do not route for each other: it reaches the others only once gossip has linked it);
* ``peer, census``: a peer that waits on the tokens and asks again until every process has answered;
* ``client, census``: the tools' default now, a client of the agent, which routes for it.

Times are wall-clock on this machine (two cores, shared with other work); compare rows of one run.
"""

from __future__ import annotations

import argparse
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import zenoh

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from pug_agent.runtime.watch import census, query_status, replies  # noqa: E402
from pug_agent.transport.codec import StatusMsg  # noqa: E402
from pug_agent.transport.session import endpoint, free_tcp_port  # noqa: E402

PUG = [sys.executable, "-m", "pug_agent.cli"]
EVERYONE = ["agent", "log", "sim"]


def session(mode: str, hub: str) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", f'"{mode}"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", f'["{hub}"]')
    conf.insert_json5("listen/endpoints", '["tcp/127.0.0.1:0"]' if mode == "peer" else "[]")
    return zenoh.open(conf)


def once(mode: str, hub: str, how: str) -> tuple[list[str], float]:
    start = time.monotonic()
    with session(mode, hub) as s:
        if how == "one query":
            found = [
                m.process for m in replies(s, "pug/R1/status/*", "status", 3.0) if isinstance(m, StatusMsg)
            ]
        else:
            found = [m.process for m in census(s, "R1", 3.0).statuses]
    return sorted(found), time.monotonic() - start


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--tries", type=int, default=20)
    args = p.parse_args()
    hub = endpoint(free_tcp_port())
    folder = Path(tempfile.mkdtemp(prefix="pug-bench-status-"))
    procs = [
        subprocess.Popen([*PUG, *argv], cwd=folder, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        for argv in (
            ["agent", "--listen", hub],
            ["sim", "--connect", hub],
            ["log", "record", "--connect", hub],
        )
    ]
    try:
        with session("peer", hub) as s:  # wait for all three before measuring
            deadline = time.monotonic() + 30
            while sorted(m.process for m in query_status(s, "R1", 1.0)) != EVERYONE:
                assert time.monotonic() < deadline, "the layout did not come up"
        print(f"pug status in the README's star layout, {args.tries} tries each (a new session each)\n")
        print(f"{'how':<18} {'all listed':>10} {'median s':>9} {'max s':>7}")
        for mode, how in (("peer", "one query"), ("peer", "census"), ("client", "census")):
            results = [once(mode, hub, how) for _ in range(args.tries)]
            complete = sum(found == EVERYONE for found, _ in results)
            times = [t for _, t in results]
            label = f"{mode}, {how}"
            median, worst = statistics.median(times), max(times)
            print(f"{label:<18} {complete:>4} of {args.tries:<3} {median:>9.3f} {worst:>7.3f}")
    finally:
        for proc in procs:
            proc.send_signal(signal.SIGINT)
        for proc in procs:
            proc.wait(15)


if __name__ == "__main__":
    main()
