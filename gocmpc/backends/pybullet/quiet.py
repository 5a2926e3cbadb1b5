"""Keep PyBullet's C-level banners ("pybullet build time", "argv[0]=") off our stdout.

They are printed with printf on file descriptor 1, so Python's sys.stdout cannot catch them;
they would break ``--json`` output and clutter the live view.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def quiet_stdout() -> Iterator[None]:
    """Point fd 1 at /dev/null for the duration (restored even on error)."""
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError):  # no real stdout (e.g. captured): nothing to protect
        yield
        return
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 1)
            try:
                yield
            finally:
                os.dup2(saved, 1)
    finally:
        os.close(saved)
