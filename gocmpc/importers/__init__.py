"""Importers: other systems' task programs translated into specs (ReKep: :func:`import_rekep`).
"""

_EXPORTS = {
    "import_rekep": "rekep",
    "ImportResult": "rekep",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    # lazy (PEP 562): importing the package loads no submodule, so no import cycle and no
    # heavy dependency comes with ``from gocmpc.importers import ...`` of one name
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'gocmpc.importers' has no attribute '{name}'")
    import importlib

    return getattr(importlib.import_module(f"gocmpc.importers.{module}"), name)
