"""Keep PyBullet's native "argv[0]=" banner (printed when connecting) off our stdout.

It is printed with printf on file descriptor 1, so Python's sys.stdout cannot catch it; it
would break ``--json`` output and clutter the live view. (The "pybullet build time" line goes
to stderr at exit and is left alone.)
"""

from __future__ import annotations

import ctypes
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager


def _flush_c_stdout() -> None:
    # printf output sits in C's stdio buffer; flush it while fd 1 still points at /dev/null,
    # or it reaches the terminal at exit
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # no C runtime to ask (not on this platform)
        pass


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
                _flush_c_stdout()
                os.dup2(saved, 1)
    finally:
        os.close(saved)

