"""Child processes on a loopback mesh: started by liveliness token, failed when they exit, stopped by PID
in order (SIGINT, then SIGTERM)."""

from __future__ import annotations

import signal
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from pug_agent.runtime.children import ChildError, Children
from pug_agent.transport.session import endpoint, free_tcp_port, loopback_config

# a child that joins the mesh with the flags it is given, ignores SIGINT, and then says it is alive
STUBBORN = textwrap.dedent(
    """
    import argparse, signal, threading, zenoh
    from pug_agent.transport.session import add_zenoh_args, config_from_args
    p = argparse.ArgumentParser()
    p.add_argument("name")
    add_zenoh_args(p)
    args = p.parse_args()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    with zenoh.open(config_from_args(args)) as s:
        token = s.liveliness().declare_token(f"pug/T/alive/{args.name}")
        threading.Event().wait(60)  # until signalled
    """
)


@pytest.fixture
def children(tmp_path: Path) -> Iterator[Children]:
    own = endpoint(free_tcp_port())
    with zenoh.open(loopback_config([own], [])) as session:
        kids = Children(session, own, tmp_path)
        try:
            yield kids
        finally:
            kids.close()


def test_children_start_on_their_token_and_stop_in_the_order_given(children: Children) -> None:
    for name in ("a", "b"):
        children.start(name, [sys.executable, "-c", STUBBORN, name], f"pug/T/alive/{name}")
    assert children.alive() == {"pug/T/alive/a", "pug/T/alive/b"}
    assert [c.name for c in children] == ["a", "b"]
    b = children.children[1]
    assert "--connect" in b.argv and children.endpoints[1] in b.argv  # b is meshed with a
    codes = children.stop(["b", "a"], timeout=1.0)  # SIGTERM 1 s after SIGINT
    assert list(codes) == ["b", "a"]
    assert codes == {"b": -signal.SIGTERM, "a": -signal.SIGTERM}  # SIGINT ignored, SIGTERM taken
    assert children.exited() is not None and not any(c.alive() for c in children)


def test_a_child_that_exits_before_its_token_has_not_started(children: Children) -> None:
    with pytest.raises(ChildError, match=r"quitter \(pid \d+\) did not start"):
        children.start("quitter", [sys.executable, "-c", "raise SystemExit(4)"], "pug/T/alive/quitter")
    gone = children.exited()
    assert gone is not None and gone.name == "quitter" and gone.returncode == 4
