"""The reader: text to S-expression data that knows where it came from.

Parsing is done by :mod:`sexpdata` (the project's chosen S-expression library).
sexpdata keeps no source positions, so :class:`_SpanParser` subclasses its
``Parser`` and wraps every atom and list it produces in a node that records the
character range it was read from.  Two of sexpdata's defaults are switched off
on purpose: ``t`` stays the symbol ``t`` (``cond`` gives it meaning, not the
reader) and ``nil`` stays the symbol ``nil``.

Spans never take part in equality, so two forms read from different places
compare equal when they say the same thing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import sexpdata

from pug_agent.errors import LanguageError, Source, Span


@dataclass(frozen=True, slots=True)
class Symbol:
    name: str
    span: Span | None = field(default=None, compare=False, repr=False)

    def __str__(self) -> str:
        return self.name


@dataclass(frozen=True, slots=True)
class Number:
    value: float
    span: Span | None = field(default=None, compare=False, repr=False)
    text: str = field(default="", compare=False, repr=False)

    def __str__(self) -> str:
        return self.text or repr(self.value)


@dataclass(frozen=True, slots=True)
class String:
    value: str
    span: Span | None = field(default=None, compare=False, repr=False)

    def __str__(self) -> str:
        return '"' + self.value.replace("\\", "\\\\").replace('"', '\\"') + '"'


@dataclass(frozen=True, slots=True)
class SList:
    items: tuple[Node, ...]
    span: Span | None = field(default=None, compare=False, repr=False)
    bracket: str = "("

    def __len__(self) -> int:
        return len(self.items)

    def __str__(self) -> str:
        close = ")" if self.bracket == "(" else "]"
        return self.bracket + " ".join(str(i) for i in self.items) + close


Node = Symbol | Number | String | SList

_UNSET = "\x00"  # a token no text can produce: disables sexpdata's nil/t/false


class _SpanParser(sexpdata.Parser):  # type: ignore[misc]  # sexpdata ships no type hints
    def __init__(self, source: Source) -> None:
        super().__init__(source.text, nil=_UNSET, true=_UNSET, false=_UNSET, line_comment=";")
        self.source = source
        self._depth = 0
        self._last_open = 0

    def _span(self, start: int, end: int) -> Span:
        return Span(self.source, start, end)

    def parse_str(self, i: int) -> tuple[int, String]:
        try:
            j, text = super().parse_str(i)
        except (AttributeError, IndexError):  # sexpdata fails this way on an unterminated string
            raise LanguageError("unterminated string", self._span(i, i + 1)) from None
        return j, String(text, self._span(i, j))

    def parse_atom(self, i: int) -> tuple[int, Node]:
        try:
            j, value = super().parse_atom(i)
        except IndexError:  # a backslash at the very end of the text
            raise LanguageError("a backslash ends the text", self._span(i, i + 1)) from None
        token = self.string[i:j]
        span = self._span(i, j)
        if isinstance(value, (int, float)):
            if not math.isfinite(value):  # nan, inf, 1e999: refused, never read as a name or clamped
                raise LanguageError(f"{token} is not a finite number", span)
            return j, Number(float(value), span, token)
        return j, Symbol(token if not isinstance(value, str) else str(value), span)

    def parse_sexp(self, i: int) -> tuple[int, object]:
        top = self._depth == 0
        if not top and self.string[i - 1] == "'":  # sexpdata's quote branch calls us right after the '
            raise LanguageError("quote (') is not part of the PUG language", self._span(i - 1, i))
        self._depth += 1
        try:
            j, items = super().parse_sexp(i)
        finally:
            self._depth -= 1
        if top:
            return j, items
        start = i - 1
        self._last_open = start
        opener = self.string[start]
        return j, SList(tuple(items), self._span(start, j + 1), opener)


def _clean(item: object, parser: _SpanParser) -> Node:
    """Turn what sexpdata built around our nodes into plain nodes, rejecting what the language lacks."""
    if isinstance(item, SList):
        return SList(tuple(_clean(x, parser) for x in item.items), item.span, item.bracket)
    if isinstance(item, (Symbol, Number, String)):
        return item
    if isinstance(item, sexpdata.Delimiters):  # '[...]' comes back wrapped in sexpdata.Brackets
        inner = item.I[0] if isinstance(item.I, tuple) and len(item.I) == 1 else item.I
        if isinstance(inner, SList):
            return SList(tuple(_clean(x, parser) for x in inner.items), inner.span, "[")
    raise LanguageError(f"cannot read {item!r}")


def read_source(source: Source) -> list[Node]:
    """Read every top-level form of a source, or raise :class:`LanguageError` with its location."""
    parser = _SpanParser(source)
    text = source.text
    try:
        j, items = parser.parse_sexp(0)
    except sexpdata.ExpectClosingBracket:
        start = parser._last_open
        opener = text[start]
        close = ")" if opener == "(" else "]"
        raise LanguageError(
            f"unbalanced parentheses: this '{opener}' is never closed (expected '{close}')",
            Span(source, start, start + 1),
        ) from None
    if j < len(text):
        raise LanguageError(
            f"unbalanced parentheses: unexpected '{text[j]}' with no '(' to close",
            Span(source, j, j + 1),
        )
    assert isinstance(items, list)
    return [_clean(x, parser) for x in items]


def read_text(text: str, name: str = "<string>") -> list[Node]:
    return read_source(Source.of(name, text))


def read_file(path: str | Path) -> list[Node]:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise LanguageError(f"cannot read {p}: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise LanguageError(f"{p} is not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    return read_source(Source.of(str(p), text))
