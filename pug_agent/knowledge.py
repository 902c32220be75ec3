"""Loading a knowledge base: files or folders of ``.lisp`` knowledge, checked as a whole.

:func:`load` reads every file, builds its elements, checks what spans files
(control attributes declared, unique skill and process names) and raises one
:class:`ErrorList` naming every problem.  The resulting :class:`KnowledgeBase`
holds the elements and their lowering to the IR (:mod:`pug_agent.compiler`), which makes every
check of meaning (functions, arity, types).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from pug_agent.compiler import ir
from pug_agent.compiler.lower import lower_elements
from pug_agent.errors import ErrorList, LanguageError, PugError
from pug_agent.language import printer
from pug_agent.language.elements import (
    Concept,
    ControlDecl,
    ControlLimit,
    KnowledgeFile,
    Motive,
    PerceptForm,
    Process,
    Skill,
)
from pug_agent.language.forms import Builder
from pug_agent.language.reader import read_file, read_text
from pug_agent.memory import Entity

KNOWLEDGE_SUFFIX = ".lisp"
# data files that live beside knowledge and are skipped when a folder is loaded
DATA_SUFFIXES = (".percepts.lisp", ".world.lisp")


@dataclass(frozen=True)
class KnowledgeBase:
    files: tuple[KnowledgeFile, ...]
    concepts: tuple[Concept, ...]
    motives: tuple[Motive, ...]
    skills: tuple[Skill, ...]
    processes: tuple[Process, ...]
    controls: tuple[ControlDecl, ...]
    _compiled: dict[str, object] = field(default_factory=dict, compare=False, repr=False)

    def skill(self, name: str) -> Skill | None:
        for s in self.skills:
            if s.name == name:
                return s
        return None

    def program(self) -> ir.Program:
        """The knowledge lowered to the IR (once; kept with the knowledge base), or :class:`ErrorList`."""
        got = self._compiled.get("program")
        if got is None:
            got, errors = lower_elements(
                self.concepts,
                self.motives,
                self.skills,
                self.processes,
                self.control_attrs(),
                self.control_limits(),
            )
            if errors:
                raise ErrorList(errors)
            self._compiled["program"] = got
        return got  # type: ignore[return-value]  # the cache holds the program under this key only

    def control_attrs(self) -> dict[str, tuple[str, ...]]:
        """Declared control attributes by entity type, in declaration order."""
        out: dict[str, list[str]] = {}
        for decl in self.controls:
            attrs = out.setdefault(decl.type, [])
            attrs.extend(a for a in decl.attrs if a not in attrs)
        return {k: tuple(v) for k, v in out.items()}

    def control_limits(self) -> dict[str, dict[str, tuple[float, float]]]:
        """Declared limits ``(lo, hi)`` of control attributes, by entity type and attribute."""
        out: dict[str, dict[str, tuple[float, float]]] = {}
        for decl in self.controls:
            for lim in decl.limits:
                out.setdefault(decl.type, {}).setdefault(lim.attr, (lim.lo, lim.hi))
        return out


def knowledge_paths(paths: Iterable[str | Path]) -> list[Path]:
    """Expand folders into their ``.lisp`` files (recursively, sorted by path)."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            out.extend(
                sorted(
                    x
                    for x in p.rglob(f"*{KNOWLEDGE_SUFFIX}")
                    if x.is_file() and not x.name.endswith(DATA_SUFFIXES)
                )
            )
        else:
            out.append(p)
    return out


def load(paths: Iterable[str | Path] | str | Path) -> KnowledgeBase:
    """Load a knowledge base from files and folders, or raise :class:`ErrorList`."""
    if isinstance(paths, (str, Path)):
        paths = [paths]
    errors: list[PugError] = []
    files: list[KnowledgeFile] = []
    expanded = knowledge_paths(paths)
    if not expanded:
        raise ErrorList([LanguageError("no knowledge files given (expected .lisp files or folders)")])
    for path in expanded:
        try:
            nodes = read_file(path)
        except LanguageError as exc:
            errors.append(exc)
            continue
        builder = Builder()
        files.append(builder.knowledge_file(str(path), nodes))
        errors.extend(builder.errors)
    return _assemble(files, errors)


