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
from gocmpc.problem.feasibility import Finding, check_feasibility, diagnosis, static_findings

#: the controller's event for a cycle whose waypoint problem had no feasible solution
INFEASIBLE = "waypoint problem: no feasible assignment"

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
    #: why the task cannot be done, when the run ended for that (each located in the spec)
    findings: tuple[Finding, ...] = ()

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
            "findings": [{"location": f.span.location() if f.span else None, "node": f.node,
                          "relation": f.label, "residual": f.residual, "static": f.static,
                          "message": f.message()} for f in self.findings],
            **{f"{k}_mean_s": float(np.mean(v)) if v else 0.0
               for k, v in self.subproblem_times.items()},
        }


def record(obs: Observation, result: CycleResult) -> dict[str, Any]:
    """One cycle as plain JSON-able data (for logs)."""
    return {
        "t": obs.time,
        "times": result.times,
        "remaining": sorted(result.remaining),
        "assignment": result.assignment,
        "status": {"waypoints": _s(result.waypoint_status), "timing": _s(result.timing_status),
                   "horizon": _s(result.horizon_status)},
        "events": [{"kind": e.kind, "node": e.node, "agent": e.agent, "detail": e.detail}
                   for e in result.events],
        "measured": {a: st.position.tolist() for a, st in obs.agents.items()},
        "commanded": {a: c.positions[0].tolist() for a, c in result.commands.items()},
        "keypoint_time": obs.extraction_time,
        "collisions": obs.collisions.to_json() if obs.collisions is not None else None,
    }


#: the collision fields of a run in a world that does not measure them: all None
_UNMEASURED = dict.fromkeys(CollisionSummary().to_json())


def _s(status) -> str | None:
    return status.value if status is not None else None


def run_episode(goc: Goc, backend, seed: int = 0, planner: str | None = None,
                time_limit: float | None = None,
                on_cycle: Callable[[Observation, CycleResult], None] | None = None,
                extra_disturbances: tuple[Disturbance, ...] = (),
                precheck: bool = True) -> EpisodeResult:
    """Run ``goc`` on ``backend`` until the graph is done and its success test holds, or
    ``time_limit`` simulated seconds pass. Always closes the backend.

    With ``precheck`` a constraint that can never hold (found without a solve,
    :func:`gocmpc.problem.feasibility.static_findings`) ends the run before its first
    cycle. After ``settings.max_infeasible_cycles`` consecutive cycles without a feasible
    waypoint solution the run ends too; both give the reason and ``findings``, the
    constraints that cannot hold, located in the spec. A run in which no agent moves and no
    node completes for ``STALL_FACTOR`` times that many cycles ends with the unmet
    constraints of the nodes it was working towards (except on a dry-run backend)."""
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
    findings: tuple[Finding, ...] = ()
    infeasible = 0
    still = 0  # consecutive cycles in which no agent moved and no node completed
    previous = None
    try:
        obs = backend.start(scene)
        if precheck:
            findings = tuple(static_findings(goc, scene))
            if findings:
                reason = "constraints that can never hold:\n" + diagnosis(findings)
                completion = obs.time
                raise _Stop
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
            infeasible = infeasible + 1 if any(
                e.kind == "solver_failure" and e.detail == INFEASIBLE for e in result.events) \
                else 0
            moved = 0.0 if previous is None else max(
                (float(np.linalg.norm(st.position - previous[a])) for a, st in obs.agents.items()
                 if a in previous), default=0.0)
            previous = {a: st.position.copy() for a, st in obs.agents.items()}
            progressed = any(e.kind in ("complete", "reopen", "grasp", "release")
                             for e in result.events)
            # a dry run moves nothing on purpose
            still = still + 1 if moved < STILL and not progressed and not result.done and \
                not getattr(backend, "dry_run", False) else 0
            if still >= STALL_FACTOR * settings.max_infeasible_cycles:
                completion = obs.time
                reason = _stall_reason(controller, goc, obs, still)
                break
            if infeasible >= settings.max_infeasible_cycles and not result.done:
                findings = tuple(check_feasibility(
                    goc, scene, set(controller.remaining), keypoints=controller.keypoints,
                    poses={a: (st.position, st.angles) for a, st in obs.agents.items()},
                    assignment=controller.assignment))
                completion = obs.time
                reason = (f"no feasible waypoint solution for {infeasible} consecutive cycles; "
                          + ("constraints that cannot hold:\n" + diagnosis(findings)
                             if findings else
                             "each remaining node's constraints hold on their own from the "
                             "current scene, so they conflict between nodes (remaining: "
                             + ", ".join(sorted(controller.remaining)) + ")"))
                break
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
    except _Stop:
        pass
    finally:
        backend.close()
    return EpisodeResult(goc.name, controller.planner, getattr(backend, "name", "?"), seed,
                         success, reason, len(cycle_times), cycle_times, sub, path,
                         completion, events, setup,
                         CollisionSummary.of(reports) if reports else None, findings)


#: an agent that moved less than this in a cycle (m) stood still
STILL = 1e-4
#: a run in which no agent moves and no node completes for this many times
#: ``settings.max_infeasible_cycles`` cycles has stalled (the waypoints may be feasible, but
#: the tracking does not reach them: e.g. collision avoidance keeps what is carried out)
STALL_FACTOR = 2


def _stall_reason(controller: Controller, goc: Goc, obs: Observation, cycles: int) -> str:
    """Why a run that stopped moving is stuck: the unmet waypoint constraints of the nodes
    it is working towards (no remaining predecessor), each at its spec location."""
    remaining = controller.remaining
    lines = []
    for n in goc.nodes:
        if n not in remaining or any(u in remaining for u in goc.graph.predecessors(n)):
            continue
        for c in goc.node(n).waypoint:
            if c.residual is None:
                continue
            try:
                v = controller.violation(c, obs)
            except (KeyError, ValueError):  # an agent slot not assigned yet
                continue
            if v > goc.settings.epsilon:
                where = c.span.location() if c.span is not None else "<spec>"
                lines.append(f"{where}: error: {n} (waypoint): `{c.label}` not reached "
                             f"(residual {v:.3g} now)")
    head = (f"no progress for {cycles} cycles: no agent moved and no node completed, though "
            "the waypoint problem is solved (the tracking does not get there: e.g. collision "
            "avoidance keeps the arm or what it carries out)")
    return head + (":\n" + "\n".join(lines) if lines else "")


class _Stop(Exception):
    """Internal: the run ends before its first cycle."""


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
