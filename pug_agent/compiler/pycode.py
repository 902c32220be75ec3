"""Python code for IR expressions: what the scalar backend's generated functions compute with.

:class:`ExprCode` turns one expression into Python source (an expression, plus the statements it
needs), following the reference semantics exactly where it matters:

- operators and the builtin table's ``code`` only; constants through the namespace;
- ``and``, ``or`` and ``cond`` evaluate what the reference evaluates and nothing more;
- wherever the reference would fail, the code raises: Python itself raises for division by
  zero, a math domain error, an overflowing ``exp`` and most operations on a name; the code adds
  a type guard where Python would silently accept names (``"a" + "b"``, ``"a" < "b"``), and a
  finiteness check (``x - x`` is 0 only for a finite number) where an overflow could otherwise
  go unseen: at an argument that can hide it (the builtin's NaN rule) and at every result, each
  only when the expression could be non-finite at all (:func:`bound`).

A raise never decides anything: the generated function catches it and hands that match to the
reference (the slow path), which gives the true result or the diagnostic.  So the fast code
must raise whenever the reference fails, and agree with it whenever it does not raise.
"""

from __future__ import annotations

import math
import re
import sys
from collections.abc import Callable, Iterable

from pug_agent.compiler import ir
from pug_agent.compiler.builtins import Type
from pug_agent.compiler.codegen import Lines, Namespace, literal
from pug_agent.errors import InternalError

MISSING = object()  # an attribute an entity does not have (``_M`` in generated code)

MAXF = sys.float_info.max
NUM, BOOL, NAME, ANY = Type.NUM, Type.BOOL, Type.NAME, Type.ANY
_ATOM = re.compile(r"[A-Za-z_][A-Za-z0-9_]*|\(?-?[0-9][0-9.e+-]*\)?")
RADIANS = math.pi / 180.0  # what math.radians multiplies by
DEGREES = 180.0 / math.pi  # and math.degrees
PURE_COND_CLAUSES = 6  # a cond of plain expressions becomes one nested conditional up to this size
MAX_INLINE_PARENS = 24  # deeper inline code is split into temporaries


class Fail(InternalError):  # noqa: N818  # a signal to take the slow path, never an error of its own
    """Raised by generated code where the reference may fail: that match takes the slow path (one
    that escaped would be a bug of pug: hence an :class:`InternalError`)."""

    def __init__(self, message: str = "generated code left for the careful path") -> None:
        super().__init__(message)


def bound(e: ir.Expr) -> float:
    """An upper bound of ``abs(e)`` over finite inputs (every variable holds a finite number or a
    name): above the largest float, ``e`` may be infinite or NaN without any error raised."""
    if isinstance(e, ir.Const):
        return abs(e.value) if isinstance(e.value, float) else 0.0
    if isinstance(e, ir.Var):
        return MAXF
    if isinstance(e, ir.Cond):
        return max([bound(v) for _, v in e.clauses] + [bound(e.default)])
    name, args = e.fn.name, e.args
    if e.fn.result is BOOL:
        return 1.0
    bs = [bound(a) for a in args]
    if name in ("+", "-"):
        return sum(bs)
    if name == "*":
        return math.prod(bs)
    if name == "/":
        divisors = args[1:] if len(args) > 1 else ()
        if len(args) == 1 or not all(isinstance(d, ir.Const) and d.value != 0.0 for d in divisors):
            return math.inf
        return bs[0] / math.prod(abs(d.value) for d in divisors)  # type: ignore[union-attr,arg-type]  # the divisors were just checked to be nonzero constants
    if name in ("abs", "min", "max"):
        return max(bs)
    if name == "sign":
        return 1.0
    if name == "sqrt":
        return math.sqrt(bs[0]) if math.isfinite(bs[0]) else math.inf
    if name == "exp":
        return MAXF  # math.exp raises when it overflows
    if name == "log":
        return 710.0
    if name == "*da":
        return 180.0
    return math.inf  # *dd and anything new: may overflow


def may_overflow(e: ir.Expr) -> bool:
    return not isinstance(e, (ir.Const, ir.Var)) and not bound(e) <= MAXF