def loads(text: str, name: str = "<string>") -> KnowledgeBase:
    """Load a knowledge base from one text (for tests and embedding programs)."""
    errors: list[PugError] = []
    files: list[KnowledgeFile] = []
    try:
        nodes = read_text(text, name)
        builder = Builder()
        files.append(builder.knowledge_file(name, nodes))
        errors.extend(builder.errors)
    except LanguageError as exc:
        errors.append(exc)
    return _assemble(files, errors)


def _assemble(files: Sequence[KnowledgeFile], errors: list[PugError]) -> KnowledgeBase:
    concepts, motives, skills, processes, controls = [], [], [], [], []
    for f in files:
        for section in f.sections:
            for e in section.elements:
                if isinstance(e, Concept):
                    concepts.append(e)
                elif isinstance(e, Motive):
                    motives.append(e)
                elif isinstance(e, Skill):
                    skills.append(e)
                elif isinstance(e, Process):
                    processes.append(e)
                elif isinstance(e, ControlDecl):
                    controls.append(e)
    kb = KnowledgeBase(
        tuple(files), tuple(concepts), tuple(motives), tuple(skills), tuple(processes), tuple(controls)
    )
    errors.extend(_cross_checks(kb))
    program, problems = lower_elements(
        kb.concepts, kb.motives, kb.skills, kb.processes, kb.control_attrs(), kb.control_limits()
    )  # every check of meaning, even when the forms had errors: all of them are reported at once
    errors.extend(problems)
    if errors:
        raise ErrorList(errors)
    kb._compiled["program"] = program
    return kb


def _cross_checks(kb: KnowledgeBase) -> list[PugError]:
    errors: list[PugError] = []
    for kind, elements in (("skill", kb.skills), ("process", kb.processes)):
        seen: dict[str, object] = {}
        for e in elements:
            if e.name in seen:
                errors.append(LanguageError(f"{kind} '{e.name}' is defined twice", e.span))
            seen[e.name] = e
    limits: dict[tuple[str, str], ControlLimit] = {}
    for decl in kb.controls:
        for lim in decl.limits:
            first = limits.setdefault((decl.type, lim.attr), lim)
            if (first.lo, first.hi) != (lim.lo, lim.hi):
                where = f" at {first.span.where()}" if first.span is not None else ""
                errors.append(
                    LanguageError(
                        f"^{lim.attr} of {decl.type} has other limits already "
                        f"({printer.number(first.lo)} {printer.number(first.hi)}){where}",
                        lim.span,
                    )
                )
    declared = kb.control_attrs()
    for skill in kb.skills:
        for p in skill.control:
            attrs = declared.get(p.type)
            for name, value in p.attrs:
                if attrs is None or name not in attrs:
                    hint = (
                        f"declare it in (controls ({p.type} ^{name} ...))"
                        if attrs is None
                        else f"declared for {p.type}: {' '.join('^' + a for a in attrs)}"
                    )
                    span = value.span or p.span
                    errors.append(
                        LanguageError(f"control attribute ^{name} of {p.type} is not declared ({hint})", span)
                    )
    return errors


# --------------------------------------------------------------------------- percepts


def read_percepts(path: str | Path) -> list[Entity]:
    """Read a percepts file (one ``(TYPE ^id ID ^ATTR VALUE ...)`` form per entity)."""
    return _percepts(read_file(path))


def parse_percepts(text: str, name: str = "<percepts>") -> list[Entity]:
    return _percepts(read_text(text, name))


def _percepts(nodes: list) -> list[Entity]:
    builder = Builder()
    forms = builder.percepts(nodes)
    errors: list[PugError] = list(builder.errors)
    seen: dict[object, PerceptForm] = {}
    for f in forms:
        if (f.type, f.id) in seen:
            errors.append(LanguageError(f"percept {f.type} {f.id} is given twice", f.span))
        seen[(f.type, f.id)] = f
    if errors:
        raise ErrorList(errors)
    return [Entity(f.type, f.id, dict(f.attrs)) for f in forms]
