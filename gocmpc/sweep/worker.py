"""``python -m gocmpc.sweep.worker``: run one pickled :class:`Trial` from stdin and print its
record as one JSON line on stdout (the serial executor's child process)."""

from __future__ import annotations

import json
import pickle
import sys


def main() -> None:
    from gocmpc.sweep.trial import run_trial

    trial = pickle.loads(sys.stdin.buffer.read())
    record = run_trial(trial)
    sys.stdout.write("\n" + json.dumps(record) + "\n")  # last line: the record
    sys.stdout.flush()


if __name__ == "__main__":
    main()
