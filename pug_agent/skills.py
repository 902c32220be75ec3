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

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from pug_agent import expressions as ex
from pug_agent.errors import LanguageError, PugError
from pug_agent.inference import BeliefState, Diagnostic, attr_builder, id_builder, where
from pug_agent.language.elements import Skill
from pug_agent.language.reader import Number, SList, Symbol, read_text
from pug_agent.matching import MatchPlan
from pug_agent.memory import EntityId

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


@dataclass
class IntentionResult:
    intention: Intention
    applicable: bool
    activation: float
    controls: Controls = field(default_factory=dict)


class CompiledSkill:
    def __init__(self, skill: Skill) -> None:
        self.skill = skill
        self.arg_names = [a.name for a in skill.args]
        self.plan = MatchPlan(skill.elements, skill.tests, prebound=self.arg_names, extra=[ex.MISMATCH])
        self.arg_slots = [self.plan.slots[a] for a in self.arg_names]
        self.mismatch_slot = self.plan.slots[ex.MISMATCH]
        assert skill.target.id is not None
        self.target_type = skill.target.type
        self.target_id = id_builder(skill.target.id, self.plan)
        self.target_from_args = all(
            isinstance(t, ex.Const) or t.name in self.arg_names for t in skill.target.id.terms
        )
        self.controls = []
        for p in skill.control:
            assert p.id is not None
            self.controls.append((p.type, id_builder(p.id, self.plan), attr_builder(p, self.plan)))
        self.where = where(skill)

    def bind(self, intention: Intention) -> list[object]:
        if len(intention.args) != len(self.arg_names):
            raise PugError(
                f"intention {intention}: skill {self.skill.name} takes {len(self.arg_names)} "
                f"argument(s) ({' '.join(self.arg_names)}), got {len(intention.args)}",
                self.skill.span,
            )
        env = self.plan.new_env()
        for slot, value in zip(self.arg_slots, intention.args, strict=True):
            env[slot] = value
        return env


class Execution:
    def __init__(self, skills: Sequence[Skill], control_attrs: Mapping[str, tuple[str, ...]]) -> None:
        self.skills = {s.name: CompiledSkill(s) for s in skills}
        self.control_attrs = control_attrs

    def check(self, intentions: Sequence[Intention]) -> None:
        """Raise :class:`PugError` for an intention naming no skill or with the wrong arity."""
        for i in intentions:
            cs = self.skills.get(i.skill)
            if cs is None:
                known = ", ".join(sorted(self.skills)) or "none"
                raise PugError(f"intention {i}: no skill named '{i.skill}' (skills: {known})")
            cs.bind(i)

    def run(
        self, state: BeliefState, intentions: Sequence[Intention]
    ) -> tuple[list[IntentionResult], Controls]:
        totals: Controls = {}
        for decl_type, attrs in self.control_attrs.items():
            for ent in state.memory.of_type(decl_type):
                totals[(ent.type, ent.id)] = dict.fromkeys(attrs, 0.0)
        results = []
        for intention in intentions:
            cs = self.skills[intention.skill]
            results.append(self._one(cs, intention, state, totals))
        return results, totals

    def _one(
        self, cs: CompiledSkill, intention: Intention, state: BeliefState, totals: Controls
    ) -> IntentionResult:
        env = cs.bind(intention)
        result = IntentionResult(intention, False, 0.0)
        if cs.target_from_args:
            result.activation = 1.0 - state.veracity((cs.target_type, cs.target_id(env)))
        instances = state.instances
        mslot = cs.mismatch_slot

        def emit(e: list[object]) -> None:
            inst = instances.get((cs.target_type, cs.target_id(e)))
            mismatch = 1.0 - (inst.veracity if inst is not None else 0.0)
            e[mslot] = mismatch
            produced: Controls = {}
            try:
                for ctype, make_id, attr_fns in cs.controls:
                    values = produced.setdefault((ctype, make_id(e)), {})
                    for name, fn in attr_fns:
                        v = fn(e)
                        if isinstance(v, bool) or not isinstance(v, (int, float)) or v != v:
                            raise ValueError(f"control ^{name} is not a number: {v!r}")
                        values[name] = values.get(name, 0.0) + float(v)
            except (ArithmeticError, ValueError, TypeError) as exc:
                state.diagnostics.append(Diagnostic(cs.where, f"skill {cs.skill.name}: {exc}"))
                return
            if not result.applicable or mismatch > result.activation:
                result.activation = mismatch
            result.applicable = True
            for key, values in produced.items():
                mine = result.controls.setdefault(key, {})
                total = totals.setdefault(key, {})
                for name, v in values.items():
                    mine[name] = mine.get(name, 0.0) + v
                    total[name] = total.get(name, 0.0) + v

        for message in cs.plan.run(state.memory, env, emit):
            state.diagnostics.append(Diagnostic(cs.where, f"skill {cs.skill.name}: {message}"))
        return result
