from __future__ import annotations

import os
from pathlib import Path

import pytest

from pug_agent.settings import ENVIRONMENT, SETTINGS_VARIABLE

# The tests, and the processes they start, take no settings from the shell that runs them: no PUG_*
# variable of the settings, no pug.toml (the settings tests give theirs explicitly).
for _variable in ENVIRONMENT:
    os.environ.pop(_variable.name, None)
os.environ[SETTINGS_VARIABLE] = ""

ROOT = Path(__file__).resolve().parent.parent
KNOWLEDGE = ROOT / "knowledge"
FIXTURES = Path(__file__).resolve().parent / "fixtures"
ROBOT2D = KNOWLEDGE / "robot2d"
TABLE1 = ROBOT2D / "scenes" / "table1.percepts.lisp"


@pytest.fixture(scope="session")
def robot_kb():  # type: ignore[no-untyped-def]
    from pug_agent.knowledge import load

    return load(ROBOT2D)
