"""Importers: other systems' task programs translated into specs (ReKep: :func:`import_rekep`).
"""

from gocmpc.exports import lazy_exports

_EXPORTS = {
    "import_rekep": "rekep",
    "ImportResult": "rekep",
}
__all__, __getattr__ = lazy_exports(__name__, _EXPORTS)
