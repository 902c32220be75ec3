"""The builtin functions of the expression language: one table, the single source of their meaning.

Each :class:`Builtin` says, for one function name:

- its **arity** and the **type** of its arguments and result (checked when knowledge is
  lowered, with the location of the call);
- its **scalar** meaning: a Python function on checked arguments, used by the reference
  semantics and to fold constants.  It raises :class:`EvaluationError` where the function is not
  defined (division by zero, log of a negative number);
- its **vector** meaning: the same function elementwise on numpy arrays;
- its **code** and **vcode**: the Python source of one application, from the source of its
  arguments, in the scalar backend's generated code and over numpy arrays in the columnar
  backend's (operators, ``_np`` and the names in ``helpers`` only);
- **may_fail**: whether it can fail on finite arguments of the right type other than by
  overflowing (division, ``sqrt``, ``log``);
- its **NaN rule**, ``absorbs``: which arguments can hide a non-finite value, so that the result
  looks finite when an argument was not (``(min 1 x)`` with ``x`` infinite is 1).  A value that
  is not finite is never a value of the language: the operation that made it fails, and the
  backends check exactly the positions this rule names (and every result).

n-ary arithmetic is a left fold of the binary operation in the written order, and chained
comparisons compare neighbours; every argument is evaluated, left to right, before a function
applies.  Only ``and``, ``or`` (``lazy``) and ``cond`` evaluate some arguments and not others.

Adding a builtin is one entry in :data:`BUILTINS`.
"""

from __future__ import annotations

import enum
import math
import operator
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pug_agent import draws
from pug_agent.errors import InternalError


class Type(enum.Enum):
    """The type of a value, as far as it is known before running."""

    NUM = "a number"
    BOOL = "a truth value"
    NAME = "a name"
    ANY = "an attribute value"  # a number or a name, known only when matched


Value = float | str | bool


class EvaluationError(InternalError):
    """An operation that is not defined on the values of one match (caught where the match is
    evaluated and made a diagnostic; one that escaped would be a bug of pug)."""

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message


def is_number(v: object) -> bool:
    """A number of the language: an int or float, not a bool."""
    return (v.__class__ is float or isinstance(v, (int, float))) and not isinstance(v, bool)


def _show(v: object) -> str:
    if isinstance(v, str):
        return f"the name {v}"
    if isinstance(v, bool):
        return "a truth value"
    return repr(v)


# --------------------------------------------------------------------------- scalar meanings


def _fold(op: Callable[[Any, Any], Any], unit: float | None = None) -> Callable[..., Any]:
    def run(*xs: Any) -> Any:
        if not xs:
            return unit
        out = xs[0]
        for x in xs[1:]:
            out = op(out, x)
        return out

    return run


def _divide(a: float, b: float) -> float:
    if b == 0:
        raise EvaluationError(f"division by zero ({_show(a)} / 0)")
    return a / b


def _sub(*xs: float) -> float:
    return -xs[0] if len(xs) == 1 else _fold(operator.sub)(*xs)


def _div(*xs: float) -> float:
    return _divide(1.0, xs[0]) if len(xs) == 1 else _fold(_divide)(*xs)


def _chain(op: Callable[[Any, Any], bool]) -> Callable[..., bool]:
    def compare(*xs: Any) -> bool:
        return all(op(xs[i], xs[i + 1]) for i in range(len(xs) - 1))

    return compare


def _sqrt(x: float) -> float:
    if x < 0:
        raise EvaluationError(f"square root of a negative number ({_show(x)})")
    return math.sqrt(x)


def _log(x: float) -> float:
    if x <= 0:
        raise EvaluationError(f"log of a number that is not positive ({_show(x)})")
    return math.log(x)


def _exp(x: float) -> float:
    try:
        return math.exp(x)
    except OverflowError:
        raise EvaluationError(f"exp overflows ({_show(x)})") from None


def sign(x: float) -> float:
    return 1.0 if x > 0 else (-1.0 if x < 0 else 0.0)


def _wrap180(deg: float) -> float:
    return (deg + 180.0) % 360.0 - 180.0


def moved(d: float, a: float, m: float) -> tuple[float, float]:
    """Polar position (distance, degrees left) of a point after the agent moves forward by ``m``."""
    rad = math.radians(a)
    x = d * math.cos(rad) - m
    y = d * math.sin(rad)
    return math.hypot(x, y), math.degrees(math.atan2(y, x))


