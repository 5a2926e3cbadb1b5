"""Source spans: where in which file a piece of a spec came from (1-based line and column)."""

from __future__ import annotations

from dataclasses import dataclass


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
        lines = source.splitlines()
        if not 1 <= self.line <= len(lines):
            return ""
        text = lines[self.line - 1]
        width = 1
        if self.end_line == self.line and self.end_column and self.end_column > self.column:
            width = self.end_column - self.column
        width = max(1, min(width, max(1, len(text) - self.column + 1)))
        gutter = f"{self.line:>5} | "
        return f"{gutter}{text}\n{' ' * len(gutter)}{' ' * (self.column - 1)}{'^' * width}"
