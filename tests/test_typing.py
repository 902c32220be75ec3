"""Typing is checked strictly: mypy warns of an ignore that is not needed, and every ignore says why."""

from __future__ import annotations

import re
import tomllib

from .conftest import ROOT

IGNORE = re.compile(r"#\s*type:\s*ignore(\[[^\]]*\])?(.*)$")


def test_mypy_warns_of_unused_ignores() -> None:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["mypy"]
    assert config["warn_unused_ignores"] is True
    assert set(config["packages"]) == {"pug_agent", "pug_sim"}


def test_every_ignore_names_its_error_and_says_why() -> None:
    bare = []
    for path in sorted([*(ROOT / "pug_agent").rglob("*.py"), *(ROOT / "pug_sim").rglob("*.py")]):
        for number, line in enumerate(path.read_text().splitlines(), 1):
            m = IGNORE.search(line)
            if m and not (m[1] and re.match(r"\s+#\s*\S", m[2])):
                bare.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()}")
    assert bare == []
