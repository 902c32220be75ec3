"""Intentions: instances of skills, their activations and summed control values.

An intention names a skill and binds its arguments, e.g. ``(move-to R1 O3)``.
It is applicable on a cycle when the skill's elements and tests match with
those arguments.  Its activation is the mismatch of its target instance, one
minus that instance's graded veracity (held or not; 0 veracity when the
instance was not inferred at all).  ``$mismatch`` in the control expressions
takes that value; the values of all applicable intentions are summed per
entity and attribute, and every declared control attribute that nobody sets is 0.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from pug_agent.errors import LanguageError, PugError
from pug_agent.language import expressions as ex
from pug_agent.language.elements import Skill
from pug_agent.language.reader import Number, SList, Symbol, read_text
from pug_agent.memory import EntityId

if TYPE_CHECKING:
    from pug_agent.pid import Track

Controls = dict[tuple[str, EntityId], dict[str, float]]  # (type, id) -> attr -> value


@dataclass(frozen=True)
class Intention:
    skill: str
    args: tuple[str, ...]

    def __str__(self) -> str:
        return "(" + " ".join((self.skill, *self.args)) + ")"


def intentions_for(
    skills: Sequence[Skill], key: tuple[str, EntityId], *, predicate: str = "same"
) -> list[Intention]:
    """Intentions of the skills whose ``:target`` names the instance ``key``, arguments bound from its id.

    A skill qualifies when the ``^id`` of its ``:target`` unifies with the instance's id and
    thereby binds every argument: ``(go ?a ?b)`` aiming at ``(at ^id (?a ?b))`` gives
    ``(go A1 B2)`` for ``(at (A1 B2))``.  ``predicate`` says which targets count: ``"same"``
    (the target's predicate is the instance's: the skills that achieve it), ``"any"`` (any
    target about the same entities) or ``"other"`` (those, less the same predicate).
    Skills in knowledge-base order, each intention once.
    """
    pred, ident = key
    parts: tuple[str, ...] = (ident,) if isinstance(ident, str) else tuple(ident)
    out: list[Intention] = []
    for skill in skills:
        aim = skill.target
        if aim.id is None or len(aim.id.terms) != len(parts):
            continue
        same = aim.type == pred
        if (predicate == "same" and not same) or (predicate == "other" and same):
            continue
        bound: dict[str, str] = {}
        ok = True
        for term, value in zip(aim.id.terms, parts, strict=True):
            if isinstance(term, ex.Const):
                ok = str(term.value) == value
            else:
                ok = bound.setdefault(term.name, value) == value
            if not ok:
                break
        names = [a.name for a in skill.args]
        if ok and all(n in bound for n in names):
            i = Intention(skill.name, tuple(bound[n] for n in names))
            if i not in out:
                out.append(i)
    return out


def parse_intentions(text: str, name: str = "<intentions>") -> list[Intention]:
    """``"(move-to R1 O3) (turn-to R1 O3)"`` to intentions."""
    out = []
    errors: list[PugError] = []
    for node in read_text(text, name):
        if not isinstance(node, SList) or not node.items or not all(
            isinstance(x, (Symbol, Number)) for x in node.items
        ):
            errors.append(LanguageError("an intention is (SKILL ARG ...)", node.span))
            continue
        head = node.items[0]
        if not isinstance(head, Symbol):
            errors.append(LanguageError("an intention starts with a skill name", head.span))
            continue
        out.append(Intention(head.name, tuple(str(x) for x in node.items[1:])))
    if errors:
        from pug_agent.errors import ErrorList

        raise ErrorList(errors)
    return out


@dataclass(slots=True)  # made for every intention of every cycle: slots make and read it faster
class IntentionResult:
    intention: Intention
    applicable: bool
    activation: float
    controls: Controls = field(default_factory=dict)
    memory: Track | None = None  # a PID skill's: its integral and rate this cycle (pug_agent.pid)
    # a composite skill's: the results of its parts under way this cycle, with their positions
    parts: tuple[tuple[int, IntentionResult], ...] = ()
