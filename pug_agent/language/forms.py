"""The form builder: reader nodes to knowledge elements.

Every check that can be made without percepts is made here, at load time, and
every failure is recorded with the span of the exact sub-form that is wrong:
unknown sections and fields, malformed patterns, unknown functions, wrong
arity, unbound variables, ``$mismatch`` outside ``:control``, a bad motive
type, a skill without a target.  The builder keeps going after an error so a
user sees them all at once.
"""

from __future__ import annotations

import dataclasses
import difflib
from collections.abc import Iterable, Sequence

from pug_agent.errors import LanguageError, Span
from pug_agent.language import expressions as ex
from pug_agent.language.elements import (
    Bind,
    Concept,
    ControlDecl,
    ControlLimit,
    Element,
    IdPattern,
    KnowledgeFile,
    Motive,
    Order,
    Part,
    Pattern,
    PerceptForm,
    Process,
    Section,
    Skill,
    Term,
)
from pug_agent.language.reader import Node, Number, SList, String, Symbol

SECTIONS = ("concepts", "motives", "skills", "processes", "controls")
FIELDS = {
    "concepts": ((":elements", ":veracity"), (":tests", ":binds")),
    "motives": ((":conditions", ":utility", ":type"), (":tests",)),
    # a primitive skill has :elements and :control, a composite one :sequence or :parallel (Builder.skill)
    "skills": (
        (":target",),
        (":elements", ":tests", ":control", ":integral-limit", ":sequence", ":parallel"),
    ),
    "processes": ((":elements", ":changes"), (":tests",)),
}
KIND_WORD = {"concepts": "concept", "motives": "motive", "skills": "skill", "processes": "process"}
MOTIVE_TYPES = ("achievement", "maintenance")


