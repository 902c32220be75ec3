"""The printer: knowledge elements back to text, the inverse of reading.

For every knowledge file ``f``, ``build(read(print(build(read(f)))))`` equals
``build(read(f))`` (spans aside): the tests round-trip every file under
``knowledge/``.  Layout follows the paper's tables: one field per line, one
element per line inside element lists.
"""

from __future__ import annotations

from collections.abc import Sequence

from pug_agent.language import expressions as ex
from pug_agent.language.elements import (
    Concept,
    ControlDecl,
    Element,
    IdPattern,
    KnowledgeFile,
    Motive,
    Pattern,
    PerceptForm,
    Process,
    Section,
    Skill,
)


def number(v: float) -> str:
    text = repr(float(v))
    return text[:-2] if text.endswith(".0") and "e" not in text else text


def expr(e: ex.Expr) -> str:
    if isinstance(e, ex.Const):
        return number(e.value) if isinstance(e.value, float) else str(e.value)
    if isinstance(e, ex.Var):
        return e.name
    if isinstance(e, ex.Mismatch):
        return e.name
    if isinstance(e, ex.TrueLit):
        return "t"
    if isinstance(e, ex.Cond):
        return "(cond " + " ".join(f"({expr(t)} {expr(v)})" for t, v in e.clauses) + ")"
    return "(" + " ".join([e.op, *(expr(a) for a in e.args)]) + ")"


def id_pattern(p: IdPattern) -> str:
    terms = [expr(t) for t in p.terms]
    return "(" + " ".join(terms) + ")" if p.compound else terms[0]


def pattern(p: Pattern) -> str:
    parts = [p.type]
    if p.id is not None:
        parts += ["^id", id_pattern(p.id)]
    for name, value in p.attrs:
        parts += [f"^{name}", expr(value)]
    return "(" + " ".join(parts) + ")"


def _patterns(ps: Sequence[Pattern], indent: int) -> str:
    pad = "\n" + " " * (indent + 1)
    return "(" + pad.join(pattern(p) for p in ps) + ")"


def _exprs(es: Sequence[ex.Expr]) -> str:
    return "(" + " ".join(expr(e) for e in es) + ")"


def _fields(head: str, fields: list[tuple[str, str | None]]) -> str:
    lines = [head]
    for name, text in fields:
        if text is not None:
            lines.append(f"   {name:<11} {text}")
    return "(" + "\n".join(lines) + ")"


def element(e: Element) -> str:
    col = 15  # where a field's value starts: 3 spaces, an 11-wide name, a space
    if isinstance(e, Concept):
        binds = "(" + " ".join(f"({b.var.name} {expr(b.expr)})" for b in e.binds) + ")"
        return _fields(
            pattern(e.head),
            [
                (":elements", _patterns(e.elements, col)),
                (":tests", _exprs(e.tests) if e.tests else None),
                (":binds", binds if e.binds else None),
                (":veracity", expr(e.veracity)),
            ],
        )
    if isinstance(e, Motive):
        return _fields(
            pattern(e.head),
            [
                (":conditions", _patterns(e.conditions, col)),
                (":tests", _exprs(e.tests) if e.tests else None),
                (":utility", expr(e.utility)),
                (":type", e.type),
            ],
        )
    if isinstance(e, Skill) and e.order is not None:
        head = "(" + " ".join([e.name, *(a.name for a in e.args)]) + ")"
        calls = " ".join("(" + " ".join([p.skill, *(expr(t) for t in p.args)]) + ")" for p in e.parts)
        return _fields(head, [(f":{e.order}", f"({calls})"), (":target", _patterns([e.target], col))])
    if isinstance(e, (Skill, Process)):
        head = "(" + " ".join([e.name, *(a.name for a in e.args)]) + ")"
        fields = [(":elements", _patterns(e.elements, col)), (":tests", _exprs(e.tests) if e.tests else None)]
        if isinstance(e, Skill):
            fields += [(":control", _patterns(e.control, col)), (":target", _patterns([e.target], col))]
            if e.integral_limit is not None:
                fields += [(":integral-limit", number(e.integral_limit))]
        else:
            fields += [(":changes", _patterns(e.changes, col))]
        return _fields(head, fields)
    assert isinstance(e, ControlDecl)
    limits = list(e.limits)  # in the order written, each after its attribute
    parts = [e.type]
    for a in e.attrs:
        parts.append(f"^{a}")
        lim = next((x for x in limits if x.attr == a), None)
        if lim is not None:
            limits.remove(lim)
            parts.append(f"({number(lim.lo)} {number(lim.hi)})")
    return "(" + " ".join(parts) + ")"


def section(s: Section) -> str:
    body = "\n\n".join(_indent(element(e), 2) for e in s.elements)
    return f"({s.kind}\n{body})" if body else f"({s.kind})"


def knowledge_file(f: KnowledgeFile) -> str:
    return "\n\n".join(section(s) for s in f.sections) + "\n"


def percept(p: PerceptForm) -> str:
    ident = p.id if isinstance(p.id, str) else "(" + " ".join(p.id) + ")"
    parts = [p.type, "^id", ident]
    for k, v in p.attrs:
        parts += [f"^{k}", number(v) if isinstance(v, float) else str(v)]
    return "(" + " ".join(parts) + ")"


def _indent(text: str, n: int) -> str:
    pad = " " * n
    return "\n".join(pad + line for line in text.splitlines())
