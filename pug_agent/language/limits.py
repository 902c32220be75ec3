"""What the reader refuses before it parses: one linear pass over the text, with no recursion.

The S-expression parser recurses once per level of nesting and builds a node per token, and what
is built from its nodes recurses as well.  So before any of it runs, :func:`check_text` walks the
text once, left to right, jumping with regular expressions from one bracket, string, comment or
backslash to the next, and refuses, at the first place it happens:

- a character that has no business in PUG text: a control character other than tab, line feed,
  carriage return and form feed (a NUL, an escape), a bidirectional-text control (which can make
  text read differently from how it is parsed), a lone surrogate;
- brackets that do not balance (an unexpected close, a close of the wrong kind, an open never
  closed), a string never closed, a backslash at the very end;
- nesting deeper than ``max_nesting`` levels;
- a top-level expression (a bracketed form) longer than ``max_expression_chars`` characters.

The size of a whole file (or text) is checked before it is even decoded: :func:`check_size`.

The limits are a :class:`Limits` value; :meth:`Limits.from_env` reads them from ``PUG_MAX_NESTING``,
``PUG_MAX_EXPRESSION_CHARS`` and ``PUG_MAX_FILE_BYTES`` (``docs/language.md``, "Limits").
Names get one more check, token by token, in the reader: :func:`check_name`.
"""

from __future__ import annotations

import os
import re
import unicodedata
from collections.abc import Mapping
from dataclasses import dataclass, fields

from pug_agent.errors import LanguageError, PugError, Source, Span

MAX_NESTING_CEILING = 256  # deeper would exhaust Python's stack while the parser and the builder recurse


@dataclass(frozen=True, slots=True)
class Limits:
    """How much the reader accepts.  The defaults are far beyond any hand-written knowledge."""

    max_nesting: int = 100  # levels of brackets
    max_expression_chars: int = 262_144  # one top-level form, brackets included
    max_file_bytes: int = 1_048_576  # one file, or one text as UTF-8

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            top = MAX_NESTING_CEILING if f.name == "max_nesting" else None
            if not isinstance(value, int) or value < 1 or (top is not None and value > top):
                within = f"from 1 to {top}" if top is not None else "of at least 1"
                raise PugError(f"{ENV[f.name]} must be a whole number {within}, got {value!r}")

    @staticmethod
    def from_env(env: Mapping[str, str] | None = None) -> Limits:
        """The defaults, each overridden by its environment variable when that is set."""
        env = os.environ if env is None else env
        given: dict[str, int] = {}
        for name, var in ENV.items():
            text = env.get(var, "").strip()
            if text:
                try:
                    given[name] = int(text)
                except ValueError:
                    raise PugError(f"{var} must be a whole number, got {text[:40]!r}") from None
        return Limits(**given)


ENV = {
    "max_nesting": "PUG_MAX_NESTING",
    "max_expression_chars": "PUG_MAX_EXPRESSION_CHARS",
    "max_file_bytes": "PUG_MAX_FILE_BYTES",
}

_ALLOWED_CONTROLS = "\t\n\r\f"
_FORBIDDEN = re.compile(
    "[\x00-\x08\x0b\x0e-\x1f\x7f-\x9f"  # control characters but tab, LF, FF, CR
    "\u061c\u200e\u200f\u202a-\u202e\u2066-\u2069"  # bidirectional-text controls
    "\ud800-\udfff]"  # lone surrogates (a str can hold them; no UTF-8 file can)
)
_OUTSIDE = re.compile(r'[()\[\]";\\]')  # what changes the reader's state outside strings and comments
_IN_STRING = re.compile(r'["\\]')
_CLOSE = {"(": ")", "[": "]"}
# controls, format characters (zero-width, ...), surrogates, and every kind of space
_NOT_IN_NAMES = frozenset({"Cc", "Cf", "Cs", "Zs", "Zl", "Zp"})


def check_size(name: str, size: int, limits: Limits, head: str = "") -> None:
    """Refuse a file (or text) of more than ``max_file_bytes`` bytes; ``head`` is its first characters,
    so the error can show line 1."""
    if size > limits.max_file_bytes:
        raise LanguageError(
            f"the file is {size} bytes, more than the limit of {limits.max_file_bytes} "
            f"({ENV['max_file_bytes']})",
            Span(Source.of(name, head), 0, 1),
        )


