"""Where a piece of input came from and what is wrong with it: :class:`Span` (file, 1-based
line and column) and :class:`Diagnostic` (a message at a span, rendered with a caret).

This is the bottom of the package: it imports nothing of gocmpc, so the exception root
(:mod:`gocmpc.errors`), the spec front end and the importers can all use it.
"""

from __future__ import annotations

from dataclasses import dataclass

#: characters of a long line shown around the caret in a snippet
_SNIPPET_WIDTH = 120


def source_lines(text: str) -> list[str]:
    """``text`` split at ``\\n`` only - lark's rule, so carets agree with its line numbers
    (``str.splitlines`` would also break at form feeds and U+2028) - each trailing ``\\r``
    dropped."""
    return [line.removesuffix("\r") for line in text.split("\n")]


@dataclass(frozen=True, order=True)
class Span:
    """A region of a source file; lines and columns are 1-based, ``end_column`` exclusive."""

    file: str
    line: int
    column: int
    end_line: int | None = None
    end_column: int | None = None

    def location(self) -> str:
        return f"{self.file}:{self.line}:{self.column}"

    def shifted(self, line: int, column: int, end_line: int | None = None,
                end_column: int | None = None) -> Span:
        """A span inside this one: ``line``/``column`` are relative (1-based) to its start."""
        abs_line = self.line + line - 1
        abs_col = self.column + column - 1 if line == 1 else column
        if end_line is None:
            return Span(self.file, abs_line, abs_col)
        abs_end_line = self.line + end_line - 1
        abs_end_col = (self.column + end_column - 1 if end_line == 1 else end_column) \
            if end_column is not None else None
        return Span(self.file, abs_line, abs_col, abs_end_line, abs_end_col)

    def snippet(self, source: str) -> str:
        """The offending line with a caret under the span (``""`` if out of range)."""
        lines = source_lines(source)
        if not 1 <= self.line <= len(lines):
            return ""
        text = lines[self.line - 1]
        column = self.column
        width = 1
        if self.end_line == self.line and self.end_column and self.end_column > self.column:
            width = self.end_column - self.column
        if len(text) > _SNIPPET_WIDTH:  # a long line: only a window around the caret
            first = max(0, min(column - 1 - _SNIPPET_WIDTH // 2, len(text) - _SNIPPET_WIDTH))
            text = text[first:first + _SNIPPET_WIDTH]
            column -= first
        # control characters (a form feed, a tab) would move the caret on a terminal
        text = "".join(c if c.isprintable() else " " for c in text)
        width = max(1, min(width, max(1, len(text) - column + 1)))
        gutter = f"{self.line:>5} | "
        return f"{gutter}{text}\n{' ' * len(gutter)}{' ' * (column - 1)}{'^' * width}"


@dataclass(frozen=True)
class Diagnostic:
    """One problem found in a spec: a message and where it is."""

    message: str
    span: Span | None = None
    hint: str | None = None

    def render(self, source: str | None = None) -> str:
        """``file:line:col: error: message`` plus the offending line and a caret."""
        where = self.span.location() if self.span else "<spec>"
        text = f"{where}: error: {self.message}"
        if self.span is not None and source is not None:
            snippet = self.span.snippet(source)
            if snippet:
                text += "\n" + snippet
        if self.hint:
            text += f"\n  hint: {self.hint}"
        return text
