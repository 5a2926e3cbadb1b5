"""Lazy public names for a subpackage's ``__init__`` (PEP 562).

Each subpackage lists the names a Python user imports from it and the submodule each lives
in; importing the package loads no submodule, so no import cycle and no heavy dependency
comes with ``from gocmpc.ir import Goc``. A base module: it imports nothing of gocmpc.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def lazy_exports(package: str, exports: Mapping[str, str]
                 ) -> tuple[list[str], Callable[[str], Any]]:
    """``__all__`` and the module ``__getattr__`` for ``package`` whose public ``exports``
    map each name to the submodule (relative to the package) that defines it."""

    def __getattr__(name: str) -> Any:
        module = exports.get(name)
        if module is None:
            raise AttributeError(f"module '{package}' has no attribute '{name}'")
        return getattr(importlib.import_module(f"{package}.{module}"), name)

    return sorted(exports), __getattr__