def is_atom(code: str) -> bool:
    return _ATOM.fullmatch(code) is not None


class Block:
    """Statements in one straight line of control, the names known to hold floats there, and the
    displacements (``*dd``, ``*da``) already computed there."""

    __slots__ = ("floats", "lines", "moved")

    def __init__(
        self, floats: set[str] | None = None, moved: dict[tuple[str, ...], tuple[str, str]] | None = None
    ) -> None:
        self.lines = Lines()
        self.floats: set[str] = set(floats or ())
        self.moved: dict[tuple[str, ...], tuple[str, str]] = dict(moved or {})

    def child(self) -> Block:
        return Block(self.floats, self.moved)

    def add(self, text: str) -> None:
        self.lines.add(text)

    def nest(self, header: str, body: Block) -> None:
        """``header`` then ``body`` indented (``body`` may still grow; ``pass`` is added first)."""
        self.lines.add(header)
        self.lines.extend(body.lines, 1)


class Steady:
    """What a loop's code computes once, before the loop: the expressions over locals the loop
    never assigns (``names``, each a float) and numbers, by builtins that cannot fail on finite
    numbers and do not draw, each written once into ``before`` (``made``: its code, the local
    holding it)."""

    __slots__ = ("before", "checked", "made", "names")

    def __init__(self, names: Iterable[str]) -> None:
        self.names = frozenset(names)
        self.before = Block(set(self.names))  # the locals of a working array's columns: floats
        self.made: dict[str, str] = {}
        self.checked: set[str] = set()  # made locals checked finite (before the loop, once)

    def holds(self, e: ir.Expr, slot: Callable[[int], str]) -> bool:
        """Is ``e`` the same at every step of the loop, and safe to compute before it?"""
        if isinstance(e, ir.Const):
            return True
        if isinstance(e, ir.Var):
            return slot(e.slot) in self.names
        if isinstance(e, ir.Call):
            fn = e.fn
            if fn.lazy or fn.draw or fn.may_fail or fn.name in ("*dd", "*da"):
                return False
            return all(self.holds(a, slot) for a in e.args)
        return False


