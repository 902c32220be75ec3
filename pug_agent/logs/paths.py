"""Where a new log goes: never onto an old one.

A log is created exclusively (``O_CREAT | O_EXCL``), so two loggers started at the same moment cannot
share a file either.  When the name asked for is taken, the log takes the first free name
``STEM-1.mcap``, ``STEM-2.mcap``, ...: a logger restarted with the same ``--out`` keeps every earlier
run's log.  Only an explicit ``overwrite`` replaces the file of that name.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

MAX_TRIES = 10_000  # STEM-1 ... STEM-9999: beyond, something is wrong with the folder


def default_name(robot: str, now: float | None = None) -> Path:
    """``pug-ROBOT-YYYYmmdd-HHMMSS.mcap`` in the working directory (local time)."""
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(now))
    return Path(f"pug-{robot}-{stamp}.mcap")


def candidates(path: Path) -> Iterator[Path]:
    """``path``, then ``STEM-1.SUFFIX``, ``STEM-2.SUFFIX``, ... in order."""
    yield path
    for n in range(1, MAX_TRIES):
        yield path.with_name(f"{path.stem}-{n}{path.suffix}")


def next_free(path: str | Path) -> Path:
    """The name a new log asked for as ``path`` would get now (the first of :func:`candidates` that
    does not exist).  Only :func:`create` claims it."""
    for p in candidates(Path(path)):
        if not os.path.lexists(p):
            return p
    raise FileExistsError(f"{path} and {MAX_TRIES - 1} numbered names after it all exist")


def create(path: str | Path, overwrite: bool = False) -> tuple[Path, BinaryIO]:
    """Open a new file for writing: ``path`` itself when it is free (or ``overwrite``), else the first
    free numbered name.  Returns the path taken and the open file."""
    path = Path(path)
    if overwrite:
        return path, open(path, "wb")  # the caller closes it
    for p in candidates(path):
        try:
            return p, open(p, "xb")  # exclusive: fails if it exists, even by a race
        except FileExistsError:
            continue
    raise FileExistsError(f"{path} and {MAX_TRIES - 1} numbered names after it all exist")
