"""Where the embedded defaults live: the packaged knowledge and the Figure 1 world.

An installed package carries them under ``pug_agent/data/knowledge/`` (package
data; in the source tree that folder is a symbolic link to the repository's
``knowledge/``, which setuptools follows when it builds a wheel, so there is
one copy to edit).  When the package data is missing (a source checkout whose
link was lost), the repository's ``knowledge/`` beside the package is used.
"""

from __future__ import annotations

from pathlib import Path

from pug_agent.errors import PugError

_PACKAGE = Path(__file__).resolve().parent.parent
CANDIDATES = (_PACKAGE / "data" / "knowledge", _PACKAGE.parent / "knowledge")
FIGURE1 = ("robot2d", "scenes/figure1.world.lisp")


def knowledge_root() -> Path:
    for c in CANDIDATES:
        if c.is_dir():
            return c
    raise PugError(
        "no packaged knowledge found (looked in " + ", ".join(str(c) for c in CANDIDATES) + "); "
        "give knowledge files explicitly"
    )


def knowledge_dir(domain: str = "robot2d") -> Path:
    path = knowledge_root() / domain
    if not path.is_dir():
        raise PugError(f"no packaged knowledge for domain {domain!r} in {knowledge_root()}")
    return path


def figure1_world() -> Path:
    domain, rel = FIGURE1
    path = knowledge_dir(domain) / rel
    if not path.is_file():
        raise PugError(f"the Figure 1 world is missing: {path}")
    return path
