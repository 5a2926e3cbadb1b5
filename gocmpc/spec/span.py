"""Source spans, as the spec front end names them: :class:`~gocmpc.source.Span` lives in the
base module :mod:`gocmpc.source` (which imports nothing of ours, so :mod:`gocmpc.errors` can
use it); this module re-exports it for code that imports it from the spec package."""

from gocmpc.source import Span, source_lines

__all__ = ["Span", "source_lines"]
