"""Numpy code for IR expressions: the columnar backend's kernels, and its careful evaluator.

A *kernel* is one generated function computing, for the rules sharing a join, every value a
step needs over arrays of shape (batch, matches): veracities (clamped), utilities, controls,
changes, numeric head attributes and each rule's mask of matches whose tests hold.  Its inputs
are the variables' arrays (numbers gathered from the working array, or the codes of names),
each once however many rules read it; a subexpression two rules share is computed once.
Every function applies to whole arrays: ``cond`` is ``where``, and ``and``/``or`` evaluate all
their arguments, so the kernel runs with numpy's floating-point errors raising: a value that is
not finite anywhere, even where the reference would not evaluate it, stops the kernel, and
:func:`careful` evaluates those rules again, tracking exactly where the reference fails.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pug_agent.compiler import ir
from pug_agent.compiler.builtins import BUILTINS, Type, vmoved, vwrap180
from pug_agent.compiler.codegen import Lines, Namespace, compile_source, literal
from pug_agent.compiler.ground import NUM, STATIC, Unsupported

Place = tuple[object, ...]


@dataclass
class KernelMember:
    """What the kernel needs to know of one rule on the group's join."""

    rule: ir.Rule
    places: dict[int, Place]  # slots bound by elements (and arguments): where their values come from
    kinds: dict[int, str]  # NUM or STATIC per such slot
    masked: bool  # it has conditions on numbers from the join (an input mask)
    outputs: list[tuple[str, ir.Expr]] = field(default_factory=list)  # (what, expression) it returns


@dataclass
class Kernel:
    source: str
    fn: Callable[..., Any]
    inputs: list[Place]  # the inputs, in order: ("in", place), ("mask", i), ("name", value)
    unmasked: list[bool] = field(default_factory=list)  # per member: its mask is always True


def member_outputs(rule: ir.Rule, kinds: dict[int, str]) -> list[tuple[str, ir.Expr]]:
    """The values a kernel returns for a rule: value first, then numeric attributes of outputs."""
    out: list[tuple[str, ir.Expr]] = []
    if rule.value is not None:
        out.append(("value", rule.value))
    if rule.head is not None:
        for name, e in rule.head.attrs:
            if not (isinstance(e, ir.Var) and kinds.get(e.slot) == STATIC) and e.type is not Type.NAME:
                out.append((name, e))
    for o in rule.outputs:
        for name, e in o.attrs:
            out.append((name, e))
    return out


