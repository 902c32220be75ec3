"""The agent's knowledge as something that can be replaced while it runs.

:func:`load_knowledge` loads knowledge files and folders into a :class:`Knowledge`: the knowledge
base, the SHA-256 of the files' contents (what ``status`` shows as ``knowledge_sha256``: the same
files give the same hash wherever they are), when it was loaded and its generation (1 for the
knowledge the agent started with, one more for each reload installed).  Loading either succeeds as a
whole or raises the :class:`~pug_agent.errors.PugError` that names every problem.

:class:`FileWatch` is ``--watch``: it polls the files' size and modification time (and which files a
folder holds) and reports a change once it has held still for one poll, so an editor's write in
several steps gives one reload.  Polling, not inotify: it works the same on bind mounts and network
file systems, where change events are not delivered, and a few ``stat`` calls every half second cost
nothing.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from pug_agent.errors import ErrorList, PugError
from pug_agent.knowledge import KnowledgeBase, knowledge_paths, load

PathLike = str | Path
MAX_ERRORS = 100  # errors of one failed reload sent as events (the count of the others follows)
LOAD_ATTEMPTS = 3  # files that change while being loaded are loaded again, this many times at most


@dataclass(frozen=True)
class Knowledge:
    """A loaded knowledge base and what identifies it."""

    kb: KnowledgeBase
    digest: str  # SHA-256 of the files' contents, hex
    loaded_at: float  # UNIX seconds
    generation: int
    files: tuple[str, ...]

    @property
    def short(self) -> str:
        return self.digest[:12]


def content_digest(files: Sequence[Path]) -> str:
    """SHA-256 over the files' contents in order (each prefixed by its length; a missing file by -1)."""
    h = hashlib.sha256()
    for f in files:
        try:
            data = f.read_bytes()
        except OSError:
            h.update(b"-1:")
            continue
        h.update(f"{len(data)}:".encode())
        h.update(data)
    return h.hexdigest()


def describe_kb(kb: KnowledgeBase, paths: Sequence[PathLike], generation: int = 1) -> Knowledge:
    """The :class:`Knowledge` of a knowledge base already loaded from ``paths`` (or, without paths,
    from the files its elements name)."""
    files = knowledge_paths(paths) if paths else [Path(f.path) for f in kb.files]
    return Knowledge(kb, content_digest(files), time.time(), generation, tuple(map(str, files)))


def load_knowledge(paths: Sequence[PathLike], generation: int) -> Knowledge:
    """Load ``paths`` (files and folders); :class:`PugError` naming every problem if they are bad.

    The hash is of the very contents loaded: files that change while they are being read are
    read again (at most :data:`LOAD_ATTEMPTS` times).
    """
    for _ in range(LOAD_ATTEMPTS):
        files = knowledge_paths(paths)
        before = content_digest(files)
        kb = load(paths)
        after = knowledge_paths(paths)
        if after == files and content_digest(after) == before:
            return Knowledge(kb, before, time.time(), generation, tuple(map(str, files)))
    raise PugError(f"the knowledge files kept changing while being loaded ({LOAD_ATTEMPTS} attempts)")


def error_lines(exc: PugError) -> list[str]:
    """Every error of a failed load, one ``FILE:LINE:COL: error: MESSAGE`` line each."""
    errors = exc.errors if isinstance(exc, ErrorList) else [exc]
    return [e.headline() for e in errors]


# --------------------------------------------------------------------------- --watch

Fingerprint = tuple[tuple[str, int, int], ...]


def fingerprint(paths: Sequence[PathLike]) -> Fingerprint:
    """(file, size, mtime in ns) of every knowledge file under ``paths``; (file, -1, -1) if missing."""
    out = []
    for f in knowledge_paths(paths):
        try:
            st = f.stat()
        except OSError:
            out.append((str(f), -1, -1))
            continue
        out.append((str(f), st.st_size, st.st_mtime_ns))
    return tuple(out)


class FileWatch:
    """Polls ``paths``; :meth:`poll` calls ``on_change(reason)`` once per settled change."""

    def __init__(self, paths: Sequence[PathLike], on_change: Callable[[str], None]) -> None:
        self.paths = list(paths)
        self.on_change = on_change
        self.current = fingerprint(self.paths)
        self._pending: Fingerprint | None = None
        self.changes = 0

    def poll(self) -> bool:
        """One look at the files; True when a change was reported."""
        now = fingerprint(self.paths)
        if now == self.current:
            self._pending = None
            return False
        if now != self._pending:  # still changing (or first seen): wait for it to hold still
            self._pending = now
            return False
        changed = _changed(self.current, now)
        self.current, self._pending = now, None
        self.changes += 1
        self.on_change(f"files changed: {changed}")
        return True


def _changed(old: Fingerprint, new: Fingerprint) -> str:
    before = {f: (s, m) for f, s, m in old}
    after = {f: (s, m) for f, s, m in new}
    names = sorted(f for f in before.keys() | after.keys() if before.get(f) != after.get(f))
    shown = ", ".join(Path(f).name for f in names[:5])
    return shown + (f" and {len(names) - 5} more" if len(names) > 5 else "")
