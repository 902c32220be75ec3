from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
KNOWLEDGE = ROOT / "knowledge"
FIXTURES = Path(__file__).resolve().parent / "fixtures"
ROBOT2D = KNOWLEDGE / "robot2d"
TABLE1 = ROBOT2D / "scenes" / "table1.percepts.lisp"


@pytest.fixture(scope="session")
def robot_kb():  # type: ignore[no-untyped-def]
    from pug_agent.knowledge import load

    return load(ROBOT2D)
