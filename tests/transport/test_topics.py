from __future__ import annotations

import pytest

from pug_agent.transport.topics import Topics


def test_key_expressions() -> None:
    t = Topics("R1")
    assert t.percepts == "pug/R1/percepts"
    assert t.control == "pug/R1/control"
    assert t.world == "pug/R1/world"
    assert t.events == "pug/R1/events"
    assert t.trace("beliefs") == "pug/R1/trace/beliefs"
    assert t.status("sim") == "pug/R1/status/sim"
    assert t.alive("agent") == "pug/R1/alive/agent"
    assert t.all == "pug/R1/**"


@pytest.mark.parametrize("bad", ["", "R/1", "R*", "a b", "$R", "-R", "x" * 65])
def test_bad_robot_ids(bad: str) -> None:
    with pytest.raises(ValueError, match="robot id"):
        Topics(bad)


def test_kind_of() -> None:
    t = Topics("R1")
    assert t.kind_of("pug/R1/percepts") == "percepts"
    assert t.kind_of("pug/R1/trace/intentions") == "trace"
    assert t.kind_of("pug/R1/status/agent") == "status"
    assert t.kind_of("pug/R2/percepts") is None
    assert t.kind_of("pug/R1/percepts/extra") is None
    assert t.kind_of("pug/R1/other") is None
