"""Keep PyBullet's native banners off our output: "argv[0]=" (printed on file descriptor 1
when connecting) would break ``--json`` output and clutter the live view, and "pybullet build
time: ..." (fd 2, when the module is first imported) came out of ``gocmpc run --quiet``,
which promises only an exit code. Both are printed by C code, so Python's sys.stdout and
sys.stderr cannot catch them: the file descriptor itself is pointed at /dev/null.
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
def quiet_stdout(fd: int = 1) -> Iterator[None]:
    """Point ``fd`` (1: stdout, 2: stderr) at /dev/null for the duration (restored even on
    error)."""
    stream = sys.stdout if fd == 1 else sys.stderr
    try:
        stream.flush()
        saved = os.dup(fd)
    except (OSError, ValueError):  # no real file behind it (e.g. captured): nothing to protect
        yield
        return
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), fd)
            try:
                yield
            finally:
                _flush_c_stdout()
                os.dup2(saved, fd)
    finally:
        os.close(saved)

