"""Knowledge as a replaceable thing: its hash, loading with every error, and watching its files."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from pug_agent.errors import PugError
from pug_agent.runtime.reload import (
    FileWatch,
    content_digest,
    describe_kb,
    error_lines,
    fingerprint,
    load_knowledge,
)
from tests.conftest import ROBOT2D


@pytest.fixture
def kb_dir(tmp_path: Path) -> Path:
    d = tmp_path / "kb"
    shutil.copytree(ROBOT2D, d)
    return d


def test_the_hash_is_of_the_contents_wherever_the_files_are(kb_dir: Path, tmp_path: Path) -> None:
    here = load_knowledge([kb_dir], 1)
    elsewhere = tmp_path / "elsewhere"
    shutil.copytree(kb_dir, elsewhere)
    there = load_knowledge([elsewhere], 2)
    assert here.digest == there.digest and len(here.digest) == 64
    assert (here.generation, there.generation) == (1, 2)
    assert len(here.files) == 5  # the scenes' data files are not knowledge
    assert describe_kb(here.kb, [kb_dir]).digest == here.digest
    (elsewhere / "skills.lisp").write_text((kb_dir / "skills.lisp").read_text() + "\n")
    assert load_knowledge([elsewhere], 3).digest != here.digest


def test_content_digest_tells_a_missing_file_from_an_empty_one(tmp_path: Path) -> None:
    empty = tmp_path / "a.lisp"
    empty.write_text("")
    assert content_digest([empty]) != content_digest([tmp_path / "missing.lisp"])


def test_bad_knowledge_raises_with_every_error_located(kb_dir: Path) -> None:
    (kb_dir / "skills.lisp").write_text((kb_dir / "skills.lisp").read_text().replace("(* 0.3", "(frob 0.3"))
    (kb_dir / "extra.lisp").write_text("(concepts\n  ((broken ^id ?x)\n")
    with pytest.raises(PugError) as info:
        load_knowledge([kb_dir], 2)
    lines = error_lines(info.value)
    assert len(lines) == 2, lines
    assert lines[0].startswith(f"{kb_dir / 'extra.lisp'}:2:3: error:")
    assert lines[1].startswith(f"{kb_dir / 'skills.lisp'}:") and "frob" in lines[1]
    for line in lines:
        _, row, col, rest = line.split(":", 3)
        assert row.isdigit() and col.isdigit() and rest.startswith(" error: ")


def _touch(path: Path, text: str) -> None:
    path.write_text(text)
    st = path.stat()
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))  # a later mtime, whatever the fs


def test_the_watch_reports_a_change_once_it_has_held_still(kb_dir: Path) -> None:
    changes: list[str] = []
    watch = FileWatch([kb_dir], changes.append)
    assert not watch.poll() and changes == []
    skills = kb_dir / "skills.lisp"
    _touch(skills, skills.read_text() + ";; edited\n")
    assert not watch.poll()  # seen changing: wait one more look
    _touch(skills, skills.read_text() + ";; edited again\n")
    assert not watch.poll()  # still changing
    assert watch.poll()  # held still
    assert changes == ["files changed: skills.lisp"]
    assert not watch.poll() and watch.changes == 1


def test_the_watch_sees_files_added_and_removed(kb_dir: Path) -> None:
    changes: list[str] = []
    watch = FileWatch([kb_dir], changes.append)
    (kb_dir / "more.lisp").write_text(";; nothing yet\n")
    watch.poll()
    assert watch.poll() and changes == ["files changed: more.lisp"]
    (kb_dir / "avoidance.lisp").unlink()
    watch.poll()
    assert watch.poll() and changes[-1] == "files changed: avoidance.lisp"
    assert all(size >= 0 for _, size, _ in fingerprint([kb_dir]))
