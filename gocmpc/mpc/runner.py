"""Running a task: the closed loop of observe -> controller cycle -> command -> advance.

:func:`run_episode` drives any Backend at the controller's rate, fires the spec's scripted
disturbances (at a time, or a delay after an event such as ``grasp red``), and measures what
the paper's tables report: success, cycle times (mean, max, per subproblem), total
end-effector path length and completion time, and, from a simulator that reports them, the
unplanned contacts and the smallest arm-to-arm clearance (:class:`CollisionSummary`; a run
with a contact deeper than ``settings.max_penetration`` is not a success). ``on_cycle`` receives every cycle's record so
a caller can log it as it happens (the CLI flushes a JSON-lines log).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gocmpc.ir.goc import Disturbance, Goc
from gocmpc.mpc.controller import Controller, CycleResult, Event
from gocmpc.mpc.interface import CollisionSummary, DisturbanceAction, Observation

log = logging.getLogger(__name__)


@dataclass
class EpisodeResult:
    """Outcome of one run; times in seconds, lengths in metres."""

    task: str
    planner: str
    world: str
    seed: int
    success: bool
    reason: str
    cycles: int
    cycle_times: list[float]
    subproblem_times: dict[str, list[float]]
    path_length: float
    completion_time: float
    events: list[Event] = field(default_factory=list)
    setup_time: float = 0.0  # s, Controller.prepare before the first cycle
    #: contacts and clearance over the run's cycles; None if the world does not measure them
    collisions: CollisionSummary | None = None

    @property
    def cycle_mean(self) -> float:
        return float(np.mean(self.cycle_times)) if self.cycle_times else 0.0

    @property
    def cycle_max(self) -> float:
        return float(np.max(self.cycle_times)) if self.cycle_times else 0.0

    def summary(self) -> dict[str, Any]:
        return {
            "spec": self.task, "planner": self.planner, "world": self.world, "seed": self.seed,
            "success": self.success, "reason": self.reason, "cycles": self.cycles,
            "cycle_mean_s": self.cycle_mean, "cycle_max_s": self.cycle_max,
            "path_length_m": self.path_length, "completion_time_s": self.completion_time,
            "setup_s": self.setup_time,
            **(self.collisions.to_json() if self.collisions is not None else _UNMEASURED),
            **{f"{k}_mean_s": float(np.mean(v)) if v else 0.0
               for k, v in self.subproblem_times.items()},
        }


#: the fields of :func:`wall_record`: wall-clock measurements, different in every run
WALL_FIELDS = ("times", "keypoint_time")


def record(obs: Observation, result: CycleResult) -> dict[str, Any]:
    """One cycle as plain JSON-able data (``log.jsonl``): only what the seed determines, so
    two runs of one seed give the same bytes; the wall-clock side is :func:`wall_record`."""
    return {
        "t": obs.time,
        "remaining": sorted(result.remaining),
        "assignment": result.assignment,
        "status": {"waypoints": _s(result.waypoint_status), "timing": _s(result.timing_status),
                   "horizon": _s(result.horizon_status)},
        "events": [{"kind": e.kind, "node": e.node, "agent": e.agent, "detail": e.detail}
                   for e in result.events],
        "measured": {a: st.position.tolist() for a, st in obs.agents.items()},
        "commanded": {a: c.positions[0].tolist() for a, c in result.commands.items()},
        "collisions": obs.collisions.to_json() if obs.collisions is not None else None,
    }


def wall_record(obs: Observation, result: CycleResult) -> dict[str, Any]:
    """The wall-clock side of one cycle (``timing.jsonl``): solver and cycle times (s) and
    the time spent producing the keypoints (s), keyed by the simulated time ``t``."""
    return {"t": obs.time, "times": result.times, "keypoint_time": obs.extraction_time}


#: the collision fields of a run in a world that does not measure them: all None
_UNMEASURED = dict.fromkeys(CollisionSummary().to_json())


def _s(status) -> str | None:
    return status.value if status is not None else None


def run_episode(goc: Goc, backend, seed: int = 0, planner: str | None = None,
                time_limit: float | None = None,
                on_cycle: Callable[[Observation, CycleResult], None] | None = None,
                extra_disturbances: tuple[Disturbance, ...] = ()) -> EpisodeResult:
    """Run ``goc`` on ``backend`` until the graph is done and its success test holds, or
    ``time_limit`` simulated seconds pass. Always closes the backend."""
    controller = Controller(goc, planner)
    settings = goc.settings
    limit = time_limit if time_limit is not None else settings.time_limit
    scene = goc.sample_scene(seed)
    pending = list(goc.disturbances) + list(extra_disturbances)
    fired_events: list[tuple[float, str, str]] = []  # (time, kind, name)
    cycle_times: list[float] = []
    sub: dict[str, list[float]] = {"waypoints": [], "timing": [], "horizon": []}
    events: list[Event] = []
    path = 0.0
    reason = "time limit reached"
    success = False
    completion = limit
    setup = 0.0
    reports = []  # CollisionReport of every cycle's observation, if the world measures them
    try:
        obs = backend.start(scene)
        setup = controller.prepare(obs)
        last_pos = {a: st.position.copy() for a, st in obs.agents.items()}
        cycles = 0
        while obs.time <= limit:
            result = controller.step(obs)
            if obs.collisions is not None:
                reports.append(obs.collisions)
            cycles += 1
            cycle_times.append(result.times["total"])
            for k in sub:
                sub[k].append(result.times.get(k, 0.0))
            events.extend(result.events)
            for e in result.events:
                if e.kind in ("grasp", "release"):
                    fired_events.append((obs.time, e.kind, e.detail))
                if e.kind == "complete":
                    fired_events.append((obs.time, "complete", e.node))
            if on_cycle is not None:
                on_cycle(obs, result)
            if result.done:
                completion = obs.time
                success, reason = _judge(controller, goc, backend, obs,
                                         CollisionSummary.of(reports) if reports else None)
                break
            backend.command(result.commands)
            pending = _fire(backend, pending, obs.time, fired_events)
            backend.advance(settings.dt)
            obs = backend.observe()
            for a, st in obs.agents.items():
                path += float(np.linalg.norm(st.position - last_pos[a]))
                last_pos[a] = st.position.copy()
    finally:
        backend.close()
    return EpisodeResult(goc.name, controller.planner, getattr(backend, "name", "?"), seed,
                         success, reason, len(cycle_times), cycle_times, sub, path,
                         completion, events, setup,
                         CollisionSummary.of(reports) if reports else None)


def _judge(controller: Controller, goc: Goc, backend, obs: Observation,
           collisions: CollisionSummary | None = None) -> tuple[bool, str]:
    """Success and its reason once the graph is done.

    A simulator with ``settle`` (PyBullet) first lets physics run on and is judged on its
    ground truth, and must be ``at_rest``: a tower must still stand, not only have stood
    while the controller looked. A simulator with ``physical_failure`` also judges what
    keypoints cannot show (where poured liquid went): it returns the reason the run failed,
    or None. In a world whose contact report measures the real bodies
    (``contacts_are_physical``: PyBullet), a run whose deepest unplanned contact went beyond
    ``settings.max_penetration`` fails, whatever else it achieved (on a real cell that contact
    was a protective stop or a broken gripper), and that is its reason; the kinematic world's
    capsules are conservative by up to ~2 cm, so its figures are reported only. Every check
    runs, so what they record (the pour count) is there either way.
    """
    ok, reason = _judge_task(controller, goc, backend, obs)
    limit = goc.settings.max_penetration
    physical = getattr(backend, "contacts_are_physical", False)
    if physical and collisions is not None and collisions.max_penetration > limit:
        return False, (f"unplanned contact {collisions.max_penetration * 1e3:.1f} mm deep "
                       f"({collisions.deepest}; the limit is {limit * 1e3:.1f} mm)")
    return ok, reason


def _judge_task(controller: Controller, goc: Goc, backend,
                obs: Observation) -> tuple[bool, str]:
    """Whether the task itself succeeded (settled, at rest, physically), and why not."""
    settle = getattr(backend, "settle", None)
    if settle is not None:
        obs = settle()
        controller.keypoints.update(obs.keypoints)
    if not controller.satisfied(goc.success, obs):
        return False, "graph done but the success test fails"
    at_rest = getattr(backend, "at_rest", None)
    if at_rest is not None and not at_rest():
        return False, "objects still moving after the run settled"
    physical_failure = getattr(backend, "physical_failure", None)
    failure = physical_failure() if physical_failure is not None else None
    if failure is not None:
        return False, failure
    return True, "success"


def _fire(backend, pending: list[Disturbance], now: float,
          fired: list[tuple[float, str, str]]) -> list[Disturbance]:
    left = []
    for d in pending:
        due = d.at is not None and now >= d.at
        if d.on is not None:
            kind, name = d.on
            hits = [t for t, k, n in fired if k == kind and (n == name or
                                                              n.split(".")[0] == name)]
            due = bool(hits) and now >= hits[0] + d.delay
        if due:
            log.info("disturbance %s %s at %.2f s", d.kind, d.target, now)
            backend.disturb(DisturbanceAction(
                d.kind, d.target, np.array(d.delta) if d.delta else None,
                np.array(d.to) if d.to else None))
        else:
            left.append(d)
    return left
