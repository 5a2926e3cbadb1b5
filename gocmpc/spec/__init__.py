"""The spec layer: YAML and ``.goc`` text -> :class:`TaskSpec` (a pydantic AST whose nodes carry
source spans), the writers back to text, the JSON Schema and the task families.

What a Python user imports: ``load_spec``/``parse_spec_text`` to read, ``to_yaml``/``to_goc``
to write, ``json_schema``, ``family_spec``; :class:`TaskSpec` and :class:`Settings` are the AST.
"""

_EXPORTS = {
    "load_spec": "loader",
    "parse_spec_text": "loader",
    "load_document": "loader",
    "TaskSpec": "ast",
    "Settings": "ast",
    "to_yaml": "format",
    "to_goc": "format",
    "json_schema": "schema",
    "family_spec": "families",
    "stacking_spec": "families",
    "Span": "span",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    # lazy (PEP 562): importing the package loads no submodule, so no import cycle and no
    # heavy dependency comes with ``from gocmpc.spec import ...`` of one name
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'gocmpc.spec' has no attribute '{name}'")
    import importlib

    return getattr(importlib.import_module(f"gocmpc.spec.{module}"), name)