class KernelCode:
    def __init__(self, ns: Namespace, members: list[KernelMember]) -> None:
        self.ns = ns
        self.members = members
        self.lines = Lines()
        self.memo: dict[object, str] = {}
        self.inputs: list[Place] = []
        self.unmasked: list[bool] = []
        self.count = 0

    def temp(self) -> str:
        self.count += 1
        return f"t{self.count}"

    def input(self, key: Place) -> str:
        if key not in self.inputs:
            self.inputs.append(key)
        return f"p{self.inputs.index(key)}"

    # ------------------------------------------------------------------ expressions

    def key(self, e: ir.Expr, m: KernelMember, binds: dict[int, object]) -> object:
        """A structural key of ``e``, variables named by where their values come from."""
        if isinstance(e, ir.Const):
            return ("c", type(e.value), e.value)
        if isinstance(e, ir.Var):
            if e.slot in binds:
                return binds[e.slot]
            return ("in", m.places[e.slot]) if e.slot in m.places else ("slot", id(m), e.slot)
        if isinstance(e, ir.Cond):
            return ("cond", tuple((self.key(t, m, binds), self.key(v, m, binds)) for t, v in e.clauses),
                    self.key(e.default, m, binds))  # fmt: skip
        return (e.fn.name, tuple(self.key(a, m, binds) for a in e.args))

    def kind(self, e: ir.Expr, m: KernelMember) -> str:
        if isinstance(e, ir.Var) and m.kinds.get(e.slot) == STATIC:
            return STATIC
        if isinstance(e, ir.Const) and isinstance(e.value, str):
            return STATIC
        return NUM

    def gen(self, e: ir.Expr, m: KernelMember, binds: dict[int, object], names: dict[int, str]) -> str:
        k = self.key(e, m, binds)
        got = self.memo.get(k)
        if got is not None:
            return got
        if isinstance(e, ir.Const):
            if isinstance(e.value, bool):
                return repr(e.value)
            if isinstance(e.value, str):
                return self.input(("name", e.value))
            return literal(e.value)
        if isinstance(e, ir.Var):
            if e.slot in names:
                return names[e.slot]
            if e.slot in m.places:
                return self.input(("in", m.places[e.slot]))
            raise Unsupported(f"{m.rule.title()}: {e.name} has no value here")
        if isinstance(e, ir.Cond):
            out = self.gen(e.default, m, binds, names)
            for test, value in reversed(e.clauses):
                out = (
                    f"_np.where({self.gen(test, m, binds, names)}, {self.gen(value, m, binds, names)}, {out})"
                )
        else:
            fn = e.fn
            args = [self.gen(a, m, binds, names) for a in e.args]  # every argument, failures and all
            if fn.arg is Type.ANY and len({self.kind(a, m) for a in e.args}) > 1:
                out = "False" if fn.name == "=" else "True"  # a number never equals a name
            elif fn.name in ("*dd", "*da"):
                out = self._displacement(fn.name, args, tuple(self.key(a, m, binds) for a in e.args))
            else:
                out = fn.vcode(args)
        t = self.temp()
        self.lines.add(f"{t} = {out}")
        self.memo[k] = t
        return t

    def _displacement(self, name: str, args: list[str], key: tuple[object, ...]) -> str:
        """``*dd`` and ``*da`` of the same arguments share one displacement (the arithmetic of
        ``_vdd`` and ``_vda``, operation for operation)."""
        got = self.memo.get(("moved", key))
        if got is None:
            got = self.temp()
            self.lines.add(f"{got} = _vmoved({', '.join(args)})")
            self.memo[("moved", key)] = got
        d, a, _ = args
        if name == "*dd":
            return f"({got}[0] - {d})"
        return f"_vwrap180({got}[1] - {a})"

    # ------------------------------------------------------------------ the kernel

    def source(self, name: str) -> str:
        returns = ["(" + "".join(f"{o}, " for o in outs) + f"), {mask}" for outs, mask, _ in self.emit()]
        head = Lines()
        params = ", ".join(f"p{i}" for i in range(len(self.inputs)))
        head.add(f"def {name}({params}):")
        head.extend(self.lines, 1)
        head.add("return (" + "".join(f"({r}), " for r in returns) + ")", 1)
        return head.text()

    def emit(self) -> list[tuple[list[str], str, list[str]]]:
        """The lines computing every member's values (into ``lines``); per member, the code of
        its values, of its mask and of its binds (which may fail though no value reads them)."""
        returns = []
        for i, m in enumerate(self.members):
            binds: dict[int, object] = {}
            names: dict[int, str] = {}
            mask = self.input(("mask", i)) if m.masked else "True"
            steps = [s for part in (m.rule.join.before, *m.rule.join.after) for s in part]
            for s in steps:
                if isinstance(s, ir.Bind):
                    if s.expr.type is Type.NAME or self.kind(s.expr, m) == STATIC:
                        raise Unsupported(f"{m.rule.title()}: a bind of a name")
                    code = self.gen(s.expr, m, binds, names)
                    binds[s.slot] = self.key(s.expr, m, binds)
                    names[s.slot] = code
                else:
                    code = self.gen(s.expr, m, binds, names)
                    mask = code if mask == "True" else self._and(mask, code)
            outs = []
            for what, e in m.outputs:
                code = self.gen(e, m, binds, names)
                if what == "value" and m.rule.kind is ir.Kind.CONCEPT:
                    t = self.temp()
                    self.lines.add(f"{t} = _np.minimum(_np.maximum({code}, 0.0), 1.0)")
                    code = t
                outs.append(code)
            returns.append((outs, mask, list(names.values())))
            self.unmasked.append(mask == "True")
        return returns

    def _and(self, a: str, b: str) -> str:
        t = self.temp()
        self.lines.add(f"{t} = _np.logical_and({a}, {b})")
        return t


