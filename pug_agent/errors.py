"""One error hierarchy for pug: every error class of the package is a :class:`PugError`.

A :class:`PugError` with a :class:`Span` renders as ``FILE:LINE:COL: error: MESSAGE``
followed by the source line and a caret, like a compiler.  Errors found while
loading knowledge are collected (:class:`ErrorList`) so that a user sees every
mistake in one run, not just the first.

Rendering is bounded, whatever the error holds: a message is cut to :data:`MESSAGE_MAX` characters,
the source line is shown as a window of :data:`LINE_WINDOW` characters around the column, and control
characters (a hostile file's escape sequences) are shown as visible symbols, never sent to a terminal.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field


@dataclass(frozen=True, slots=True)
class Source:
    """A named text; spans point into it."""

    name: str
    text: str = field(repr=False)
    _line_starts: tuple[int, ...] = field(default=(), repr=False, compare=False)

    @staticmethod
    def of(name: str, text: str) -> Source:
        starts = [0]
        starts.extend(m.end() for m in _NEWLINE.finditer(text))
        return Source(name, text, tuple(starts))

    def line_col(self, offset: int) -> tuple[int, int]:
        """1-based line and column of a character offset."""
        from bisect import bisect_right

        line = bisect_right(self._line_starts, offset) - 1
        return line + 1, offset - self._line_starts[line] + 1

    def line_text(self, line: int) -> str:
        start = self._line_starts[line - 1]
        end = self.text.find("\n", start)
        return self.text[start:] if end < 0 else self.text[start:end]


@dataclass(frozen=True, slots=True)
class Span:
    """A range of characters ``[start, end)`` in a :class:`Source`."""

    source: Source = field(repr=False)
    start: int
    end: int

    @property
    def line(self) -> int:
        return self.source.line_col(self.start)[0]

    @property
    def col(self) -> int:
        return self.source.line_col(self.start)[1]

    def where(self) -> str:
        line, col = self.source.line_col(self.start)
        return f"{self.source.name}:{line}:{col}"

    def __str__(self) -> str:
        return self.where()


_NEWLINE = re.compile("\n")
MESSAGE_MAX = 1000  # characters of a message; the rest is cut
LINE_WINDOW = 100  # characters of the source line shown under a headline
_CONTROL = re.compile(
    "[\x00-\x08\x0a-\x1f\x7f-\x9f\ud800-\udfff"  # controls (but tab), lone surrogates
    "\u00ad\u0600-\u0605\u061c\u06dd\u070f\u180e\u200b-\u200f\u202a-\u202e\u2060-\u2064"
    "\u2066-\u206f\ufeff\ufff9-\ufffb]"  # invisible format characters, bidirectional controls
)


def printable(text: str) -> str:
    """``text`` with every control character (but tab) and invisible format character shown as a
    visible symbol, one for one: C0 controls as their Control Pictures (NUL as \u2400), the rest as
    \ufffd.  So a hostile file cannot send escape sequences or reorder the text of its error, and the
    caret stays under its column."""
    return _CONTROL.sub(lambda m: chr(0x2400 + ord(m.group())) if m.group() < " " else
                        ("\u2421" if m.group() == "\x7f" else "\ufffd"), text)  # fmt: skip


def _cut(text: str, limit: int) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


class PugError(Exception):
    """Base of every error pug reports to a user."""

    def __init__(self, message: str, span: Span | None = None) -> None:
        message = _cut(message, MESSAGE_MAX)
        super().__init__(message)
        self.message = message
        self.span = span

    def headline(self) -> str:
        """``FILE:LINE:COL: error: MESSAGE`` (or ``error: MESSAGE`` without a span)."""
        if self.span is None:
            return printable(f"error: {self.message}")
        return printable(f"{self.span.where()}: error: {self.message}")

    def render(self) -> str:
        """The headline, the offending source line (a window around the column, when it is long) and a
        caret under the column."""
        if self.span is None:
            return self.headline()
        line, col = self.span.source.line_col(self.span.start)
        text = self.span.source.line_text(line).removesuffix("\r")  # a CRLF file's line
        start = max(0, min(col - 1 - LINE_WINDOW // 2, len(text) - LINE_WINDOW))
        shown = text[start : start + LINE_WINDOW]
        caret = col - 1 - start
        if start > 0:
            shown, caret = "..." + shown, caret + 3
        if start + LINE_WINDOW < len(text):
            shown += "..."
        return f"{self.headline()}\n  {printable(shown)}\n  {' ' * caret}^"

    def __str__(self) -> str:
        return self.headline()


class LanguageError(PugError):
    """Knowledge or percept text that is not well formed (a user's mistake)."""


class ErrorList(PugError):  # noqa: N818  # a list of errors, raised as one
    """Several language errors found in one load, in source order."""

    def __init__(self, errors: list[PugError]) -> None:
        self.errors = sorted(errors, key=_error_order)
        first = self.errors[0]
        super().__init__(first.message, first.span)

    def headline(self) -> str:
        return "\n".join(e.headline() for e in self.errors)

    def render(self) -> str:
        return "\n".join(e.render() for e in self.errors)


def _error_order(error: PugError) -> tuple[str, int]:
    if error.span is None:
        return ("", -1)
    return (error.span.source.name, error.span.start)


class InternalError(PugError):
    """A bug in pug itself, never a user's mistake: the command line says so and exits 1, not 2."""