def delta_distance(d: float, a: float, m: float) -> float:
    """``*dd``: change in an object's distance when the agent moves forward by ``m``."""
    return moved(d, a, m)[0] - d


def delta_angle(d: float, a: float, m: float) -> float:
    """``*da``: change in an object's angle (degrees, positive left) when the agent moves by ``m``."""
    return _wrap180(moved(d, a, m)[1] - a)


# --------------------------------------------------------------------------- vector meanings


def _vfold(op: Callable[[Any, Any], Any], unit: float | None = None) -> Callable[..., Any]:
    def run(*xs: Any) -> Any:
        if not xs:
            return unit
        out = xs[0]
        for x in xs[1:]:
            out = op(out, x)
        return out

    return run


def _vsub(*xs: Any) -> Any:
    return np.negative(xs[0]) if len(xs) == 1 else _vfold(np.subtract)(*xs)


def _vdiv(*xs: Any) -> Any:
    return np.divide(1.0, xs[0]) if len(xs) == 1 else _vfold(np.divide)(*xs)


def _vchain(op: Callable[[Any, Any], Any]) -> Callable[..., Any]:
    def run(*xs: Any) -> Any:
        out = op(xs[0], xs[1])
        for i in range(1, len(xs) - 1):
            out = np.logical_and(out, op(xs[i], xs[i + 1]))
        return out

    return run


def vmoved(d: Any, a: Any, m: Any) -> tuple[Any, Any]:
    rad = np.radians(a)
    x = d * np.cos(rad) - m
    y = d * np.sin(rad)
    return np.hypot(x, y), np.degrees(np.arctan2(y, x))


_HALF, _TURN = np.array(180.0), np.array(360.0)  # 0-d: numpy converts a Python float at every call


def vwrap180(x: Any) -> Any:
    return np.remainder(x + _HALF, _TURN) - _HALF


def _vdd(d: Any, a: Any, m: Any) -> Any:
    return vmoved(d, a, m)[0] - d


def _vda(d: Any, a: Any, m: Any) -> Any:
    return vwrap180(vmoved(d, a, m)[1] - a)


# --------------------------------------------------------------------------- code for the scalar backend


def _infix(op: str, unit: str | None = None, unary: str | None = None) -> Callable[[Sequence[str]], str]:
    def code(args: Sequence[str]) -> str:
        if not args:
            assert unit is not None
            return unit
        if len(args) == 1:
            return f"({unary}{args[0]})" if unary is not None else args[0]
        out = args[0]
        for a in args[1:]:
            out = f"({out} {op} {a})"
        return out

    return code


def _compare(op: str) -> Callable[[Sequence[str]], str]:
    def code(args: Sequence[str]) -> str:
        if len(args) == 2:
            return f"({args[0]} {op} {args[1]})"
        return "(" + " and ".join(f"({args[i]} {op} {args[i + 1]})" for i in range(len(args) - 1)) + ")"

    return code


def _call(name: str) -> Callable[[Sequence[str]], str]:
    return lambda args: f"{name}({', '.join(args)})"


def _minmax(op: str, helper: str) -> Callable[[Sequence[str]], str]:
    """``(min a b)`` as ``(b if b < a else a)`` (what Python's ``min`` returns); a left fold beyond two."""

    def code(args: Sequence[str]) -> str:
        if len(args) == 1:
            return args[0]
        if len(args) == 2:
            a, b = args
            return f"({b} if {b} {op} {a} else {a})"
        out = args[0]
        for a in args[1:]:
            out = f"{helper}({out}, {a})"
        return out

    return code


def _divide_code(args: Sequence[str]) -> str:
    return f"(1.0 / {args[0]})" if len(args) == 1 else _infix("/")(args)


def _vcall(name: str) -> Callable[[Sequence[str]], str]:
    return lambda args: f"{name}({', '.join(args)})"


def _vfoldcall(name: str, unit: str) -> Callable[[Sequence[str]], str]:
    """``name(a, b)`` folded left over the arguments: ``_np.minimum(_np.minimum(a, b), c)``."""

    def code(args: Sequence[str]) -> str:
        if not args:
            return unit
        out = args[0]
        for a in args[1:]:
            out = f"{name}({out}, {a})"
        return out

    return code


def _vcompare(op: str) -> Callable[[Sequence[str]], str]:
    def code(args: Sequence[str]) -> str:
        pairs = [f"({args[i]} {op} {args[i + 1]})" for i in range(len(args) - 1)]
        out = pairs[0]
        for p in pairs[1:]:
            out = f"_np.logical_and({out}, {p})"
        return out

    return code


