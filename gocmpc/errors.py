"""The exception hierarchy: one root, a few subclasses, each carrying structured context.

Spec errors keep their source span as a field (not pasted into the message) so that later
passes and the CLI can point at the source with a caret.
"""

from __future__ import annotations

from collections.abc import Iterable

from gocmpc.source import Diagnostic, Span

__all__ = [
    "GocmpcError", "Diagnostic", "Span", "SpecError", "UsageError", "InfeasibleError",
    "SolverError", "BackendError", "SafetyError", "SweepError", "ExportError",
]


class GocmpcError(Exception):
    """Root of every error gocmpc raises on purpose."""


class SpecError(GocmpcError):
    """A spec (YAML or .goc) is malformed or inconsistent; holds every diagnostic found."""

    def __init__(self, diagnostics: Iterable[Diagnostic], sources: dict[str, str] | None = None):
        self.diagnostics: tuple[Diagnostic, ...] = tuple(diagnostics)
        self.sources: dict[str, str] = dict(sources or {})
        super().__init__(self.render())

    @property
    def first(self) -> Diagnostic:
        return self.diagnostics[0]

    def render(self) -> str:
        parts = []
        for d in self.diagnostics:
            src = self.sources.get(d.span.file) if d.span else None
            parts.append(d.render(src))
        return "\n".join(parts)


class UsageError(GocmpcError):
    """A command-line option names something that does not exist or contradicts itself
    (``--object pen=9`` in a program with 7 keypoints); the CLI exits with code 2."""


class InfeasibleError(GocmpcError):
    """A task cannot be done as written: constraints that cannot hold from the start scene
    (:mod:`gocmpc.problem.feasibility`); ``findings`` locate them."""

    def __init__(self, message: str, findings: tuple = ()):
        super().__init__(message)
        self.findings = findings


class SolverError(GocmpcError):
    """A solver could not be built or returned something unusable."""


class BackendError(GocmpcError):
    """A simulator or robot backend failed (connection, protective stop, bad command)."""


class SafetyError(BackendError):
    """A command was refused by the safety layer, or a robot reported a safety stop."""


class SweepError(GocmpcError):
    """A sweep file is malformed: the message names the file and the key at fault."""


class ExportError(GocmpcError):
    """An output of a run (a viewer recording, an MCAP file) could not be produced: a missing
    optional package, an unreadable run directory, an unwritable file."""
