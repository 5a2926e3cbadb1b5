"""Load proxsuite's portable (SSE2) build, so that QP results do not depend on memory layout.

proxsuite's package picks its AVX-512 or AVX2 build when the CPU has them. In those builds a
dense QP solved twice from the same data can differ in the last bit depending on where the
solver's own buffers landed on the heap (32/64-byte alignment changes Eigen's vectorised
loops); across processes that is address-space randomisation, and the closed loop amplifies a
1e-16 difference into a different run (issue 16: two processes, same seed, different
``log.jsonl``). The portable build gives the same bits wherever the buffers are.

:func:`load` must run before anything imports ``proxsuite``; :mod:`gocmpc.solvers` calls it
when the package is first imported. ``GOCMPC_PROXSUITE=native`` keeps proxsuite's own choice
(faster QPs, runs not reproducible bit for bit). If proxsuite was imported first, or its
package no longer chooses its build the way this expects, the build it chose is used and
:func:`build` says which.
"""

from __future__ import annotations

import logging
import os
import sys
import types

log = logging.getLogger(__name__)

ENV = "GOCMPC_PROXSUITE"
PORTABLE = "proxsuite_pywrap"


def load() -> types.ModuleType:
    """Import proxsuite, preferring its portable build (see the module docstring)."""
    if "proxsuite" in sys.modules or os.environ.get(ENV, "portable") == "native":
        import proxsuite

        return proxsuite
    # proxsuite/__init__.py does `from . import instructionset` and asks it has_AVX512F() and
    # has_AVX2(): answering no makes it load the portable build. Removed again afterwards.
    probe = types.ModuleType("proxsuite.instructionset")
    probe.has_AVX512F = lambda: False  # type: ignore[attr-defined]
    probe.has_AVX2 = lambda: False  # type: ignore[attr-defined]
    sys.modules["proxsuite.instructionset"] = probe
    try:
        import proxsuite
    finally:
        if sys.modules.get("proxsuite.instructionset") is probe:
            del sys.modules["proxsuite.instructionset"]
    return proxsuite


def build() -> str:
    """The name of the proxsuite build in use (``proxsuite_pywrap`` is the portable one)."""
    import proxsuite

    sub = getattr(proxsuite, "_submodule", None)
    return getattr(sub, "__name__", "proxsuite").rsplit(".", 1)[-1]


def reproducible() -> bool:
    """Whether QP results are independent of memory layout (the portable build is in use)."""
    return build() == PORTABLE
