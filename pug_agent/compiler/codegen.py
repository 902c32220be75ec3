"""Python source generated from the IR, and the one place it is compiled.

The rules that keep generated code safe, as in Jinja2's compiler and ``dataclasses``:

- no text of a knowledge or percept file ever enters the source: every identifier is made
  here (``s3``, ``t12``, ``K4`` ...); numbers are written as the ``repr`` of a finite float
  (or a small whole number the compiler chose: a count, an index); symbols, strings and
  attribute names are bound as constants in the namespace the code runs in (``K4 = "distance"``),
  never spliced into it; there are no string literals and no comments;
- :func:`check_tokens` tokenizes a source and verifies each token against those forms, and
  :func:`compile_source` refuses any source that does not pass it.

:func:`compile_source` is the only code in pug that calls ``compile`` and ``exec``.
"""

from __future__ import annotations

import io
import math
import re
import tokenize
from collections.abc import Mapping
from types import CodeType
from typing import Any

from pug_agent.errors import InternalError

# the keywords generated code is written with (no import, lambda, class, global, with ...)
KEYWORDS = frozenset(
    {"def", "return", "for", "in", "if", "elif", "else", "not", "and", "or", "is", "None", "True",
     "False", "try", "except", "raise", "continue", "break", "pass"}
)  # fmt: skip
# names generated code may use besides its own generated identifiers
PYTHON_NAMES = frozenset({"abs", "len", "float", "str", "tuple", "Exception", "KeyError", "isinstance"})
# the attributes and methods generated code reads (entities, working memory, dicts, results)
ATTRIBUTES = frozenset(
    {"type", "id", "attrs", "veracity", "of_type", "index", "get", "append", "applicable", "activation",
     "controls", "__class__", "skill", "args", "memory", "integral", "rate", "pop",
     # numpy, in the columnar backend's code
     "where", "minimum", "maximum", "logical_and", "logical_or", "logical_not", "abs", "sqrt", "exp",
     "log", "sign"}
)  # fmt: skip
GENERATED = re.compile(r"[a-zA-Z]{1,3}[0-9]*|_[a-zA-Z]+[0-9]*")  # s3, t12, K4, W, nst2, inf; _sqrt, _dd ...
_SMALL_INT = re.compile(r"0|[1-9][0-9]{0,5}")


def literal(x: float) -> str:
    """A number as source: the repr of a finite float, in parentheses when negative."""
    x = float(x)
    if not math.isfinite(x):
        raise InternalError(f"a non-finite number cannot be written as source: {x!r}")
    text = repr(x)
    return f"({text})" if text.startswith("-") else text


class Namespace:
    """The constants and functions a generated source refers to, each under a generated name."""

    def __init__(self) -> None:
        self.values: dict[str, Any] = {}
        self._names: dict[tuple[type, object], str] = {}
        self._count: dict[str, int] = {}

    def fresh(self, prefix: str) -> str:
        n = self._count.get(prefix, 0)
        self._count[prefix] = n + 1
        return f"{prefix}{n}"

    def const(self, value: object) -> str:
        """A name bound to ``value`` (a name, a tuple of names: anything but code); one per value."""
        key = (type(value), value)
        name = self._names.get(key)
        if name is None:
            name = self._names[key] = self.fresh("K")
            self.values[name] = value
        return name

    def bind(self, prefix: str, obj: object) -> str:
        """A fresh name bound to ``obj`` (a function, a store, a rule)."""
        name = self.fresh(prefix)
        self.values[name] = obj
        return name

    def helper(self, name: str, obj: object) -> str:
        """A fixed helper name such as ``_sqrt``, bound once."""
        have = self.values.get(name)
        if have is not None and have is not obj:
            raise InternalError(f"helper {name} bound twice")
        self.values[name] = obj
        return name


class Lines:
    """Lines of source with their indentation; a nested block is held by reference, so a body can
    be filled in after its header (an empty one becomes ``pass``)."""

    def __init__(self) -> None:
        self.items: list[tuple[int, str | Lines]] = []

    def add(self, text: str, indent: int = 0) -> None:
        self.items.append((indent, text))

    def extend(self, other: Lines, indent: int = 0) -> None:
        self.items.append((indent, other))

    def __bool__(self) -> bool:
        return bool(self.items)

    def render(self, out: list[str], indent: int = 0) -> None:
        for i, item in self.items:
            if isinstance(item, str):
                out.append("    " * (indent + i) + item + "\n")
            else:
                n = len(out)
                item.render(out, indent + i)
                if len(out) == n:  # an empty body
                    out.append("    " * (indent + i) + "pass\n")

    def text(self, indent: int = 0) -> str:
        out: list[str] = []
        self.render(out, indent)
        return "".join(out)


