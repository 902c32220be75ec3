"""Every document the project's files point at is in the repository: a comment or a doc that sends a
reader to a notes file that is not there (a notes file in capitals, a ``../shared/...md``) is a dead end."""

from __future__ import annotations

import re
from pathlib import Path

from .conftest import ROOT

SKIP_DIRS = {".git", ".venv", "__pycache__", ".mypy_cache", ".ruff_cache", ".pytest_cache", ".hypothesis",
             "fixtures", "cache", "wheels", "pug-runs"}  # fmt: skip
TEXT = {".py", ".md", ".sh", ".toml", ".yaml", ".yml", ".json5", ".service", ".lisp", ""}
MARKDOWN = re.compile(r"[A-Za-z0-9_./-]*[A-Za-z0-9_-]+\.md\b")
# a notes file named as words in capitals joined by dashes, as a notes file of a developer's own would be
NOTES = re.compile(r"\b[A-Z]{2,}(?:-[A-Z]{2,})+\b")


def project_files() -> list[Path]:
    out = []
    for path in sorted(ROOT.rglob("*")):
        rel = path.relative_to(ROOT)
        if any(part in SKIP_DIRS or part.endswith(".egg-info") for part in rel.parts):
            continue
        if path.is_file() and (path.suffix in TEXT or path.name == "Dockerfile"):
            out.append(path)
    return out


def test_every_markdown_file_named_exists() -> None:
    files = project_files()
    names = {p.name for p in files if p.suffix == ".md"}
    dead = []
    for path in files:
        for ref in set(MARKDOWN.findall(path.read_text(errors="replace"))):
            if "/" in ref:
                found = (path.parent / ref).resolve().is_file() or (ROOT / ref).is_file()
            else:
                found = ref in names
            if not found:
                dead.append(f"{path.relative_to(ROOT)}: {ref}")
    assert dead == []


def test_no_notes_file_outside_the_repository_is_named() -> None:
    stems = {p.stem for p in project_files()}
    dead = [
        f"{path.relative_to(ROOT)}: {word}"
        for path in project_files()
        for word in sorted(set(NOTES.findall(path.read_text(errors="replace"))))
        if word not in stems
    ]
    assert dead == []