def _sign_code(args: Sequence[str]) -> str:
    (a,) = args
    return f"(1.0 if {a} > 0.0 else (-1.0 if {a} < 0.0 else 0.0))"


# --------------------------------------------------------------------------- the table


@dataclass(frozen=True, slots=True, eq=False)  # compared by identity: one object per name
class Builtin:
    name: str
    min_args: int
    max_args: int | None  # None: any number
    arg: Type  # what every argument must be (ANY: numbers or names, compared)
    result: Type
    scalar: Callable[..., Value]
    vector: Callable[..., Any]
    code: Callable[[Sequence[str]], str]
    vcode: Callable[[Sequence[str]], str]  # numpy source of one application over arrays
    may_fail: bool = False  # can fail on finite arguments of the right type, overflow aside
    absorbs: str = "none"  # "none", "all", or "divisor" (every argument but the first, or the only one)
    lazy: bool = False  # and, or: arguments after the deciding one are not evaluated
    atoms: bool = False  # its code repeats an argument: arguments must be plain names or numbers
    helpers: Mapping[str, Callable[..., Any]] = field(default_factory=dict)
    doc: str = ""
    # a random draw (pug_agent.draws): lowered with its site and its rule's arguments after the
    # written arguments, allowed in a skill's :control and a process's :changes only, never folded
    draw: bool = False

    def arity_text(self) -> str:
        if self.max_args == self.min_args:
            n = self.min_args
            return f"{n} argument{'s' if n != 1 else ''}"
        if self.max_args is None:
            return f"at least {self.min_args} argument{'s' if self.min_args != 1 else ''}"
        return f"{self.min_args} to {self.max_args} arguments"

    def written(self, i: int) -> bool:
        """Is argument ``i`` one the knowledge wrote?  A draw's site and instance, which lowering
        appends, are not: they are never checked as the written ones are (a number, not a name)."""
        return not self.draw or i < (self.max_args or 0)

    def absorbing(self, i: int, n: int) -> bool:
        """Can argument ``i`` of ``n`` hide a non-finite value from the result?"""
        if self.absorbs == "all":
            return True
        if self.absorbs == "divisor":
            return i > 0 or n == 1
        return False


def _fmin(a: float, b: float) -> float:
    return b if b < a else a


def _fmax(a: float, b: float) -> float:
    return b if b > a else a


_NUM, _BOOL, _ANY = Type.NUM, Type.BOOL, Type.ANY


def _b(name: str, lo: int, hi: int | None, arg: Type, result: Type, scalar: Callable[..., Value],
       vector: Callable[..., Any], code: Callable[[Sequence[str]], str],
       vcode: Callable[[Sequence[str]], str], **more: Any) -> Builtin:  # fmt: skip
    return Builtin(name, lo, hi, arg, result, scalar, vector, code, vcode, **more)


