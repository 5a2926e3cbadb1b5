"""Size and depth limits of the spec front end, and the one rule for splitting lines.

A spec is written by a person, so every limit here is far beyond a real task and exists only
so that a hostile or broken file (a billion-laughs YAML, a 1 MB line, 5,000 nested
brackets, a 5,000-digit number) is rejected quickly with a located
:class:`~gocmpc.errors.SpecError` instead of taking minutes, gigabytes or the Python stack.

Lines: lark counts only ``\\n`` (a form feed or U+2028 is not a line break to it), so carets
and line numbers everywhere split source text with :func:`source_lines`, never with
``str.splitlines()`` (which also breaks at ``\\f``, ``\\v``, ``\\x1c``-``\\x1e``, ``\\x85``,
U+2028, U+2029). PyYAML breaks lines at ``\\r``, ``\\x85``, U+2028 and U+2029 as well; the
YAML reader refuses those (except ``\\r\\n``) so that both agree.
"""

from __future__ import annotations

from gocmpc.errors import Diagnostic, SpecError
from gocmpc.source import Span, source_lines

__all__ = ["source_lines", "position", "check_source", "check_file_size"]

#: bytes in a spec or lab file (the shipped specs are about 3 kB)
MAX_FILE_BYTES = 1_000_000
#: characters on one line (a longer line is also never printed whole in a message)
MAX_LINE_LENGTH = 10_000
#: nesting of YAML mappings/sequences, or of .goc blocks and brackets
MAX_NESTING = 64
#: depth of one expression's syntax tree (nested calls, brackets, unary minuses, operators)
MAX_EXPR_DEPTH = 100
#: characters in one number literal
MAX_NUMBER_LENGTH = 100
#: uses of YAML aliases (``*name``) in one file
MAX_ALIASES = 1_000
#: YAML nodes after expanding aliases (a shipped spec has a few hundred)
MAX_EXPANDED_NODES = 20_000

#: line breaks other than ``\n`` that PyYAML honours and lark does not
YAML_ONLY_BREAKS = ("\r", "\x85", "\u2028", "\u2029")


def position(text: str, index: int) -> tuple[int, int]:
    """1-based (line, column) of character ``index`` under :func:`source_lines`' rule."""
    index = max(0, min(index, len(text)))
    line = text.count("\n", 0, index) + 1
    start = text.rfind("\n", 0, index) + 1
    return line, index - start + 1


def check_source(text: str, file: str) -> None:
    """File size and line length; :class:`SpecError` at the first offending place."""
    if len(text) > MAX_FILE_BYTES:
        raise SpecError([Diagnostic(
            f"the file has {len(text):,} characters; a spec may have at most "
            f"{MAX_FILE_BYTES:,}", Span(file, 1, 1))])
    start = 0
    line = 1
    while True:
        end = text.find("\n", start)
        stop = len(text) if end < 0 else end
        if stop - start > MAX_LINE_LENGTH:
            raise SpecError([Diagnostic(
                f"line {line} has {stop - start:,} characters; at most {MAX_LINE_LENGTH:,}",
                Span(file, line, MAX_LINE_LENGTH + 1))])
        if end < 0:
            return
        start, line = end + 1, line + 1


def check_file_size(size: int, file: str) -> None:
    """A file's size in bytes, before reading it."""
    if size > MAX_FILE_BYTES:
        raise SpecError([Diagnostic(
            f"'{file}' has {size:,} bytes; a spec may have at most {MAX_FILE_BYTES:,}",
            Span(file, 1, 1))])
