"""The spec layer: YAML and ``.goc`` text -> :class:`TaskSpec` (a pydantic AST whose nodes carry
source spans), the writers back to text, the JSON Schema and the task families.

What a Python user imports: ``load_spec``/``parse_spec_text`` to read, ``to_yaml``/``to_goc``
to write, ``json_schema``, ``family_spec``; :class:`TaskSpec` and :class:`Settings` are the AST.
"""

from gocmpc.exports import lazy_exports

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
__all__, __getattr__ = lazy_exports(__name__, _EXPORTS)
