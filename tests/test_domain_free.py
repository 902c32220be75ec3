"""The interpreter knows no domain: every fact about robots lives in knowledge/.

Three places are views of domains by design and are named here with their reason: the live system's
wire contract is per robot (``pug/<robot-id>/...``), ``pug plot`` draws two-dimensional egocentric
scenes (it reads ``^distance``, ``^angle`` and ``^radius``, and assumes no value of any of them), and
``pug view`` (``pug_agent/view/``) draws the simulator's two-dimensional world in Foxglove (the entity of
type ``robot``, objects with ``^x ^y ^radius`` and a ``^type``).
"""

from __future__ import annotations

import re

from .conftest import ROOT

PACKAGE = ROOT / "pug_agent"
# The live system's wire contract is per robot by design (pug/<robot-id>/...); the interpreter is not.
LIVE = {"runtime", "transport", "logs"}  # logs/: the logger's files, named and read per robot
LIVE_FILES = {"logger.py", "router.py", "settings.py"}  # pug log, pug router, the flags of the live system
VIEWS = {"planning/plot.py"}
VIEW_PACKAGES = {"view"}  # pug view: every module of it draws one domain's world
# names and attributes of the robot domain (knowledge/robot2d and its scenes)
WORDS = re.compile(r"robot|obstacle|radius|heading|move-rate|turn-rate", re.IGNORECASE)
# the robot domain's sizes, as literals: a default radius in code is a fact about one robot
SIZES = re.compile(r"(?<![\w.])0\.(15|4|25)(?![\w.])")


def test_no_domain_word_in_the_interpreter() -> None:
    checked = 0
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE)
        if rel.parts[0] in LIVE or rel.name in LIVE_FILES:
            continue
        checked += 1
        for n, line in enumerate(path.read_text().splitlines(), 1):
            assert not SIZES.search(line), f"{rel}:{n}: {line.strip()}"
            if rel.as_posix() not in VIEWS and rel.parts[0] not in VIEW_PACKAGES:
                assert not WORDS.search(line), f"{rel}:{n}: {line.strip()}"
    assert checked >= 15  # the language, the cycle's modules and the planners were all read
