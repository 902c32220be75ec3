"""One error hierarchy for pug.

A :class:`PugError` with a :class:`Span` renders as ``FILE:LINE:COL: error: MESSAGE``
followed by the source line and a caret, like a compiler.  Errors found while
loading knowledge are collected (:class:`ErrorList`) so that a user sees every
mistake in one run, not just the first.
"""

from __future__ import annotations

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
        for i, ch in enumerate(text):
            if ch == "\n":
                starts.append(i + 1)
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


class PugError(Exception):
    """Base of every error pug reports to a user."""

    def __init__(self, message: str, span: Span | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.span = span

    def headline(self) -> str:
        """``FILE:LINE:COL: error: MESSAGE`` (or ``error: MESSAGE`` without a span)."""
        if self.span is None:
            return f"error: {self.message}"
        return f"{self.span.where()}: error: {self.message}"

    def render(self) -> str:
        """The headline, the offending source line and a caret under the column."""
        if self.span is None:
            return self.headline()
        line, col = self.span.source.line_col(self.span.start)
        text = self.span.source.line_text(line)
        return f"{self.headline()}\n  {text}\n  {' ' * (col - 1)}^"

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


class InternalError(Exception):
    """A bug in pug itself, never a user's mistake."""
