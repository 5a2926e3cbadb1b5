"""Reading spec files of either syntax: the file extension picks the front-end.

``.yaml``/``.yml`` go through :func:`~gocmpc.spec.yaml_loader.read_yaml`, ``.goc`` through
:func:`~gocmpc.spec.dsl.read_goc`; both give a :class:`~gocmpc.spec.document.Document`
that :func:`~gocmpc.spec.document.validate_document` turns into a :class:`TaskSpec`.
Every failure, including an unreadable file, is a :class:`SpecError` naming the file.
"""

from __future__ import annotations

import stat
from pathlib import Path
from typing import Literal

from gocmpc.errors import Diagnostic, SpecError
from gocmpc.source import Span
from gocmpc.spec import limits
from gocmpc.spec.ast import TaskSpec
from gocmpc.spec.document import Document, validate_document
from gocmpc.spec.dsl import read_goc
from gocmpc.spec.yaml_loader import read_yaml

Syntax = Literal["yaml", "goc"]

_SUFFIXES: dict[str, Syntax] = {".yaml": "yaml", ".yml": "yaml", ".goc": "goc"}


def syntax_of(path: str | Path) -> Syntax:
    """The syntax a file name implies; :class:`SpecError` for an unknown extension."""
    suffix = Path(path).suffix.lower()
    if suffix not in _SUFFIXES:
        raise SpecError([Diagnostic(
            f"cannot tell the syntax of '{path}' from its extension",
            Span(str(path), 1, 1), hint="spec files end in .yaml, .yml or .goc")])
    return _SUFFIXES[suffix]


def read_text(path: str | Path) -> str:
    """The file's text as UTF-8 (a leading byte-order mark is dropped); read errors, a file
    that is not a regular one (FIFO, device, directory) or one over
    :data:`~gocmpc.spec.limits.MAX_FILE_BYTES` become :class:`SpecError` naming the file."""
    p = Path(path)
    try:
        info = p.stat()
        if not stat.S_ISREG(info.st_mode):  # a FIFO or a device would block or never end
            raise SpecError([Diagnostic(f"'{path}' is not a regular file",
                                        Span(str(path), 1, 1))])
        limits.check_file_size(info.st_size, str(path))
        return p.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as e:
        raise SpecError([Diagnostic(f"'{path}' is not UTF-8 text ({e.reason})",
                                    Span(str(path), 1, 1))]) from None
    except OSError as e:
        reason = e.strerror or type(e).__name__
        raise SpecError([Diagnostic(f"cannot read '{path}': {reason}",
                                    Span(str(path), 1, 1))]) from None


def parse_document(text: str, file: str, syntax: Syntax) -> Document:
    """Parse spec text of the given syntax into a positioned document."""
    if syntax == "yaml":
        return read_yaml(text, file)
    if syntax == "goc":
        return read_goc(text, file)
    raise SpecError([Diagnostic(f"unknown spec syntax '{syntax}'", Span(file, 1, 1),
                                hint="syntax is 'yaml' or 'goc'")])


def load_document(path: str | Path) -> Document:
    """Read and parse a spec file; the extension (.yaml, .yml, .goc) picks the syntax."""
    syntax = syntax_of(path)
    return parse_document(read_text(path), str(path), syntax)


def parse_spec_text(text: str, file: str, syntax: Syntax) -> TaskSpec:
    """Parse and validate spec text; ``file`` is the name used in diagnostics."""
    return validate_document(parse_document(text, file, syntax))


def load_spec(path: str | Path) -> TaskSpec:
    """Read, parse and validate a spec file."""
    return validate_document(load_document(path))
