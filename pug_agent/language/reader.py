"""The reader: text to S-expression data that knows where it came from.

Parsing is done by :mod:`sexpdata` (the project's chosen S-expression library).
sexpdata keeps no source positions, so :class:`_SpanParser` subclasses its
``Parser`` and wraps every atom and list it produces in a node that records the
character range it was read from.  Two of sexpdata's defaults are switched off
on purpose: ``t`` stays the symbol ``t`` (``cond`` gives it meaning, not the
reader) and ``nil`` stays the symbol ``nil``.

Spans never take part in equality, so two forms read from different places
compare equal when they say the same thing.

Nothing hostile gets as far as sexpdata: a file is refused when it is too big
before it is decoded, a text that is not UTF-8 is refused at the line and column
of its first bad byte, and :func:`~pug_agent.language.limits.check_text` refuses,
in one pass that does not recurse, what would make the parser recurse too deep
or build too much (see :mod:`pug_agent.language.limits`).  Turning nodes back
into text (``str``, :func:`brief`) walks them with a stack, not by recursion.
"""

from __future__ import annotations

import codecs
import math
import stat
from dataclasses import dataclass, field
from pathlib import Path

import sexpdata

from pug_agent.errors import LanguageError, Source, Span
from pug_agent.language.limits import Limits, check_name, check_size, check_text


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
        return "".join(_pieces(self))


Node = Symbol | Number | String | SList


def _pieces(node: Node, budget: int = -1) -> list[str]:
    """The text of a node as pieces, walked with a stack (never by recursion); with a ``budget`` of
    characters, stop once it is spent."""
    out: list[str] = []
    used = 0
    todo: list[Node | str] = [node]
    while todo and (budget < 0 or used <= budget):
        item = todo.pop()
        if isinstance(item, str):
            piece = item
        elif isinstance(item, SList):
            close = ")" if item.bracket == "(" else "]"
            todo.append(close)
            for k in range(len(item.items) - 1, -1, -1):
                todo.append(item.items[k])
                if k:
                    todo.append(" ")
            piece = item.bracket
        else:
            piece = str(item)
        out.append(piece)
        used += len(piece)
    return out


def brief(node: Node, width: int = 60) -> str:
    """The text of a node for a message: at most ``width`` characters, cut with '...'."""
    text = "".join(_pieces(node, width))
    return text if len(text) <= width else text[: max(0, width - 3)] + "..."


_UNSET = "\x00"  # a token no text can produce: disables sexpdata's nil/t/false


class _SpanParser(sexpdata.Parser):
    """sexpdata's parser, keeping spans.  It only ever sees text that :func:`check_text` passed, so
    brackets balance, strings end and nesting is bounded."""

    def __init__(self, source: Source) -> None:
        super().__init__(source.text, nil=_UNSET, true=_UNSET, false=_UNSET, line_comment=";")
        self.source = source
        self._depth = 0

    def _span(self, start: int, end: int) -> Span:
        return Span(self.source, start, end)

    def parse_str(self, i: int) -> tuple[int, String]:
        j, text = super().parse_str(i)
        return j, String(text, self._span(i, j))

    def parse_atom(self, i: int) -> tuple[int, Node]:
        j, value = super().parse_atom(i)
        token = self.string[i:j]
        span = self._span(i, j)
        if isinstance(value, (int, float)):
            try:
                number = float(value)  # an int of hundreds of digits overflows here
            except OverflowError:
                number = math.inf
            if not math.isfinite(number):  # nan, inf, 1e999: refused, never read as a name or clamped
                raise LanguageError(f"{brief(Symbol(token), 40)} is not a finite number", span)
            return j, Number(number, span, token)
        name = token if not isinstance(value, str) else str(value)
        check_name(name, span)
        return j, Symbol(name, span)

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
        opener = self.string[start]
        return j, SList(tuple(items), self._span(start, j + 1), opener)


def _clean(item: object) -> Node:
    """Turn what sexpdata built around our nodes into plain nodes (its '[...]' comes back wrapped in
    ``sexpdata.Brackets``).  Recursion is bounded by the nesting limit."""
    if isinstance(item, SList):
        return SList(tuple(_clean(x) for x in item.items), item.span, item.bracket)
    if isinstance(item, (Symbol, Number, String)):
        return item
    if isinstance(item, sexpdata.Delimiters):
        inner = item.I[0] if isinstance(item.I, tuple) and len(item.I) == 1 else item.I
        if isinstance(inner, SList):
            return SList(tuple(_clean(x) for x in inner.items), inner.span, "[")
    raise LanguageError(f"cannot read {type(item).__name__}")


def read_source(source: Source, limits: Limits | None = None) -> list[Node]:
    """Read every top-level form of a source, or raise :class:`LanguageError` with its location."""
    check_text(source, limits or Limits.from_env())
    j, items = _SpanParser(source).parse_sexp(0)
    assert j == len(source.text) and isinstance(items, list), "check_text passed unbalanced text"
    return [_clean(x) for x in items]


def read_text(text: str, name: str = "<string>", limits: Limits | None = None) -> list[Node]:
    limits = limits or Limits.from_env()
    size = len(text) if len(text) * 4 <= limits.max_file_bytes else _utf8_size(text)
    check_size(name, size, limits, text[:4096])
    return read_source(Source.of(name, text), limits)


def read_file(path: str | Path, limits: Limits | None = None) -> list[Node]:
    """Read a knowledge, percepts or world file: a regular file of at most ``max_file_bytes`` bytes
    of UTF-8 text (a byte-order mark at its start is skipped)."""
    limits = limits or Limits.from_env()
    p = Path(path)
    try:
        info = p.stat()
        if not stat.S_ISREG(info.st_mode):
            raise LanguageError(f"cannot read {p}: not a regular file")
        with open(p, "rb") as f:
            data = f.read(limits.max_file_bytes + 1)  # never more, whatever the file claims or becomes
    except OSError as exc:
        raise LanguageError(f"cannot read {p}: {exc.strerror or exc}") from None
    size = max(info.st_size, len(data))
    check_size(str(p), size, limits, data[:4096].decode("utf-8", "replace"))
    return read_source(decode(str(p), data), limits)


def decode(name: str, data: bytes) -> Source:
    """UTF-8 bytes as a source; bytes that are not UTF-8 are an error at their line and column."""
    if data.startswith(codecs.BOM_UTF8):
        data = data[len(codecs.BOM_UTF8) :]
    try:
        return Source.of(name, data.decode("utf-8"))
    except UnicodeDecodeError as exc:
        source = Source.of(name, data.decode("utf-8", "replace"))
        offset = len(data[: exc.start].decode("utf-8"))  # everything before the bad byte is UTF-8
        raise LanguageError(
            f"not UTF-8 text at byte 0x{data[exc.start]:02X} ({exc.reason}): save the file as UTF-8",
            Span(source, offset, offset + 1),
        ) from None


def _utf8_size(text: str) -> int:
    return len(text.encode("utf-8", "surrogatepass"))