# fmt: off
BUILTINS: Mapping[str, Builtin] = {
    b.name: b
    for b in [
        _b("+", 0, None, _NUM, _NUM, _fold(operator.add, 0.0), _vfold(np.add, 0.0),
           _infix("+", "0.0"), _infix("+", "0.0"), doc="sum; (+) is 0"),
        _b("-", 1, None, _NUM, _NUM, _sub, _vsub, _infix("-", None, "-"), _infix("-", None, "-"),
           doc="difference; (- x) is -x"),
        _b("*", 0, None, _NUM, _NUM, _fold(operator.mul, 1.0), _vfold(np.multiply, 1.0),
           _infix("*", "1.0"), _infix("*", "1.0"), doc="product; (*) is 1"),
        _b("/", 1, None, _NUM, _NUM, _div, _vdiv, _divide_code, _divide_code, may_fail=True,
           absorbs="divisor", doc="quotient; (/ x) is 1/x; fails on division by zero"),
        _b("<", 2, None, _NUM, _BOOL, _chain(operator.lt), _vchain(np.less), _compare("<"),
           _vcompare("<"), absorbs="all", atoms=True, doc="chained: (< a b c) is a < b and b < c"),
        _b(">", 2, None, _NUM, _BOOL, _chain(operator.gt), _vchain(np.greater), _compare(">"),
           _vcompare(">"), absorbs="all", atoms=True),
        _b("<=", 2, None, _NUM, _BOOL, _chain(operator.le), _vchain(np.less_equal), _compare("<="),
           _vcompare("<="), absorbs="all", atoms=True),
        _b(">=", 2, None, _NUM, _BOOL, _chain(operator.ge), _vchain(np.greater_equal), _compare(">="),
           _vcompare(">="), absorbs="all", atoms=True),
        _b("=", 2, None, _ANY, _BOOL, _chain(operator.eq), _vchain(np.equal), _compare("=="),
           _vcompare("=="), absorbs="all", atoms=True, doc="numbers or names"),
        _b("/=", 2, None, _ANY, _BOOL, _chain(operator.ne), _vchain(np.not_equal), _compare("!="),
           _vcompare("!="), absorbs="all", atoms=True, doc="numbers or names; neighbours differ"),
        _b("not", 1, 1, _BOOL, _BOOL, operator.not_, np.logical_not, lambda a: f"(not {a[0]})",
           _vcall("_np.logical_not")),
        _b("and", 0, None, _BOOL, _BOOL, lambda *xs: all(xs), _vfold(np.logical_and, True),
           lambda a: "(" + " and ".join(a) + ")" if a else "True", _vfoldcall("_np.logical_and", "True"),
           lazy=True, doc="(and) is true; stops at the first false argument"),
        _b("or", 0, None, _BOOL, _BOOL, lambda *xs: any(xs), _vfold(np.logical_or, False),
           lambda a: "(" + " or ".join(a) + ")" if a else "False", _vfoldcall("_np.logical_or", "False"),
           lazy=True, doc="(or) is false; stops at the first true argument"),
        _b("abs", 1, 1, _NUM, _NUM, abs, np.abs, _call("abs"), _vcall("_np.abs")),
        _b("min", 1, None, _NUM, _NUM, _fold(_fmin), _vfold(np.minimum), _minmax("<", "_min"),
           _vfoldcall("_np.minimum", ""), absorbs="all", atoms=True, helpers={"_min": _fmin},
           doc="(min x) is x"),
        _b("max", 1, None, _NUM, _NUM, _fold(_fmax), _vfold(np.maximum), _minmax(">", "_max"),
           _vfoldcall("_np.maximum", ""), absorbs="all", atoms=True, helpers={"_max": _fmax},
           doc="(max x) is x"),
        _b("sqrt", 1, 1, _NUM, _NUM, _sqrt, np.sqrt, _call("_sqrt"), _vcall("_np.sqrt"), may_fail=True,
           helpers={"_sqrt": math.sqrt}, doc="fails on a negative number"),
        _b("exp", 1, 1, _NUM, _NUM, _exp, np.exp, _call("_exp"), _vcall("_np.exp"), absorbs="all",
           helpers={"_exp": math.exp}, doc="fails when it overflows"),
        _b("log", 1, 1, _NUM, _NUM, _log, np.log, _call("_log"), _vcall("_np.log"), may_fail=True,
           helpers={"_log": math.log}, doc="natural log; fails unless positive"),
        _b("sign", 1, 1, _NUM, _NUM, sign, np.sign, _sign_code, _vcall("_np.sign"), absorbs="all",
           atoms=True),
        _b("normal", 2, 2, _NUM, _NUM, draws.normal, draws.vnormal, _call("_normal"),
           _call("_vnormal"), absorbs="none", helpers={"_normal": draws.normal, "_vnormal": draws.vnormal},
           draw=True,
           doc="a normal draw of mean and standard deviation (its mean when not sampling)"),
        _b("uniform", 2, 2, _NUM, _NUM, draws.uniform, draws.vuniform, _call("_uniform"),
           _call("_vuniform"), absorbs="none",
           helpers={"_uniform": draws.uniform, "_vuniform": draws.vuniform}, draw=True,
           doc="a uniform draw from lo (included) to hi (its middle when not sampling)"),
        _b("*dd", 3, 3, _NUM, _NUM, delta_distance, _vdd, _call("_dd"), _call("_vdd"), absorbs="all",
           helpers={"_dd": delta_distance, "_vdd": _vdd},
           doc="change of distance of a point at (distance, angle) when the agent moves forward"),
        _b("*da", 3, 3, _NUM, _NUM, delta_angle, _vda, _call("_da"), _call("_vda"), absorbs="all",
           helpers={"_da": delta_angle, "_vda": _vda},
           doc="change of angle (degrees, positive left) of that point, within [-180, 180)"),
    ]
}
# fmt: on