class ExprCode:
    """Python source for the expressions of one generated function."""

    def __init__(self, ns: Namespace, slot: Callable[[int], str], fresh: Callable[[str], str]) -> None:
        self.ns = ns
        self.slot = slot  # the local that holds a slot
        self.fresh = fresh  # a new local name
        self.steady: Steady | None = None  # a loop's: what to compute before it
        ns.helper("_E", Fail)
        ns.helper("_M", MISSING)
        for hname, fn in (
            ("_cos", math.cos),
            ("_sin", math.sin),
            ("_hypot", math.hypot),
            ("_atan2", math.atan2),
        ):
            ns.helper(hname, fn)

    # ------------------------------------------------------------------ pieces

    def const(self, value: float | str | bool) -> str:
        if value is True or value is False:
            return repr(value)
        if isinstance(value, float):
            return literal(value)
        return self.ns.const(value)

    def atom(self, code: str, blk: Block, *, force: bool = False) -> str:
        if not force and is_atom(code):
            return code
        t = self.fresh("t")
        blk.add(f"{t} = {code}")
        return t

    def guard_float(self, code: str, blk: Block) -> str:
        """``code`` as a name checked to hold a float (a name raises :class:`Fail`)."""
        if code in blk.floats:
            return code
        x = self.atom(code, blk)
        if not _is_literal(x):
            blk.add(f"if {x}.__class__ is not float: raise _E")
            blk.floats.add(x)
        return x

    def floaty(self, e: ir.Expr, code: str, blk: Block) -> bool:
        """Is ``e`` (as ``code``) sure to be a float, not a name?"""
        if code in blk.floats or _is_literal(code):
            return True
        if isinstance(e, ir.Var):
            return e.type is NUM
        if isinstance(e, ir.Const):
            return isinstance(e.value, float)
        if isinstance(e, ir.Cond):
            return all(self.floaty(v, "", blk) for _, v in e.clauses) and self.floaty(e.default, "", blk)
        return e.type is NUM  # every numeric call is guarded into a float

    # ------------------------------------------------------------------ expressions

    def gen(self, e: ir.Expr, blk: Block) -> str:
        """Python source of ``e``, after the statements it needs are added to ``blk``."""
        if isinstance(e, ir.Const):
            return self.const(e.value)
        if isinstance(e, ir.Var):
            return self.slot(e.slot)
        if isinstance(e, ir.Cond):
            return self.cond(e, blk)
        if e.fn.lazy:
            return self.lazy(e, blk)
        steady = self.steady
        if steady is not None and blk is not steady.before and steady.holds(e, self.slot):
            code = self.gen(e, steady.before)  # its statements and its code, before the loop
            if is_atom(code):
                return code
            got = steady.made.get(code)
            if got is None:
                got = steady.made[code] = self.fresh("h")
                steady.before.add(f"{got} = {code}")
            return got
        fn, n = e.fn, len(e.args)
        codes: list[str] = []
        for i, a in enumerate(e.args):
            x = self.gen(a, blk)
            if fn.absorbing(i, n) and may_overflow(a):
                x = self.atom(x, blk, force=not is_atom(x))
                if steady is not None and x in steady.made.values():  # checked once, before the loop
                    if x not in steady.checked:
                        steady.checked.add(x)
                        steady.before.add(f"if {x} - {x}: raise _E")
                else:
                    blk.add(f"if {x} - {x}: raise _E")  # inf or NaN, or a name (TypeError)
                blk.floats.add(x)
            elif (fn.atoms or x.count("(") > MAX_INLINE_PARENS) and not is_atom(x):
                x = self.atom(x, blk)
            codes.append(x)
        if fn.arg is NUM:
            self._names_raise(e, codes, blk)
        if fn.name in ("*dd", "*da"):
            return self._displacement(fn.name, codes, blk)
        return fn.code(codes)

    def _displacement(self, name: str, codes: list[str], blk: Block) -> str:
        """``*dd`` and ``*da`` inline, the displacement they share computed once per block: the
        same arithmetic as :func:`~pug_agent.compiler.builtins.moved`, operation for operation."""
        d, a, m = (self.atom(c, blk) for c in codes)
        got = blk.moved.get((d, a, m))
        if got is None:
            r, x, y, dist, ang = (self.fresh("t") for _ in range(5))
            blk.add(f"{r} = {a} * {literal(RADIANS)}")
            blk.add(f"{x} = {d} * _cos({r}) - {m}")
            blk.add(f"{y} = {d} * _sin({r})")
            blk.add(f"{dist} = _hypot({x}, {y})")
            blk.add(f"{ang} = _atan2({y}, {x}) * {literal(DEGREES)}")
            got = blk.moved[(d, a, m)] = (dist, ang)
        dist, ang = got
        if name == "*dd":
            return f"({dist} - {d})"
        return f"(({ang} - {a} + 180.0) % 360.0 - 180.0)"

    def _names_raise(self, e: ir.Call, codes: list[str], blk: Block) -> None:
        """Guard arguments where Python would accept names silently: a one-argument ``+``, ``*``,
        ``min``, ``max`` (passes them through), ``+``, ``min``, ``max`` of names only, a comparison
        of two names, every argument of a chained comparison (Python stops at the first that
        fails; the reference checks them all).  Everywhere else a name meets a float and Python
        raises by itself."""
        name, n = e.fn.name, len(codes)
        fl = [self.floaty(a, c, blk) for a, c in zip(e.args, codes, strict=True)]
        if n == 1 and name in ("+", "*", "min", "max"):
            if not fl[0]:
                codes[0] = self.guard_float(codes[0], blk)
        elif name in ("+", "min", "max") and n >= 2 and not any(fl):
            codes[0] = self.guard_float(codes[0], blk)
        elif e.fn.result is BOOL and n == 2:
            if not fl[0] and not fl[1]:
                codes[0] = self.guard_float(codes[0], blk)
        elif e.fn.result is BOOL:  # a chain stops at the first comparison that fails: guard them all
            for i in range(n):
                if not fl[i]:
                    codes[i] = self.guard_float(codes[i], blk)

    def lazy(self, e: ir.Call, blk: Block) -> str:
        is_and = e.fn.name == "and"
        if not e.args:
            return "True" if is_and else "False"
        first = self.gen(e.args[0], blk)
        rest: list[tuple[Block, str]] = []
        for a in e.args[1:]:
            ch = blk.child()
            rest.append((ch, self.gen(a, ch)))
        if all(not ch.lines for ch, _ in rest):
            return e.fn.code([first, *(x for _, x in rest)])
        t = self.fresh("t")
        blk.add(f"{t} = {first}")
        for ch, x in rest:
            ch.add(f"{t} = {x}")
            blk.nest(f"if {t}:" if is_and else f"if not {t}:", ch)
        return t

    def cond(self, e: ir.Cond, blk: Block) -> str:
        parts: list[tuple[Block, str, Block, str]] = []
        for test, value in e.clauses:
            tb, vb = blk.child(), blk.child()
            parts.append((tb, self.gen(test, tb), vb, self.gen(value, vb)))
        db = blk.child()
        dc = self.gen(e.default, db)
        if (
            len(parts) <= PURE_COND_CLAUSES
            and all(not tb.lines and not vb.lines for tb, _, vb, _ in parts)
            and not db.lines
        ):
            out = dc
            for _, tc, _, vc in reversed(parts):
                out = f"({vc} if {tc} else {out})"
            return out
        t = self.fresh("t")
        blk.add(f"{t} = _M")  # no clause chosen yet
        for tb, tc, vb, vc in parts:
            body = Block()
            body.lines.extend(tb.lines)
            then = Block()
            then.lines.extend(vb.lines)
            then.add(f"{t} = {vc}")
            body.nest(f"if {tc}:", then)
            blk.nest(f"if {t} is _M:", body)
        last = Block()
        last.lines.extend(db.lines)
        last.add(f"{t} = {dc}")
        blk.nest(f"if {t} is _M:", last)
        return t

    # ------------------------------------------------------------------ values a rule produces

    def number(self, e: ir.Expr, blk: Block) -> str:
        """A veracity, utility, control or change: a finite float, else :class:`Fail` (a name)."""
        x = self.gen(e, blk)
        need_type = not self.floaty(e, x, blk)
        need_finite = may_overflow(e)
        x = self.atom(x, blk)
        if need_type:
            blk.add(f"if {x}.__class__ is not float: raise _E")
        if need_finite:
            blk.add(f"if {x} - {x}: raise _E")
        return x

    def value(self, e: ir.Expr, blk: Block) -> str:
        """A head attribute or a bind: a finite number or a name (a name may stand where ANY)."""
        x = self.gen(e, blk)
        if e.type is NUM:
            if not self.floaty(e, x, blk):
                x = self.guard_float(x, blk)
            if may_overflow(e):
                x = self.atom(x, blk)
                blk.add(f"if {x} - {x}: raise _E")
        elif may_overflow(e):
            x = self.atom(x, blk)
            blk.add(f"if {x}.__class__ is float and {x} - {x}: raise _E")
        return x

    def ident(self, spec: ir.IdSpec, blk: Block) -> str:
        """The id a head or output names: names only (a number raises :class:`Fail`)."""
        parts = []
        for t in spec.terms:
            if isinstance(t, ir.Const):
                if not isinstance(t.value, str):
                    raise InternalError("an id term that is a number")  # the form builder refuses them
                parts.append(self.const(t.value))
                continue
            x = self.slot(t.slot)
            if t.type is not NAME:
                blk.add(f"if {x}.__class__ is not str: raise _E")
            parts.append(x)
        if spec.compound:
            return "(" + ", ".join(parts) + ("," if len(parts) == 1 else "") + ")"
        return parts[0]


def _is_literal(code: str) -> bool:
    return code in ("True", "False") or (bool(code) and (code[0].isdigit() or code.startswith("(-")))
