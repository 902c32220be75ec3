"""The interpreter knows no domain: every fact about robots lives in knowledge/."""

from __future__ import annotations

import re

from .conftest import ROOT

PACKAGE = ROOT / "pug_agent"
# The live system's wire contract is per robot by design (pug/<robot-id>/...); the interpreter is not.
LIVE = {"runtime", "transport", "logs"}  # logs/: the logger's files, named and read per robot
LIVE_FILES = {"logger.py"}
WORDS = re.compile(r"robot|obstacle", re.IGNORECASE)


def test_no_domain_word_in_the_interpreter() -> None:
    checked = 0
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE)
        if rel.parts[0] in LIVE or rel.name in LIVE_FILES:
            continue
        checked += 1
        for n, line in enumerate(path.read_text().splitlines(), 1):
            assert not WORDS.search(line), f"{rel}:{n}: {line.strip()}"
    assert checked >= 15  # the language, the cycle's modules and the planners were all read
