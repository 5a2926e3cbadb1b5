"""Libraries of action schemas written in the .goc syntax (``use std``).

A library is a ``.goc`` file holding only ``action`` blocks. The standard library ships as
package data (``gocmpc.grammars/std.goc``); :func:`load_library` parses a library once per
process and validates its schemas with the same models as a spec's own actions.
"""

from __future__ import annotations

from functools import cache
from importlib import resources

from pydantic import ValidationError

from gocmpc.errors import Diagnostic, SpecError
from gocmpc.spec.ast import ActionSchema, TaskSpec
from gocmpc.spec.document import pydantic_diagnostic, stamp_spans

LIBRARIES = ("std",)


def library_source(file: str) -> str | None:
    """The text of the shipped library a span's file names (``<std>``), None for any other
    file: what a caret under a library line is drawn from."""
    name = file[1:-1] if file.startswith("<") and file.endswith(">") else None
    if name not in LIBRARIES:
        return None
    return resources.files("gocmpc.grammars").joinpath(f"{name}.goc").read_text()


@cache
def load_library(name: str) -> tuple[ActionSchema, ...]:
    """The schemas of a shipped library; raises :class:`SpecError` if it is unknown."""
    from gocmpc.spec.dsl import read_goc

    if name not in LIBRARIES:
        raise SpecError([Diagnostic(f"unknown library '{name}'",
                                    hint="libraries: " + ", ".join(LIBRARIES))])
    file = f"<{name}>"
    source = library_source(file)
    doc = read_goc(source, file)
    out = []
    diags = []
    for i, raw in enumerate(doc.data.get("actions", [])):
        try:
            schema = ActionSchema.model_validate(raw)
        except ValidationError as e:
            diags.extend(pydantic_diagnostic(doc, {**err, "loc": ("actions", i) + tuple(err["loc"])})
                         for err in e.errors())
            continue
        stamp_spans(schema, ("actions", i), doc)
        out.append(schema)
    if diags:
        raise SpecError(diags, {file: source})
    return tuple(out)


def load_libraries(spec: TaskSpec) -> list[ActionSchema]:
    """Schemas of every library ``spec`` uses, later libraries overriding earlier ones."""
    diags = []
    out: dict[str, ActionSchema] = {}
    for i, name in enumerate(spec.uses):
        if name not in LIBRARIES:
            diags.append(Diagnostic(f"unknown library '{name}'", spec.field_span(("uses", i)),
                                    hint="libraries: " + ", ".join(LIBRARIES)))
            continue
        for s in load_library(name):
            out[s.name] = s
    if diags:
        raise SpecError(diags)
    return list(out.values())