def kernel(ns: Namespace, members: list[KernelMember], name: str) -> Kernel:
    """Generate and compile one kernel for the rules of a group."""
    ns.helper("_np", np)
    ns.helper("_vmoved", vmoved)
    ns.helper("_vwrap180", vwrap180)
    for b in BUILTINS.values():
        for hname, fn in b.helpers.items():
            ns.helper(hname, fn)
    code = KernelCode(ns, members)
    text = code.source(name)
    scope = compile_source(text, ns.values, f"<pug kernel {name}>")
    return Kernel(text, scope[name], code.inputs, code.unmasked)


# --------------------------------------------------------------------------- the careful evaluator


class Careful:
    """Evaluate expressions over arrays and find where each fails as the reference would: an
    argument that fails, or a result that is not a finite number, where the expression is
    evaluated at all (``reach``: ``and``, ``or`` and ``cond`` evaluate only some arguments)."""

    def __init__(self, env: dict[int, Any], kinds: dict[int, str], name_code: Callable[[str], int]) -> None:
        self.env = env
        self.kinds = kinds
        self.name_code = name_code

    def kind(self, e: ir.Expr) -> str:
        if isinstance(e, ir.Var) and self.kinds.get(e.slot) == STATIC:
            return STATIC
        if isinstance(e, ir.Const) and isinstance(e.value, str):
            return STATIC
        return NUM

    def __call__(self, e: ir.Expr, reach: Any) -> tuple[Any, Any]:
        if isinstance(e, ir.Const):
            return (self.name_code(e.value) if isinstance(e.value, str) else e.value), False
        if isinstance(e, ir.Var):
            return self.env[e.slot], False
        with np.errstate(all="ignore"):
            if isinstance(e, ir.Cond):
                return self._cond(e, reach)
            fn = e.fn
            if fn.lazy:
                return self._lazy(e, reach)
            values = []
            bad: Any = False
            for a in e.args:
                av, abad = self(a, reach)
                values.append(av)
                bad = np.logical_or(bad, abad)
            if fn.arg is Type.ANY and len({self.kind(a) for a in e.args}) > 1:
                return fn.name != "=", bad  # a number never equals a name
            out = fn.vector(*values)
            if fn.result is Type.NUM:
                bad = np.logical_or(bad, np.logical_and(reach, np.logical_not(np.isfinite(out))))
            return out, bad

    def _cond(self, e: ir.Cond, reach: Any) -> tuple[Any, Any]:
        bad: Any = False
        undecided = reach
        chosen: list[tuple[Any, Any]] = []
        for t, v in e.clauses:
            tv, tbad = self(t, undecided)
            bad = np.logical_or(bad, tbad)
            here = np.logical_and(undecided, tv)
            vv, vbad = self(v, here)
            bad = np.logical_or(bad, vbad)
            chosen.append((here, vv))
            undecided = np.logical_and(undecided, np.logical_not(tv))
        dv, dbad = self(e.default, undecided)
        bad = np.logical_or(bad, dbad)
        out = dv
        for here, vv in reversed(chosen):
            out = np.where(here, vv, out)
        return out, bad

    def _lazy(self, e: ir.Call, reach: Any) -> tuple[Any, Any]:
        stop = e.fn.name == "or"
        undecided = reach
        result: Any = not stop
        bad: Any = False
        for a in e.args:
            av, abad = self(a, undecided)
            bad = np.logical_or(bad, abad)
            decided = np.logical_and(undecided, av if stop else np.logical_not(av))
            result = np.where(decided, stop, result)
            undecided = np.logical_and(undecided, np.logical_not(decided))
        return result, bad
