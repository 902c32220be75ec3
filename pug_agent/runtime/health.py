"""``pug status --check PROCESS``: a health check for a container's ``healthcheck:`` or a service unit.

It asks one process's ``pug/<robot>/status/<process>`` queryable, retrying until ``--timeout``, and exits
0 only when the process answers and is healthy: it reports at least one loop, every supervised loop and
handler in its ``health`` is ``ok`` (not failing, stalled, stopped or failed), and no loop is marked
unhealthy by a figure ``healthy`` of 0.  Otherwise it exits 1 with one line on stderr saying why.
With ``--json`` the reply is printed as the one element of a JSON array, whatever the verdict.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

from pug_agent.transport.codec import StatusMsg


def problems(msg: StatusMsg) -> list[str]:
    """What is wrong with the process that sent ``msg`` (``no loops``, ``monitor (failing)``, ...)."""
    if not msg.loops:
        return ["no loops"]
    bad = sorted(name for name, figures in msg.loops.items() if figures.get("healthy", 1) == 0)
    return bad + sorted(f"{name} ({h.state})" for name, h in msg.health.items() if h.state != "ok")


def unhealthy(msg: StatusMsg) -> str | None:
    """Why the process that sent ``msg`` is not healthy, or None if it is."""
    bad = problems(msg)
    if bad == ["no loops"]:
        return f"{msg.process} answers but reports no loops"
    if bad:
        return f"{msg.process}: loop {', '.join(bad)} unhealthy"
    return None


def query_process(session: Any, robot: str, process: str, timeout: float) -> StatusMsg | None:
    """``process``'s status reply, the query retried until one comes or ``timeout`` seconds pass
    (a query sent before the process's queryable is reachable is answered by nobody)."""
    from pug_agent.transport.codec import decode
    from pug_agent.transport.topics import Topics

    key = Topics(robot).status(process)
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        for reply in session.get(key, timeout=left):
            if reply.ok is None:
                continue
            try:
                msg = decode("status", reply.ok.payload.to_bytes(), str(reply.ok.key_expr))
            except Exception as exc:  # a bad reply is shown, not fatal
                print(f"bad status reply: {exc}", file=sys.stderr)
                continue
            if isinstance(msg, StatusMsg):
                return msg
        time.sleep(min(0.1, max(0.0, deadline - time.monotonic())))  # pacing of the retries
    return None


def check(session: Any, args: argparse.Namespace) -> int:
    """The exit status of ``pug status --check`` on an open session."""
    from pug_agent.cli import dump_json
    from pug_agent.transport.codec import to_wire

    msg = query_process(session, args.robot, args.check, args.timeout)
    if msg is None:
        print(f"{args.check} of {args.robot} did not answer within {args.timeout:g} s", file=sys.stderr)
        return 1
    why = unhealthy(msg)
    if args.json:
        dump_json([to_wire(msg)])
    elif why is None:
        loops = f"{len(msg.loops)} loop{'' if len(msg.loops) == 1 else 's'}"
        print(f"{msg.process}: healthy ({loops}, up {msg.uptime:.1f} s)")
    if why is not None:
        print(why, file=sys.stderr)
        return 1
    return 0
