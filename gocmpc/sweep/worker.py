"""``python -m gocmpc.sweep.worker``: run one pickled :class:`Trial` from stdin and print its
record on stdout as one JSON line after :data:`MARKER` (the serial executor's child process).
The marker tells the record from what simulators print on the same stdout, which C code may
flush at any time, even after the record."""

from __future__ import annotations

import json
import pickle
import sys

MARKER = "gocmpc-trial-record: "


def main() -> None:
    from gocmpc.sweep.trial import run_trial

    trial = pickle.loads(sys.stdin.buffer.read())
    record = run_trial(trial)
    sys.stdout.write("\n" + MARKER + json.dumps(record) + "\n")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