class Builder:
    def __init__(self) -> None:
        self.errors: list[LanguageError] = []

    def error(self, message: str, span: Span | None) -> None:
        self.errors.append(LanguageError(message, span))

    # ------------------------------------------------------------------ files

    def knowledge_file(self, path: str, nodes: Sequence[Node]) -> KnowledgeFile:
        sections = []
        for node in nodes:
            section = self.section(node)
            if section is not None:
                sections.append(section)
        return KnowledgeFile(path, tuple(sections))

    def section(self, node: Node) -> Section | None:
        if not isinstance(node, SList) or not node.items or not isinstance(node.items[0], Symbol):
            self.error(f"expected a section such as (concepts ...), found {_show(node)}", node.span)
            return None
        kind = node.items[0].name
        if kind not in SECTIONS:
            self.error(
                f"unknown section '{kind}' (expected one of {', '.join(SECTIONS)})", node.items[0].span
            )
            return None
        elements: list[Element] = []
        for item in node.items[1:]:
            element = self.element(kind, item)
            if element is not None:
                elements.append(element)
        return Section(kind, tuple(elements), node.span)

    def element(self, kind: str, node: Node) -> Element | None:
        if kind == "controls":
            return self.control_decl(node)
        word = KIND_WORD[kind]
        if not isinstance(node, SList) or not node.items or not isinstance(node.items[0], SList):
            self.error(f"expected a {word} ((HEAD ...) :FIELD VALUE ...), found {_show(node)}", node.span)
            return None
        fields = self.fields(word, FIELDS[kind], node)
        if fields is None:
            return None
        head = node.items[0]
        assert isinstance(head, SList)
        if kind == "concepts":
            return self.concept(head, fields, node.span)
        if kind == "motives":
            return self.motive(head, fields, node.span)
        if kind == "skills":
            return self.skill(head, fields, node.span)
        return self.process(head, fields, node.span)

    def fields(
        self, word: str, spec: tuple[tuple[str, ...], tuple[str, ...]], node: SList
    ) -> dict[str, Node] | None:
        required, optional = spec
        allowed = required + optional
        out: dict[str, Node] = {}
        items = node.items[1:]
        i = 0
        ok = True
        misspelt: set[str] = set()  # required fields a misspelt name stood for: reported once
        while i < len(items):
            key = items[i]
            if not isinstance(key, Symbol) or not key.name.startswith(":"):
                self.error(f"expected a field name such as {allowed[0]}, found {_show(key)}", key.span)
                return None
            if key.name not in allowed:
                near = difflib.get_close_matches(key.name, allowed, n=1)
                hint = f"did you mean {near[0]}?" if near else f"expected {', '.join(allowed)}"
                self.error(f"unknown field {key.name} in a {word} ({hint})", key.span)
                misspelt.update(near)
                ok = False
            elif key.name in out:
                self.error(f"field {key.name} is given twice", key.span)
                ok = False
            if i + 1 >= len(items):
                self.error(f"field {key.name} has no value", key.span)
                return None
            out[key.name] = items[i + 1]
            i += 2
        for name in required:
            if name not in out and name not in misspelt:
                what = "a target" if name == ":target" else f"a {name} field"
                self.error(f"this {word} has no {name} ({word}s need {what})", node.span)
                ok = False
        return out if ok else None

    # ------------------------------------------------------------------ kinds

    def concept(self, head_node: SList, f: dict[str, Node], span: Span | None) -> Concept | None:
        elements = self.patterns(f[":elements"], "match")
        bound = _bound_by(elements)
        binds = self.binds(f.get(":binds"), bound)
        tests = self.tests(f.get(":tests"), bound)
        veracity = self.expr(f[":veracity"], bound)
        head = self.pattern(head_node, "expr", bound, head=True)
        if head is None:
            return None
        return Concept(head, elements, tests, binds, veracity, span)

    def motive(self, head_node: SList, f: dict[str, Node], span: Span | None) -> Motive | None:
        conditions = self.patterns(f[":conditions"], "match")
        bound = _bound_by(conditions)
        tests = self.tests(f.get(":tests"), bound)
        utility = self.expr(f[":utility"], bound)
        head = self.pattern(head_node, "expr", bound, head=True)
        type_node = f[":type"]
        if not isinstance(type_node, Symbol) or type_node.name not in MOTIVE_TYPES:
            self.error(
                f"a motive's :type is achievement or maintenance, found {_show(type_node)}", type_node.span
            )
            return None
        if head is None:
            return None
        return Motive(head, conditions, tests, utility, type_node.name, span)  # type: ignore[arg-type]  # one of MOTIVE_TYPES, checked above

    def _named_head(self, node: SList, word: str) -> tuple[str, tuple[ex.Var, ...]] | None:
        first = node.items[0] if node.items else None
        if not isinstance(first, Symbol) or first.name.startswith(("?", "^", ":")):
            self.error(f"a {word}'s head is (NAME ?ARG ...)", node.span)
            return None
        args = []
        for a in node.items[1:]:
            if isinstance(a, Symbol) and a.name.startswith("?") and len(a.name) > 1:
                args.append(ex.Var(a.name, a.span))
            else:
                self.error(f"a {word}'s arguments are variables such as ?r, found {_show(a)}", a.span)
        return first.name, tuple(args)

    def skill(self, head_node: SList, f: dict[str, Node], span: Span | None) -> Skill | None:
        orders: list[str] = [k for k in (":sequence", ":parallel") if k in f]
        if orders:
            return self.composite(head_node, f, orders, span)
        missing = [k for k in (":elements", ":control") if k not in f]
        for k in missing:
            self.error(
                f"this skill has no {k} (skills need a {k} field, or :sequence or :parallel parts)", span
            )
        if missing:
            return None
        named = self._named_head(head_node, "skill")
        elements = self.patterns(f[":elements"], "match")
        bound = _bound_by(elements) | {a.name for a in (named[1] if named else ())}
        tests = self.tests(f.get(":tests"), bound)
        control = self.patterns(f[":control"], "expr", bound, allow_mismatch=True)
        for p in control:
            if p.id is None:
                self.error("a :control entry names its entity with ^id", p.span)
        targets = self.patterns(f[":target"], "match", bound, target=True)
        if len(targets) != 1:
            if isinstance(f[":target"], SList) and not f[":target"].items:
                self.error("this skill has no :target (skills need a target)", f[":target"].span)
            elif targets:
                self.error("a skill has exactly one :target concept", f[":target"].span)
            return None
        if named is None:
            return None
        skill = Skill(named[0], named[1], elements, tests, control, targets[0], span)
        limit = self.integral_limit(f.get(":integral-limit"))
        if limit is not None:
            skill = dataclasses.replace(skill, integral_limit=limit)
        self.check_memory(skill, f.get(":integral-limit"))
        return skill

    def composite(
        self, head_node: SList, f: dict[str, Node], orders: list[str], span: Span | None
    ) -> Skill | None:
        """A skill made of parts: ``:sequence`` (one after another) or ``:parallel`` (all at once),
        each part ``(SKILL TERM ...)`` over the skill's arguments; its conditions are its parts'."""
        named = self._named_head(head_node, "skill")
        if len(orders) > 1:
            self.error("a skill has :sequence or :parallel parts, not both", f[orders[1]].span)
        for k in (":elements", ":tests", ":control", ":integral-limit"):
            if k in f:
                self.error(
                    f"a composite skill has no {k}: its parts' conditions and controls are its own",
                    f[k].span,
                )
        args = {a.name for a in (named[1] if named else ())}
        parts = self.parts(f[orders[0]], args)
        targets = self.patterns(f[":target"], "match", args, target=True)
        if len(targets) != 1:
            self.error("a skill has exactly one :target concept", f[":target"].span)
            return None
        if named is None or not parts:
            return None
        order: Order = "sequence" if orders[0] == ":sequence" else "parallel"
        return Skill(named[0], named[1], (), (), (), targets[0], span, order=order, parts=parts)

    def parts(self, node: Node, args: set[str]) -> tuple[Part, ...]:
        if not isinstance(node, SList) or not node.items:
            self.error(f"expected a list of parts such as ((move-to ?r ?o) ...), found {_show(node)}",
                       node.span)  # fmt: skip
            return ()
        out = []
        for item in node.items:
            first = item.items[0] if isinstance(item, SList) and item.items else None
            if not isinstance(first, Symbol) or first.name.startswith(("?", "^", ":", "$")):
                self.error(f"a part is (SKILL ?ARG ...), found {_show(item)}", item.span)
                continue
            assert isinstance(item, SList)
            terms: list[Term] = []
            for t in item.items[1:]:
                if isinstance(t, Symbol) and t.name.startswith("?"):
                    if t.name not in args:
                        self.error(
                            f"{t.name} is not an argument of this skill (a part's arguments are the "
                            "skill's, or names)",
                            t.span,
                        )
                    terms.append(ex.Var(t.name, t.span))
                elif isinstance(t, Symbol) and not t.name.startswith(("^", ":", "$")):
                    terms.append(ex.Const(t.name, t.span))
                else:
                    self.error(f"a part's arguments are variables or names, found {_show(t)}", t.span)
            out.append(Part(first.name, tuple(terms), item.span))
        return tuple(out)

    def integral_limit(self, node: Node | None) -> float | None:
        """``:integral-limit L``: a positive number, the bound of ``$mismatch-integral``."""
        if node is None:
            return None
        if not isinstance(node, Number) or not node.value > 0.0:
            self.error(f"an :integral-limit is a positive number, found {_show(node)}", node.span)
            return None
        return float(node.value)

    def check_memory(self, skill: Skill, limit: Node | None) -> None:
        """A skill using ``$mismatch-integral`` or ``$mismatch-rate`` keeps them per intention: its
        target is named by its arguments (one mismatch per intention), and an integral, which only
        grows (a mismatch is never negative), has its bound (docs/semantics.md, "PID skills")."""
        integral, rate = skill.uses(ex.INTEGRAL), skill.uses(ex.RATE)
        if limit is not None and integral is None:
            self.error(":integral-limit bounds $mismatch-integral, which this skill's :control does not use",
                       limit.span)  # fmt: skip
        if integral is not None and limit is None:
            self.error(
                "$mismatch-integral needs a bound: give the skill an :integral-limit (a positive number)",
                integral.span,
            )
        used = integral or rate
        if used is None or skill.target.id is None:
            return
        args = {a.name for a in skill.args}
        for t in skill.target.id.terms:
            if isinstance(t, ex.Var) and t.name not in args:
                self.error(
                    f"{used.name} is kept per intention, so the :target is named by the skill's "
                    f"arguments; {t.name} is not one of them",
                    t.span,
                )

    def process(self, head_node: SList, f: dict[str, Node], span: Span | None) -> Process | None:
        named = self._named_head(head_node, "process")
        elements = self.patterns(f[":elements"], "match")
        bound = _bound_by(elements) | {a.name for a in (named[1] if named else ())}
        tests = self.tests(f.get(":tests"), bound)
        changes = self.patterns(f[":changes"], "expr", bound)
        for p in changes:
            if p.id is None:
                self.error("a :changes entry names its entity with ^id", p.span)
        if named is None:
            return None
        return Process(named[0], named[1], elements, tests, changes, span)

    def control_decl(self, node: Node) -> ControlDecl | None:
        if not isinstance(node, SList) or not node.items or not isinstance(node.items[0], Symbol):
            self.error(f"expected (TYPE ^ATTR ...) in controls, found {_show(node)}", node.span)
            return None
        attrs: list[str] = []
        limits: list[ControlLimit] = []
        last: str | None = None  # the attribute just named, which a (LO HI) may follow
        for a in node.items[1:]:
            if isinstance(a, Symbol) and a.name.startswith("^") and len(a.name) > 1 and a.name != "^id":
                last = a.name[1:]
                attrs.append(last)
                continue
            if isinstance(a, SList) and last is not None:
                limit = self.control_limit(last, a)
                if limit is not None:
                    limits.append(limit)
            elif isinstance(a, SList):
                self.error(f"limits (LO HI) follow the ^attribute they bound, found {_show(a)}", a.span)
            else:
                self.error(f"expected a control attribute (^NAME), found {_show(a)}", a.span)
            last = None
        if not attrs:
            self.error("a control declaration names at least one ^attribute", node.span)
        return ControlDecl(node.items[0].name, tuple(attrs), tuple(limits), node.span)

    def control_limit(self, attr: str, node: SList) -> ControlLimit | None:
        """``(LO HI)`` after ``^ATTR``: two numbers, LO <= 0 <= HI."""
        if len(node.items) != 2:
            self.error(f"the limits of ^{attr} are (LO HI), two numbers, found {_show(node)}", node.span)
            return None
        ok = True
        for item in node.items:
            if not isinstance(item, Number):
                self.error(f"a limit of ^{attr} is a number, found {_show(item)}", item.span)
                ok = False
        if not ok:
            return None
        lo, hi = (float(i.value) for i in node.items if isinstance(i, Number))
        if lo > hi:
            self.error(f"the limits of ^{attr} are (LO HI) with LO <= HI, found {_show(node)}", node.span)
            return None
        if not lo <= 0.0 <= hi:
            self.error(
                f"the limits of ^{attr} must include 0 (the value of a control no intention sets, "
                f"and of a stop), found {_show(node)}",
                node.span,
            )
            return None
        return ControlLimit(attr, lo, hi, node.span)

    # ------------------------------------------------------------------ parts

    def patterns(
        self,
        node: Node,
        mode: str,
        bound: set[str] | None = None,
        *,
        allow_mismatch: bool = False,
        target: bool = False,
    ) -> tuple[Pattern, ...]:
        if not isinstance(node, SList):
            self.error(f"expected a list of elements, found {_show(node)}", node.span)
            return ()
        out = []
        for item in node.items:
            p = self.pattern(item, mode, bound, allow_mismatch=allow_mismatch, target=target)
            if p is not None:
                out.append(p)
        return tuple(out)

    def pattern(
        self,
        node: Node,
        mode: str,
        bound: set[str] | None = None,
        *,
        allow_mismatch: bool = False,
        head: bool = False,
        target: bool = False,
    ) -> Pattern | None:
        """``(TYPE ^id ID ^ATTR VALUE ...)``; values are matched terms or expressions by ``mode``."""
        if not isinstance(node, SList) or not node.items or not isinstance(node.items[0], Symbol):
            self.error(f"expected an element (TYPE ^ATTR VALUE ...), found {_show(node)}", node.span)
            return None
        type_sym = node.items[0]
        assert isinstance(type_sym, Symbol)
        if type_sym.name.startswith(("?", "^", ":", "$")):
            self.error(f"expected a type name, found {type_sym.name}", type_sym.span)
            return None
        rest = node.items[1:]
        ident: IdPattern | None = None
        attrs: list[tuple[str, ex.Expr]] = []
        seen: set[str] = set()
        i = 0
        while i < len(rest):
            key = rest[i]
            if not isinstance(key, Symbol) or not key.name.startswith("^") or len(key.name) < 2:
                self.error(f"expected an attribute (^NAME), found {_show(key)}", key.span)
                return None
            if i + 1 >= len(rest):
                self.error(f"attribute {key.name} has no value", key.span)
                return None
            name = key.name[1:]
            if name in seen:
                self.error(f"attribute {key.name} is given twice", key.span)
            seen.add(name)
            value = rest[i + 1]
            i += 2
            if name == "id":
                ident = self.id_pattern(value, bound if mode == "expr" or target else None)
                continue
            if target:
                self.error(f"a :target names its instance by ^id only, found {key.name}", key.span)
                continue
            if mode == "match":
                term = self.term(value)
                if term is not None:
                    attrs.append((name, term))
            else:
                attrs.append((name, self.expr(value, bound or set(), allow_mismatch=allow_mismatch)))
        if head and ident is None:
            self.error("a head names its instance with ^id", node.span)
        if target and ident is None:
            self.error("a :target names its instance with ^id", node.span)
        return Pattern(type_sym.name, ident, tuple(attrs), node.span)

    def id_pattern(self, node: Node, bound: set[str] | None) -> IdPattern | None:
        if isinstance(node, SList):
            terms = [self.term(x) for x in node.items]
            if not node.items:
                self.error("an ^id list is not empty", node.span)
            good = tuple(t for t in terms if t is not None)
            compound = True
        else:
            t = self.term(node)
            good = (t,) if t is not None else ()
            compound = False
        for t in good:
            if isinstance(t, Const) and isinstance(t.value, float):
                self.error(f"an ^id is a name or a variable, found the number {t.value:g}", t.span)
            if bound is not None and isinstance(t, ex.Var) and t.name not in bound:
                self.error(f"unbound variable {t.name}", t.span)
        return IdPattern(good, compound, node.span)

    def term(self, node: Node) -> Term | None:
        if isinstance(node, Number):
            return ex.Const(node.value, node.span)
        if isinstance(node, Symbol):
            name = node.name
            if name.startswith("?") and len(name) > 1:
                return ex.Var(name, node.span)
            if name.startswith(("^", ":", "$")):
                self.error(f"expected a value, found {name}", node.span)
                return None
            return ex.Const(name, node.span)
        self.error(f"expected a variable or a constant, found {_show(node)}", node.span)
        return None

    def expr(self, node: Node, bound: set[str], *, allow_mismatch: bool = False) -> ex.Expr:
        expr = ex.build(node, self.errors, allow_mismatch=allow_mismatch)
        for v in ex.variables(expr):
            if v.name not in bound:
                self.error(f"unbound variable {v.name}", v.span)
        return expr

    def tests(self, node: Node | None, bound: set[str]) -> tuple[ex.Expr, ...]:
        if node is None:
            return ()
        if not isinstance(node, SList):
            self.error(f"expected a list of tests, found {_show(node)}", node.span)
            return ()
        return tuple(self.expr(t, bound) for t in node.items)

    def binds(self, node: Node | None, bound: set[str]) -> tuple[Bind, ...]:
        """``:binds (?d EXPR)`` or ``:binds ((?d EXPR) (?e EXPR))``; each may use the ones before."""
        if node is None:
            return ()
        if not isinstance(node, SList):
            self.error(f"expected :binds (?VAR EXPR ...), found {_show(node)}", node.span)
            return ()
        items = node.items
        pairs: list[tuple[Node, Node]] = []
        if items and all(isinstance(x, SList) for x in items):
            for x in items:
                assert isinstance(x, SList)
                if len(x.items) != 2:
                    self.error("a bind is (?VAR EXPR)", x.span)
                    continue
                pairs.append((x.items[0], x.items[1]))
        else:
            if len(items) % 2:
                self.error("a bind is ?VAR followed by its EXPR", node.span)
            pairs = [(items[i], items[i + 1]) for i in range(0, len(items) - 1, 2)]
        out = []
        for var_node, expr_node in pairs:
            if not (isinstance(var_node, Symbol) and _is_var(var_node.name)):
                self.error(f"a bind names a variable such as ?d, found {_show(var_node)}", var_node.span)
                continue
            if var_node.name in bound:
                self.error(f"variable {var_node.name} is already bound", var_node.span)
            expr = self.expr(expr_node, bound)
            bound.add(var_node.name)
            out.append(Bind(ex.Var(var_node.name, var_node.span), expr, var_node.span))
        return tuple(out)

    # ------------------------------------------------------------------ percepts

    def percepts(self, nodes: Iterable[Node]) -> list[PerceptForm]:
        out = []
        for node in nodes:
            p = self.percept(node)
            if p is not None:
                out.append(p)
        return out

    def percept(self, node: Node) -> PerceptForm | None:
        pattern = self.pattern(node, "match")
        if pattern is None:
            return None
        if pattern.id is None:
            self.error("a percept names its entity with ^id", node.span)
            return None
        ok = True
        for t in (*pattern.id.terms, *(v for _, v in pattern.attrs)):
            if isinstance(t, ex.Var):
                self.error(f"a percept holds values, not variables, found {t.name}", t.span)
                ok = False
        if not ok:
            return None
        ids = tuple(str(t.value) for t in pattern.id.terms if isinstance(t, Const))
        ident: str | tuple[str, ...] = ids if pattern.id.compound else ids[0]
        attrs = tuple((k, v.value) for k, v in pattern.attrs if isinstance(v, Const))
        return PerceptForm(pattern.type, ident, attrs, node.span)


Const = ex.Const


def _is_var(name: str) -> bool:
    return name.startswith("?") and len(name) > 1


def _bound_by(patterns: Iterable[Pattern]) -> set[str]:
    out: set[str] = set()
    for p in patterns:
        if p.id is not None:
            out.update(t.name for t in p.id.terms if isinstance(t, ex.Var))
        out.update(v.name for _, v in p.attrs if isinstance(v, ex.Var))
    return out


def _show(node: Node) -> str:
    if isinstance(node, String):
        return f'the string "{node.value}"'
    text = str(node)
    return text if len(text) <= 40 else text[:37] + "..."