def check_text(source: Source, limits: Limits) -> None:
    """Raise :class:`LanguageError` at the first thing in ``source`` the reader must not parse."""
    text = source.text
    bad = _FORBIDDEN.search(text)
    end = bad.start() if bad else len(text)
    _check_structure(source, limits, end)  # an error before the bad character comes first
    if bad:
        raise LanguageError(_forbidden_message(bad.group()), Span(source, end, end + 1))


def check_name(token: str, span: Span) -> None:
    """Refuse a name holding a character that cannot be seen or that looks like a space: two names
    that look the same must be the same name."""
    for k, ch in enumerate(token):
        category = unicodedata.category(ch)
        if category in _NOT_IN_NAMES:
            what = "a space" if category[0] == "Z" else "an invisible character"
            exact = span.end - span.start == len(token)  # no backslash escapes: offsets match
            where = Span(span.source, span.start + k, span.start + k + 1) if exact else span
            raise LanguageError(f"{_code(ch)} ({what}) is not allowed in a name", where)


def _check_structure(source: Source, limits: Limits, end: int) -> None:
    text = source.text
    opens: list[int] = []  # offsets of the brackets still open, outermost first
    i = 0
    while True:
        m = _OUTSIDE.search(text, i, end)
        j = m.start() if m else end
        if opens and j - opens[0] + 1 > limits.max_expression_chars:
            raise LanguageError(
                f"this expression is longer than the limit of {limits.max_expression_chars} characters "
                f"({ENV['max_expression_chars']})",
                Span(source, opens[0], opens[0] + 1),
            )
        if m is None:
            break
        c = text[j]
        if c in "([":
            if len(opens) >= limits.max_nesting:
                raise LanguageError(
                    f"this '{c}' nests deeper than the limit of {limits.max_nesting} levels "
                    f"({ENV['max_nesting']})",
                    Span(source, j, j + 1),
                )
            opens.append(j)
            i = j + 1
        elif c in ")]":
            if not opens:
                raise LanguageError(
                    f"unbalanced parentheses: unexpected '{c}' with no '(' to close", Span(source, j, j + 1)
                )
            start = opens.pop()
            expected = _CLOSE[text[start]]
            if c != expected:
                line, col = source.line_col(start)
                raise LanguageError(
                    f"unbalanced parentheses: '{c}' closes the '{text[start]}' at {line}:{col} "
                    f"(expected '{expected}')",
                    Span(source, j, j + 1),
                )
            i = j + 1
        elif c == '"':
            i = _string_end(text, j, end)
            if i < 0:
                if end < len(text):
                    return  # the string runs into the forbidden character: that is the error
                raise LanguageError("unterminated string", Span(source, j, j + 1))
        elif c == ";":
            i = text.find("\n", j, end)
            if i < 0:
                break
        else:  # a backslash: the next character is taken as it is
            if j + 1 >= len(text):
                raise LanguageError("a backslash ends the text", Span(source, j, j + 1))
            i = j + 2
    if opens and end == len(text):
        start = opens[-1]
        opener = text[start]
        raise LanguageError(
            f"unbalanced parentheses: this '{opener}' is never closed (expected '{_CLOSE[opener]}')",
            Span(source, start, start + 1),
        )


def _string_end(text: str, start: int, end: int) -> int:
    """The offset just past the string opened at ``start``, or -1 when it is not closed before ``end``."""
    i = start + 1
    while True:
        m = _IN_STRING.search(text, i, end)
        if m is None:
            return -1
        if m.group() == '"':
            return m.end()
        i = m.end() + 1  # skip the escaped character
        if i > end:
            return -1


def _code(ch: str) -> str:
    return f"U+{ord(ch):04X}"


def _forbidden_message(ch: str) -> str:
    code = ord(ch)
    if 0xD800 <= code <= 0xDFFF:
        return f"{_code(ch)} is a lone surrogate, not a character"
    if unicodedata.category(ch) == "Cf":
        return (
            f"bidirectional-text control {_code(ch)} is not allowed "
            "(it makes text read differently from how it is parsed)"
        )
    name = unicodedata.name(ch, "") or _CONTROL_NAMES.get(code, "")
    named = f" ({name})" if name else ""
    return (
        f"control character {_code(ch)}{named} is not allowed "
        "(only tab, line feed, carriage return and form feed are)"
    )


_CONTROL_NAMES = {0x00: "NUL", 0x07: "BEL", 0x08: "BS", 0x0B: "VT", 0x1B: "ESC", 0x7F: "DEL"}
