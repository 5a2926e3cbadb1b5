"""JSON Schema of the YAML spec format, for editors and external tools.

It is the AST's own schema (:meth:`TaskSpec.model_json_schema`) with the parts pydantic
cannot see added: the one-string parameter form ``"height: number = 0.05"`` that
:class:`~gocmpc.spec.ast.Param` also accepts, and ``distinct`` as one flat group. Source spans are not part of the format and
do not appear (the AST marks them ``SkipJsonSchema``).
"""

from __future__ import annotations

import copy
import typing
from functools import lru_cache
from typing import Any

from gocmpc.spec.ast import ParamType, TaskSpec

SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"


@lru_cache(maxsize=1)
def _schema() -> dict[str, Any]:
    schema = TaskSpec.model_json_schema(mode="validation")
    types = "|".join(typing.get_args(ParamType))
    param = schema["$defs"]["Param"]
    schema["$defs"]["Param"] = {
        "title": param.get("title", "Param"),
        "description": param.get("description", ""),
        "anyOf": [
            {k: v for k, v in param.items() if k not in ("title", "description")},
            {"type": "string", "pattern": rf"^[^:=]*:\s*({types})\s*(=.*)?$",
             "description": "'name: type' or 'name: type = default'"},
        ],
    }
    # `distinct: ['?a', '?b']` (one group) is read as `[['?a', '?b']]` (TaskSpec)
    distinct = schema["properties"]["distinct"]
    groups = {k: v for k, v in distinct.items() if k not in ("title", "description", "default")}
    schema["properties"]["distinct"] = {
        "title": distinct.get("title", "Distinct"), "description": distinct.get("description", ""),
        "default": [],
        "anyOf": [groups, {"type": "array", "items": {"type": "string"},
                           "description": "one group"}],
    }
    schema.pop("title", None)
    return {"$schema": SCHEMA_DIALECT, "title": "gocmpc task spec", **schema}


def json_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a YAML task spec; a fresh copy on every call."""
    return copy.deepcopy(_schema())
