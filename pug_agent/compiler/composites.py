"""Lowering composite skills: their parts checked against the knowledge's skills.

A composite skill (``:sequence`` or ``:parallel``) runs other skills, each a part with arguments
that are the composite's variables or names.  At load time every part must name a skill of the
knowledge with the right number of arguments; the parts must not lead back to the skill itself; and
every part's skill must have its target named by its arguments, since a part is done when its target
is achieved (:mod:`pug_agent.hierarchy`) and an intention of it has to say which instance that is.
Each error is at the part's place (``FILE:LINE:COL``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from pug_agent.compiler import ir
from pug_agent.errors import LanguageError, PugError
from pug_agent.language import expressions as ex
from pug_agent.language.elements import Skill

MAX_DEPTH = 32  # composites within composites: deeper knowledge is refused at load time


def aim_of(skill: Skill) -> ir.Aim | None:
    """The skill's target as its arguments name it, or None when a variable of it is not one of them."""
    ident = skill.target.id
    if ident is None:
        return None
    position = {a.name: n for n, a in enumerate(skill.args)}
    terms: list[int | str] = []
    for t in ident.terms:
        if isinstance(t, ex.Var):
            if t.name not in position:
                return None
            terms.append(position[t.name])
        elif isinstance(t.value, str):
            terms.append(t.value)
        else:
            return None
    return ir.Aim(skill.target.type, tuple(terms), ident.compound)


def lower_composites(
    skills: Sequence[Skill],
) -> tuple[dict[str, ir.Composite], dict[str, ir.Aim], list[PugError]]:
    """The composites of ``skills``, the aims of all of them, and every problem found."""
    errors: list[PugError] = []
    by_name = {s.name: s for s in skills}
    aims = {s.name: a for s in skills if (a := aim_of(s)) is not None}
    out: dict[str, ir.Composite] = {}
    for index, s in enumerate(skills):
        if s.order is None:
            continue
        position = {a.name: n for n, a in enumerate(s.args)}
        parts = []
        for p in s.parts:
            part = by_name.get(p.skill)
            if part is None:
                known = ", ".join(sorted(by_name)) or "none"
                errors.append(LanguageError(f"no skill named '{p.skill}' (skills: {known})", p.span))
                continue
            if len(p.args) != len(part.args):
                names = " ".join(a.name for a in part.args)
                errors.append(
                    LanguageError(
                        f"skill {p.skill} takes {len(part.args)} argument(s) ({names}), got {len(p.args)}",
                        p.span,
                    )
                )
                continue
            if p.skill not in aims:
                errors.append(
                    LanguageError(
                        f"a part is done when its target is achieved, so the :target of {p.skill} is named "
                        "by its arguments (and names); it is not",
                        p.span,
                    )
                )
            args = tuple(
                position.get(t.name, 0) if isinstance(t, ex.Var) else str(t.value) for t in p.args
            )  # an unknown variable has been reported by the form builder
            parts.append(ir.PartCall(p.skill, args, p.span))
        aim = aims.get(s.name)
        if aim is None:  # the form builder has reported its target (a variable not an argument, a number)
            aim = ir.Aim(s.target.type, (), False)
        out[s.name] = ir.Composite(
            s.name, index, tuple(a.name for a in s.args), s.order, tuple(parts), aim, s.span
        )
    errors.extend(_structure(out))
    return out, aims, errors


def _structure(composites: Mapping[str, ir.Composite]) -> list[PugError]:
    """A part that leads back to its own skill (at the part that closes the loop), and parts nested
    more than :data:`MAX_DEPTH` deep (the cycle expands them recursively).  Each composite is
    followed once, never deeper than the bound."""
    errors: list[PugError] = []
    height: dict[str, int] = {}

    def follow(name: str, path: list[str]) -> int:
        if name in height:
            return height[name]
        if len(path) > MAX_DEPTH:  # deep enough to refuse: no further
            return len(path)
        h = 1
        for part in composites[name].parts:
            if part.skill not in composites:
                continue
            if part.skill in path:
                loop = " > ".join([*path[path.index(part.skill) :], part.skill])
                errors.append(LanguageError(f"skill {part.skill} is a part of itself ({loop})", part.span))
                continue
            h = max(h, 1 + follow(part.skill, [*path, part.skill]))
        height[name] = h
        return h

    for name, comp in composites.items():
        if follow(name, [name]) > MAX_DEPTH:
            errors.append(LanguageError(f"skill {name}'s parts nest more than {MAX_DEPTH} deep", comp.span))
            break
    return errors
