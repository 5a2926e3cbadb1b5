"""What the controller reports each cycle: :class:`Event` records of one :class:`EventKind`.

The kinds are a string enum, so a log record (``{"kind": "complete", ...}``), a comparison
with text read back from a log, and an f-string all see the plain value: the log format is
the same as when kinds were free text. Readers (the CLI, the live view, the viewers, the
report) use the groups below instead of listing kinds again.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum


class EventKind(StrEnum):
    """The kinds of :class:`Event`, each with the value written to ``log.jsonl``."""

    COMPLETE = "complete"  # a node's constraints held: ``node`` done, ``detail`` its agents
    REOPEN = "reopen"  # a done node is pending again (``detail`` says why)
    GRASP = "grasp"  # ``agent`` took the object ``detail`` at ``node``
    RELEASE = "release"  # ``agent`` let go of the object ``detail`` at ``node``
    ASSIGN = "assign"  # an assignable subtask's slot ``detail`` given to ``agent``
    DISABLED = "disabled"  # ``agent`` is out of the task (a fault, a disturbance)
    SOLVER_FAILURE = "solver_failure"  # a subproblem failed; ``detail`` names the failure
    ABANDON = "abandon"  # ``node`` is dropped: only disabled agents (``agent``) may do it
    DONE = "done"  # every node is complete (or abandoned)
    YIELD = "yield"  # ``agent`` gives way to another at ``node`` (``detail`` says to whom)
    REASSIGN = "reassign"  # ``agent`` is barred from the subtask it kept yielding at ``node``
    PLAN_EXPIRED = "plan_expired"  # the runner executed past the end of ``agent``'s plan
    PUSH = "push"  # ``agent``'s open gripper pushed ``detail``'s object it was to grasp at
    # ``node``: it backs off to the approach, or, after a few tries, stops there
    DISTURBANCE = "disturbance"  # a disturbance of the spec (or a benchmark) hit the world:
    # ``detail`` its kind, target and amount; logged with the next cycle


#: kinds that count as progress when the runner looks for a stuck episode
PROGRESS = frozenset({EventKind.COMPLETE, EventKind.REOPEN, EventKind.GRASP, EventKind.RELEASE,
                      EventKind.ABANDON})
#: kinds a reader shows as warnings (rerun's WARN level, MCAP's log level 30)
WARNINGS = frozenset({EventKind.REOPEN, EventKind.SOLVER_FAILURE, EventKind.DISABLED,
                      EventKind.PUSH, EventKind.ABANDON})
#: kinds the plain ``gocmpc run`` output prints, one line each
PRINTED = frozenset({EventKind.COMPLETE, EventKind.REOPEN, EventKind.ASSIGN, EventKind.DISABLED,
                     EventKind.SOLVER_FAILURE, EventKind.PUSH, EventKind.DISTURBANCE,
                     EventKind.ABANDON})
#: kinds the live view lists: the printed ones plus grasps and releases
SHOWN_LIVE = PRINTED | {EventKind.GRASP, EventKind.RELEASE}
#: kinds a viewer recording logs as text: everything about the task, not the runner's timing
RECORDED = SHOWN_LIVE | {EventKind.DONE}


@dataclass(frozen=True)
class Event:
    """Something the controller did or saw at ``time`` (s, the observation's clock)."""

    time: float
    kind: EventKind
    node: str | None = None
    agent: str | None = None
    detail: str = ""