def _name_ok(text: str, allowed: frozenset[str]) -> bool:
    return (
        text in KEYWORDS
        or text in PYTHON_NAMES
        or text in ATTRIBUTES
        or text in allowed
        or GENERATED.fullmatch(text) is not None
    )


def _number_ok(text: str) -> bool:
    if _SMALL_INT.fullmatch(text):
        return True
    try:
        value = float(text)
    except ValueError:
        return False
    return math.isfinite(value) and repr(value) == text


# A source made only of spaces, newlines, ASCII names, plain decimal numbers and these operators
# is cut into the very tokens Python's tokenizer makes of it: a number is never followed by a
# letter, digit, dot or underscore (no 0x10, 1j, 1_0, 1.e5), a dot always starts an attribute
# (never .5), and every operator here is one of Python's.  Anything else (a quote, a hash, a
# backslash, a tab, any other character) leaves the source to the tokenizer itself.
_PLAIN = re.compile(
    r"(?P<ws>[ \n]+)"
    r"|(?P<name>[A-Za-z_][A-Za-z0-9_]*)"
    r"|(?P<num>[0-9]+(?:\.[0-9]+)?(?:e[-+]?[0-9]+)?)(?![A-Za-z0-9_.])"
    r"|(?P<op>==|!=|<=|>=|//|\*\*|\+=|-=|\*=|/=|[-()\[\]{}:,+*/%<>=]|\.(?=[A-Za-z_]))"
)


def _plain_tokens(source: str, allowed: frozenset[str]) -> bool:
    """Check ``source`` with :data:`_PLAIN` when it is made of such tokens only (True: checked;
    False: it holds something else, for the tokenizer to look at); raise as :func:`check_tokens`."""
    pos, end = 0, len(source)
    match = _PLAIN.match
    while pos < end:
        m = match(source, pos)
        if m is None:
            return False
        kind = m.lastgroup
        text = m.group()
        if (kind == "name" and not _name_ok(text, allowed)) or (kind == "num" and not _number_ok(text)):
            token = "NAME" if kind == "name" else "NUMBER"
            raise InternalError(f"generated source holds a token it must not: {token} {text!r}")
        pos = m.end()
    return True


def check_tokens(source: str, allowed: frozenset[str] = frozenset()) -> None:
    """Raise :class:`InternalError` unless every token of ``source`` is one generated code may hold:
    one of :data:`KEYWORDS`, an operator, one of :data:`PYTHON_NAMES` or ``allowed``, a generated identifier,
    the repr of a finite float or a small whole number.  No strings, no comments.

    Sources of plain tokens only (as generated code is) are cut with one regular expression
    (:data:`_PLAIN`), several times faster than the tokenizer and giving the same tokens; any
    other source goes through :mod:`tokenize`."""
    if _plain_tokens(source, allowed):
        return
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        kind, text = tok.type, tok.string
        if kind in (tokenize.NEWLINE, tokenize.NL, tokenize.INDENT, tokenize.DEDENT, tokenize.ENDMARKER):
            continue
        if kind == tokenize.OP:
            continue
        name_ok = kind == tokenize.NAME and _name_ok(text, allowed)
        if name_ok or (kind == tokenize.NUMBER and _number_ok(text)):
            continue
        raise InternalError(f"generated source holds a token it must not: {tokenize.tok_name[kind]} {text!r}")


# Checked and compiled sources, by their text: the same source (a knowledge base loaded again, a
# plan's rollout on a scene of the same shape) is checked and compiled once.
_COMPILED: dict[str, CodeType] = {}
_COMPILED_MAX = 256


def compile_source(source: str, namespace: Mapping[str, Any], filename: str) -> dict[str, Any]:
    """Run generated ``source`` (definitions only) in a fresh namespace holding ``namespace``'s values.

    The source is checked token by token first (:func:`check_tokens`); the knowledge never
    reaches here as text, only as the constants in ``namespace``.
    """
    code = _COMPILED.get(source)
    if code is None or code.co_filename != filename:
        check_tokens(source)
        code = compile(source, filename, "exec")  # generated from the checked IR, tokens checked
        if len(_COMPILED) >= _COMPILED_MAX:
            _COMPILED.clear()
        _COMPILED[source] = code
    scope = dict(namespace)
    exec(code, scope)  # definitions only: nothing runs but def statements
    return scope
