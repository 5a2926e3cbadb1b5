"""Running a task: the closed loop of observe -> controller cycle -> command -> advance.

:func:`run_episode` drives any Backend at the controller's rate, fires the spec's scripted
disturbances (at a time, or a delay after an event such as ``grasp red``), and measures what
the paper's tables report: success, cycle times (mean, max, per subproblem), total
end-effector path length and completion time, and, from a simulator that reports them, the
unplanned contacts and the smallest arm-to-arm clearance (:class:`CollisionSummary`; a run
with a contact deeper than ``settings.run.max_penetration`` is not a success). ``on_cycle`` receives every cycle's record so
a caller can log it as it happens (the CLI flushes a JSON-lines log).

**Clocks.** ``clock="frozen"`` (the library default; the CLI and benchmarks default to
honest, or to ``$GOCMPC_CLOCK``) stops the world while the controller thinks: each cycle the
world advances ``dt`` however long the cycle took.
``clock="honest"`` charges compute time as a real cell would see it: the world first runs on
for the cycle's latency (observation to command, wall clock) under the *previous* command,
which the agents execute as a servo does (along its H targets, holding at the last), then
takes the new command (timed from its observation) for the rest of the period, which lasts
``max(dt, latency + preparation)`` (:meth:`Controller.prepare_next`, the work for the next
cycle that needs no new observation, runs after the command is out). A planner's result exists in simulated time only once its wall time has
passed since its request (the loop waits for the wall clock when the simulation would
overtake a planner still working). ``clock="realtime"`` runs the world in wall-clock time
(pacing each period to ``dt``); a backend with ``realtime = True`` (the UR5e arms) always runs
so. An agent whose last command runs out before the next arrives holds still: a
``plan_expired`` event and seconds per agent.

**Planners.** ``planners="sync"`` (the default with the frozen clock) runs the whole cycle in
order, deterministically: the same seed gives the same run. ``"process"`` (the default
otherwise) or ``"thread"`` run the waypoint and timing planners in a
:class:`~gocmpc.mpc.workers.PlannerWorker` beside the tracker, which then only tracks.

**Stopping.** ``stop`` (:class:`~gocmpc.mpc.stop.StopRequest`), set from any thread, or a
Ctrl-C, ends the run within one tracker cycle whatever a planner is doing; the agents are
stopped and the result's ``reason`` says why (``stopped`` is True).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gocmpc.errors import BackendError, GocmpcError
from gocmpc.geometry.bodies import shape_capsules
from gocmpc.ir.goc import Disturbance, Goc
from gocmpc.ir.refs import object_of, step_of
from gocmpc.mpc.controller import Controller, CycleResult, waypoints_failed
from gocmpc.mpc.events import PROGRESS, Event, EventKind
from gocmpc.mpc.interface import (
    AgentCommand,
    CollisionSummary,
    DescribesAgents,
    DisturbanceAction,
    Observation,
    SimulatedBackend,
)
from gocmpc.mpc.stop import INTERRUPTED, StopRequest
from gocmpc.problem.feasibility import Finding, check_feasibility, diagnosis, static_findings

#: the controller's event for a cycle whose waypoint problem had no feasible solution

log = logging.getLogger(__name__)

CLOCKS = ("frozen", "honest", "realtime")
PLANNERS = ("sync", "thread", "process")
#: environment variable for the clock of the CLI and the benchmarks when none is given
#: (honest without it); the test suite sets it to frozen, so no test depends on how fast
#: the machine is
CLOCK_ENV = "GOCMPC_CLOCK"
#: longest single wait (s) for a planner or the wall clock between looks at the stop request
STOP_POLL = 0.02


@dataclass(frozen=True)
class FailedRelation:
    """A relation of the success test that did not hold at the end of a run: its text, where
    the spec wrote it, how far from zero its residual was (``residual``: the largest
    component, absolute for an equality, in the relation's units: m, rad) and how far it may
    be (``limit``: its own tolerance plus ``settings.epsilon``)."""

    label: str
    location: str | None
    residual: float
    limit: float

    def message(self) -> str:
        where = self.location or "<spec>"
        return (f"{where}: error: success `{self.label}` fails: residual {self.residual:.4g}"
                f" > {self.limit:.4g}")

    def to_json(self) -> dict[str, Any]:
        return {"location": self.location, "relation": self.label,
                "residual": self.residual if np.isfinite(self.residual) else None,
                "limit": self.limit}


@dataclass
class EpisodeResult:
    """Outcome of one run; times in seconds, lengths in metres.

    ``latencies`` (wall s per cycle, observation to command), ``plan_ages`` (simulated s, age
    of the plan followed, external planners only), ``expired``/``waiting`` (agent -> simulated
    s it held at the end of a run-out command / stood still waiting for a plan),
    ``planner_cpu`` (planner -> CPU s of each plan taken) and ``plans``/``rejected`` (plans
    taken / refused as contradicting the tracker) measure the real-time behaviour."""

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
    clock: str = "frozen"
    planners: str = "sync"
    latencies: list[float] = field(default_factory=list)
    plan_ages: list[float] = field(default_factory=list)
    expired: dict[str, float] = field(default_factory=dict)
    waiting: dict[str, float] = field(default_factory=dict)
    planner_cpu: dict[str, list[float]] = field(default_factory=dict)
    plans: int = 0
    rejected: int = 0
    stopped: bool = False
    #: contacts and clearance over the run's cycles; None if the world does not measure them
    collisions: CollisionSummary | None = None
    #: why the task cannot be done, when the run ended for that (each located in the spec)
    findings: tuple[Finding, ...] = ()
    #: the relations of the success test that failed when the graph was done
    failed_success: tuple[FailedRelation, ...] = ()
    #: path relations broken beyond tolerance for longer than settings.path_grace (JSON
    #: records of :class:`gocmpc.mpc.controller.PathViolation`); any makes the run fail
    path_violations: list[dict] = field(default_factory=list)
    #: where a liquid's particles ended when the run was judged (``target``, ``inside``,
    #: ``total``, ``needed``: the fraction the pour needs); None without a liquid
    poured: dict[str, Any] | None = None

    @property
    def cycle_mean(self) -> float:
        return float(np.mean(self.cycle_times)) if self.cycle_times else 0.0

    @property
    def cycle_max(self) -> float:
        return float(np.max(self.cycle_times)) if self.cycle_times else 0.0

    def latency(self, q: float) -> float:
        """The ``q``-th percentile (0-100) of the command latency, s."""
        return float(np.percentile(self.latencies, q)) if self.latencies else 0.0

    @property
    def plan_expired(self) -> int:
        return sum(1 for e in self.events if e.kind == EventKind.PLAN_EXPIRED)

    def summary(self) -> dict[str, Any]:
        return {
            "spec": self.task, "planner": self.planner, "world": self.world, "seed": self.seed,
            "success": self.success, "reason": self.reason, "cycles": self.cycles,
            "cycle_mean_s": self.cycle_mean, "cycle_max_s": self.cycle_max,
            "path_length_m": self.path_length, "completion_time_s": self.completion_time,
            "setup_s": self.setup_time,
            **(self.collisions.to_json() if self.collisions is not None else _UNMEASURED),
            "findings": [{"location": f.location.location() if f.location else None, "node": f.node,
                          "relation": f.label, "residual": f.residual, "static": f.static,
                          "message": f.message()} for f in self.findings],
            "success_failures": [f.to_json() for f in self.failed_success],
            "path_violations": self.path_violations,
            "poured": self.poured,
            **{f"{k}_mean_s": float(np.mean(v)) if v else 0.0
               for k, v in self.subproblem_times.items()},
            "clock": self.clock, "planners": self.planners, "stopped": self.stopped,
            "latency_p50_s": self.latency(50), "latency_p99_s": self.latency(99),
            "latency_max_s": max(self.latencies, default=0.0),
            "plan_age_mean_s": float(np.mean(self.plan_ages)) if self.plan_ages else 0.0,
            "plan_age_max_s": max(self.plan_ages, default=0.0),
            "plans": self.plans, "plans_rejected": self.rejected,
            "plan_expired": self.plan_expired,
            "expired_s": {a: round(v, 4) for a, v in self.expired.items()},
            "waiting_s": {a: round(v, 4) for a, v in self.waiting.items()},
            "planner_cpu_s": {k: float(np.sum(v)) for k, v in self.planner_cpu.items()},
            "planner_cpu_mean_s": {k: float(np.mean(v)) if v else 0.0
                                   for k, v in self.planner_cpu.items()},
        }


#: the fields of :func:`wall_record`: wall-clock measurements, different in every run
WALL_FIELDS = ("times", "keypoint_time", "latency")


def joint_states(backend, obs: Observation) -> dict[str, np.ndarray]:
    """Measured joint positions (6,) rad of every articulated agent: the observation's, or
    for a world that does not put them there, its ``joint_positions(agent)`` (PyBullet);
    agents without joints (points) are left out."""
    out = {a: st.joints for a, st in obs.agents.items() if st.joints is not None}
    lookup = getattr(backend, "joint_positions", None)
    if lookup is not None:
        for a in obs.agents:
            if a not in out:
                try:
                    out[a] = np.asarray(lookup(a), float)
                except GocmpcError:
                    pass  # a point agent: no joints
    return out


def record(obs: Observation, result: CycleResult,
           joints: dict[str, np.ndarray] | None = None) -> dict[str, Any]:
    """One cycle as plain JSON-able data (``log.jsonl``, for replay and export): only what
    the seed determines, so two runs of one seed give the same bytes; the wall-clock side
    (solver and cycle times, latency) is :func:`wall_record` (``timing.jsonl``).

    Readers may rely on every key below; newer keys are only ever added. Positions are world
    frame (m), angles rpy (rad) relative to the neutral tool orientation, times s:
    ``measured``/``angles``/``gripper``/``joints`` per agent (``joints`` only for agents
    whose joint positions are known), ``keypoints`` as observed (``object.keypoint`` -> (3,)),
    ``commanded`` the first horizon target, ``plan`` the whole short-horizon plan (H, 3),
    ``spline`` the timed spline sampled from now (K, 3), ``waypoints`` the agent's remaining
    nodes in visiting order as ``[node, [x, y, z]]``. ``joints`` (agent -> (6,) rad) replaces
    the observation's (see :func:`joint_states`).
    """
    plan = result.paths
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
        "angles": {a: _r(st.angles) for a, st in obs.agents.items()},
        "gripper": {a: bool(st.gripper_closed) for a, st in obs.agents.items()},
        "joints": {a: _r(q) for a, q in (joints if joints is not None else {
            a: st.joints for a, st in obs.agents.items() if st.joints is not None}).items()},
        "keypoints": {k: _r(v) for k, v in obs.keypoints.items()},
        "plan": {a: _r(c.positions) for a, c in result.commands.items()},
        "spline": {a: _r(x) for a, x in plan.splines.items()} if plan else {},
        "waypoints": {a: [[n, _r(x)] for n, x in seq] for a, seq in plan.waypoints.items()}
        if plan else {},
        "iterations": dict(result.iterations),
        "plan_id": result.plan,
        "plan_age": result.plan_age,
        "adopted": result.adopted,
        "waiting": list(result.waiting),
        "expired": result.expired,
        "collisions": obs.collisions.to_json() if obs.collisions is not None else None,
    }


def wall_record(obs: Observation, result: CycleResult) -> dict[str, Any]:
    """The wall-clock side of one cycle (``timing.jsonl``): solver and cycle times (s), the
    time spent producing the keypoints (s) and the command latency, keyed by the simulated
    time ``t``."""
    return {"t": obs.time, "times": result.times, "keypoint_time": obs.extraction_time,
            "latency": result.latency}


def _r(x) -> list:
    """An array as nested lists rounded to 1 µm / 1 µrad: the log stays small and exact
    enough to replay; NaN (an unseen keypoint) becomes null so the line stays valid JSON."""
    a = np.round(np.asarray(x, dtype=float), 6)
    return np.where(np.isfinite(a), a, None).tolist() if not np.all(np.isfinite(a)) \
        else a.tolist()


#: the collision fields of a run in a world that does not measure them: all None
_UNMEASURED = dict.fromkeys(CollisionSummary().to_json())


def _s(status) -> str | None:
    return status.value if status is not None else None


def clock_and_planners(clock: str, planners: str | None = None) -> tuple[str, str]:
    """The clock and planner mode of a run (module docstring): ``planners`` None is the
    clock's default, ``sync`` on the frozen clock and ``process`` otherwise. Raises
    GocmpcError naming the unknown value."""
    if clock not in CLOCKS:
        raise GocmpcError(f"unknown clock {clock!r} (one of {', '.join(CLOCKS)})")
    mode = planners or ("sync" if clock == "frozen" else "process")
    if mode not in PLANNERS:
        raise GocmpcError(f"unknown planner mode {mode!r} (one of {', '.join(PLANNERS)})")
    return clock, mode


class _Standing:
    """The stretch of cycles, since a node was last done (cycles spent waiting for a plan or
    holding a node for its dwell left out), in which no agent got ``still`` m from where it
    last counted as moving: its length in ``cycles`` and the new plans adopted within it in
    ``plans``.

    Distance from an anchor, not motion per cycle: an arm held off by a disabled one dithered
    0.03-0.15 mm a cycle around one point for 110 s, and each cycle above 0.1 mm counted as
    moving (trial 13, F5); a wipe held up by a ridge that creeps along its stroke leaves its
    anchor by a millimetre now and then and goes on (a window of 1 cm in 40 cycles stopped
    it). The plans matter with planners beside the tracker: a starved planner (two busy
    processes beside the run) took longer than the stall's cycles to replace a plan that
    ended short of its node, and a run is not stalled before its planners have had their
    say."""

    def __init__(self, still: float):
        self.still = still
        self._anchor: dict[str, np.ndarray] = {}
        self.clear()

    def clear(self) -> None:
        self.cycles = 0
        self.plans = 0

    def add(self, obs: Observation, adopted: bool) -> None:
        moved = False
        for agent, st in obs.agents.items():
            anchor = self._anchor.get(agent)
            if anchor is None or float(np.linalg.norm(st.position - anchor)) >= self.still:
                self._anchor[agent] = st.position.copy()
                moved = moved or anchor is not None
        if moved:
            self.cycles = self.plans = 0
        else:
            self.cycles += 1
            self.plans += adopted


def _expired(last: dict[str, tuple[float, AgentCommand]], now: float, until: float,
             at_rest: float) -> dict[str, float]:
    """Seconds of [now, until] each agent spends holding at the end of its last command
    (``last``: agent -> (origin, command)) while that command still meant to move (its last
    target velocity above ``at_rest`` m/s)."""
    out = {}
    for agent, (origin, cmd) in last.items():
        end = origin + cmd.dt * len(cmd.positions)
        held = until - max(end, now)
        if held > 1e-9 and float(np.linalg.norm(cmd.velocities[-1])) > at_rest:
            out[agent] = held
    return out


def _await_plan(worker, stop: StopRequest) -> None:
    while not worker.receive(STOP_POLL):
        if stop.requested:
            return


def _honest_plan(worker, now: float, stop: StopRequest):
    """The worker's plan if it exists at simulated time ``now`` (its wall time charged); waits
    while the planner, still working, could in simulated time have been done by ``now``."""
    while worker.busy and not stop.requested:
        ahead = (now - worker.sent_time) - (time.monotonic() - worker.sent_wall)
        if worker.receive(min(max(ahead, 0.0), STOP_POLL)) or ahead <= 0.0:
            break
    if worker.arrived is not None and worker.available_at <= now:
        return worker.take()
    return None


def run_episode(goc: Goc, backend, seed: int = 0, planner: str | None = None,
                time_limit: float | None = None,
                on_cycle: Callable[[Observation, CycleResult], None] | None = None,
                extra_disturbances: tuple[Disturbance, ...] = (), clock: str = "frozen",
                planners: str | None = None, stop: StopRequest | None = None,
                plan_hook: Callable[[], None] | None = None,
                precheck: bool = True) -> EpisodeResult:
    """Run ``goc`` on ``backend`` until the graph is done and its success test holds,
    ``time_limit`` simulated seconds pass, or ``stop`` is requested (see the module
    docstring for ``clock`` and ``planners``; ``plan_hook`` runs at the start of every
    planning pass). Always closes the backend and the planner worker.

    With ``precheck`` a constraint that can never hold (found without a solve,
    :func:`gocmpc.problem.feasibility.static_findings`) ends the run before its first
    cycle. After ``settings.run.max_infeasible_cycles`` consecutive cycles without a feasible
    waypoint solution the run ends too; both give the reason and ``findings``, the
    constraints that cannot hold, located in the spec. A run in which no agent moves and no
    node completes for ``run.stall_factor`` times that many cycles ends with the unmet
    constraints of the nodes it was working towards (except on a dry-run backend): the
    waypoints may be feasible, but the tracking does not reach them (e.g. collision
    avoidance keeps what is carried out).

    Long (~200 lines) on purpose: it is the one loop of an episode, and the order of a
    cycle's steps (adopt a plan, step, charge the latency, record, judge, command, fire
    disturbances, advance, observe) is the behaviour; split into helpers, that order and the
    state the steps share (the clock, the last commands, the stall counters) would be spread
    over many signatures."""
    if getattr(backend, "realtime", False):
        clock = "realtime"  # a real world runs on its own clock
    clock, mode = clock_and_planners(clock, planners)
    stop = stop if stop is not None else StopRequest()
    external = mode != "sync"
    if isinstance(backend, DescribesAgents):
        # the controller, its planners and the scene model the agents the world really has
        goc = dataclasses.replace(goc, agents=backend.describe_agents(goc.agents))
    controller = Controller(goc, planner, external=external,
                            plan_hook=None if external else plan_hook)
    controller.stop = stop
    controller.compensate = clock != "frozen"
    settings = goc.settings
    dt = settings.dt
    limit = time_limit if time_limit is not None else settings.run.time_limit
    scene = goc.sample_scene(seed)
    pending = list(goc.disturbances) + list(extra_disturbances)
    disturbed: list[Event] = []  # disturbances applied since the last cycle
    fired_events: list[tuple[float, str, str]] = []  # (time, kind, name)
    cycle_times: list[float] = []
    sub: dict[str, list[float]] = {"waypoints": [], "timing": [], "horizon": []}
    events: list[Event] = []
    out = EpisodeResult(goc.name, controller.planner, getattr(backend, "name", "?"), seed,
                        False, "time limit reached", 0, cycle_times, sub, 0.0, limit, events,
                        clock=clock, planners=mode)
    sim_realtime = clock == "realtime" and not getattr(backend, "realtime", False)
    worker = None
    last: dict[str, tuple[float, AgentCommand]] = {}
    reports = []  # CollisionReport of every cycle's observation, if the world measures them
    infeasible = 0
    window = settings.run.stall_factor * settings.run.max_infeasible_cycles
    standing = _Standing(settings.run.still)
    try:
        t0 = time.perf_counter()
        # the backend first: a worker interpreter loading beside a real arm's start-up (on a
        # busy machine) delayed it past the arm's watchdog
        obs = backend.start(scene)
        if precheck:
            out.findings = tuple(static_findings(goc, scene))
            if out.findings:
                out.reason = "constraints that can never hold:\n" + diagnosis(out.findings)
                out.completion_time = 0.0
                raise _Stop
        if external:
            from gocmpc.mpc.workers import PlannerWorker

            worker = PlannerWorker(goc, planner, mode, plan_hook)
            worker.submit(controller.request(obs), obs.time, prepare=True)
            _await_plan(worker, stop)
            if worker.arrived is not None and controller.adopt(worker.take()):
                out.plans += 1
        else:
            controller.prepare(obs)
        controller.warm_up(obs)  # one-time costs of the tracker's first solves, not its latency
        out.setup_time = time.perf_counter() - t0
        if getattr(backend, "realtime", False):
            obs = backend.observe()  # the world went on during the set-up
            # ... but nothing moved (no command was sent): the first plan starts from here
            controller.rebase(obs.time)
        start = obs.time  # the time limit counts from the first cycle
        last_pos = {a: st.position.copy() for a, st in obs.agents.items()}
        wall_obs = time.monotonic()
        while obs.time - start <= limit and not stop.requested:
            if worker is not None:
                plan = _honest_plan(worker, obs.time, stop) if clock == "honest" else \
                    (worker.take() if worker.receive(0.0) else None)
                if plan is not None:
                    if controller.adopt(plan):
                        out.plans += 1
                    else:
                        out.rejected += 1
                if stop.requested:
                    break
            # latency: from the observation (the waits above only keep the simulation
            # behind the planners' wall clock, which a real cell does not need)
            wall_start = wall_obs if clock == "realtime" else time.monotonic()
            result = controller.step(obs)
            latency = time.monotonic() - wall_start
            charge = 0.0 if clock == "frozen" else latency
            expired = _expired(last, obs.time, obs.time + charge, settings.run.at_rest)
            result = dataclasses.replace(result, latency=latency, expired=expired)
            result.events[:0], disturbed = disturbed, []  # fired after the last cycle's log
            if worker is not None and worker.idle and not result.done:
                worker.submit(controller.request(obs), obs.time + charge)
            if obs.collisions is not None:
                reports.append(obs.collisions)
            cycle_times.append(result.times["total"])
            out.latencies.append(latency)
            if result.plan_age is not None:
                out.plan_ages.append(result.plan_age)
            for k in sub:
                sub[k].append(result.times.get(k, 0.0))
            for k, v in result.adopted.items():
                if k.endswith("_cpu_s"):
                    out.planner_cpu.setdefault(k.removesuffix("_cpu_s"), []).append(v)
            period = dt if clock == "frozen" else max(dt, latency)
            for a in result.waiting:
                out.waiting[a] = out.waiting.get(a, 0.0) + period
            for a, held in expired.items():
                out.expired[a] = out.expired.get(a, 0.0) + held
                result.events.append(Event(obs.time, EventKind.PLAN_EXPIRED, agent=a,
                                           detail=f"held {held:.3f} s at the end of its plan"))
            events.extend(result.events)
            for e in result.events:
                if e.kind in (EventKind.GRASP, EventKind.RELEASE):
                    fired_events.append((obs.time, e.kind, e.detail))
                if e.kind == EventKind.COMPLETE:
                    fired_events.append((obs.time, EventKind.COMPLETE, e.node))
            if on_cycle is not None:
                on_cycle(obs, result)
            # with planners beside the tracker a waypoint failure comes with the plan that
            # reports it, and the cycles between plans say nothing: count plans, not cycles
            # (counted per cycle, the count fell back to 0 at the next cycle and an infeasible
            # spec ran to its time limit on the honest clock; trial 14, F2)
            if worker is None or result.adopted:
                infeasible = infeasible + 1 if waypoints_failed(result.events) else 0
            progressed = any(e.kind in PROGRESS
                             for e in result.events)
            # a dry run moves nothing on purpose; agents standing because the plan for their
            # next part has not arrived wait for slow planners, they are not stalled (on a
            # loaded machine a planner took 1.6 s, and the waiting counted towards the stall
            # that ended a pick-and-pour which the next plan would have finished)
            if progressed or result.done or getattr(backend, "dry_run", False):
                standing.clear()
            elif not result.waiting and not controller.dwelling:
                # ... nor is a node held for its dwell (in PyBullet a 2 s pour's tip counted
                # as standing from the cycles before its dwell began, and stalled)
                standing.add(obs, bool(result.adopted))
            stalled = standing.cycles >= window and (worker is None or
                                                     standing.plans >= settings.run.stall_plans)
            if stalled and not infeasible:
                out.completion_time = obs.time - start
                out.reason = _stall_reason(controller, goc, obs, window)
                break
            # standing while the last plans found no waypoints is that, not a tracking stall
            if (infeasible >= settings.run.max_infeasible_cycles or stalled) and not result.done:
                findings = tuple(check_feasibility(
                    goc, scene, set(controller.remaining), keypoints=controller.keypoints,
                    poses={a: (st.position, st.angles) for a, st in obs.agents.items()},
                    assignment=controller.assignment))
                out.findings = findings
                out.completion_time = obs.time - start
                unit = "cycles" if worker is None else "plans"
                # stopped standing before the count was full: say so, not "for 11 plans"
                # as if that were the limit (trial 15, finding 4)
                head = f"no feasible waypoint solution for {infeasible} consecutive {unit}; " \
                    if infeasible >= settings.run.max_infeasible_cycles else \
                    (f"no agent moved and no node completed for {standing.cycles} cycles, and "
                     f"the last {infeasible} {unit} found no feasible waypoint solution; ")
                out.reason = (head
                              + ("constraints that cannot hold:\n" + diagnosis(findings)
                                 if findings else _not_a_number(controller)
                                 or _unexplained(controller) + _bodies_reason(controller, obs))
                              + _stopped_on(controller))
                break
            if result.done:
                out.completion_time = obs.time - start
                out.success, out.reason, out.failed_success = _judge(
                    controller, goc, backend, obs,
                    CollisionSummary.of(reports) if reports else None)
                break
            commands = {a: c if c.time is not None else dataclasses.replace(c, time=obs.time)
                        for a, c in result.commands.items()}
            if clock == "honest" or sim_realtime:
                backend.advance(charge)  # the old command runs on while the cycle computes
            backend.command(commands)
            last = {a: (c.time, c) for a, c in commands.items()}
            pending = _fire(backend, pending, obs.time, fired_events, disturbed)
            # the next cycle's preparation runs while the command executes; a period lasts
            # at least the whole of the tracker's work
            wall_prep = time.monotonic()
            controller.prepare_next()
            if clock == "honest":
                period = max(period, latency + time.monotonic() - wall_prep)
            if sim_realtime:
                stop.wait(wall_obs + dt - time.monotonic())
                backend.advance(time.monotonic() - wall_obs - charge)
            elif clock == "realtime":
                backend.advance(dt)  # a real world paces itself: dt after the last advance
            else:
                backend.advance(period - charge)
            obs = backend.observe()
            wall_obs = time.monotonic()
            for a, st in obs.agents.items():
                out.path_length += float(np.linalg.norm(st.position - last_pos[a]))
                last_pos[a] = st.position.copy()
    except _Stop:
        pass
    except KeyboardInterrupt:
        stop.request(INTERRUPTED)
    except BackendError:
        if not stop.requested:  # a fault the stop caused (an arm halted by Ctrl-C) is the stop
            raise
    finally:
        if worker is not None:
            worker.close()
        backend.close()
    count = getattr(backend, "last_pour", None)  # recorded when the run was judged
    if count is not None:
        out.poured = {"target": count.target, "inside": count.inside, "total": count.total,
                      "needed": getattr(backend, "pour_fraction", None)}
    if stop.requested and not out.success:
        out.stopped = True
        out.reason = stop.reason or "stopped"
    elif out.reason == "time limit reached" and cycle_times:
        out.reason = _time_limit_reason(controller, goc, obs, events)
    if not out.success and not out.stopped and out.plan_expired:
        out.reason += _fell_behind(out)
    out.cycles = len(cycle_times)
    out.path_violations = [v.to_json() for v in controller.path_violations]
    out.collisions = CollisionSummary.of(reports) if reports else None
    return out



def _fell_behind(out: EpisodeResult) -> str:
    """A failed run's note that agents ran out of plan: the planners fell behind the world
    (a loaded machine on the honest clock), which can be the cause (an arm left standing
    by a part it let go of, pushing it as the world moved on) that the reason above does
    not name."""
    waited = max(out.expired.values(), default=0.0)
    return (f"\nnote: the planners fell behind the world: {out.plan_expired} time(s) an agent"
            f" ran out of plan (up to {waited:.1f} s stopped; plans up to "
            f"{max(out.plan_ages, default=0.0):.1f} s old); the machine may be loaded: "
            "`--clock frozen` runs the task without the planners' delay")


def _stall_reason(controller: Controller, goc: Goc, obs: Observation, cycles: int) -> str:
    """Why a run that stopped moving is stuck: the unmet waypoint constraints of the nodes
    it is working towards (no remaining predecessor), each at its spec location."""
    lines = _unmet_frontier(controller, goc, obs) + _closest_agents(controller, goc) + \
        _closest_objects(controller, goc)
    head = (f"no progress for {cycles} cycles: no agent moved and no node completed, though "
            "the waypoint problem is solved (the tracking does not get there: e.g. collision "
            "avoidance keeps the arm or what it carries out)")
    return head + (":\n" + "\n".join(lines) if lines else "")


def _closest_agents(controller: Controller, goc: Goc) -> list[str]:
    """The pairs of agents within the collision margin and a centimetre of each other (the
    rows that hold an arm off another), closest first, naming a disabled one: its frozen
    body stays where it stopped, and nothing will move it out of the way."""
    report = controller.clearance
    model = controller.collisions
    if report is None or model is None or not report.pairs:
        return []
    names = goc.agent_names
    lines = []
    for (i, j), gap in sorted(report.pairs.items(), key=lambda kv: kv[1]):
        if gap >= model.settings.margin + 0.01:
            break
        off = [names[k] for k in (i, j) if names[k] in controller.disabled]
        line = (f"{names[i]} is {100 * gap:.1f} cm from {names[j]} (collision avoidance keeps "
                f"arms {100 * model.settings.margin:.1f} cm apart")
        line += "".join(f"; {a} is disabled: its body stays where it stopped" for a in off)
        lines.append(line + ")")
    return lines


def _closest_objects(controller: Controller, goc: Goc, most: int = 3) -> list[str]:
    """The objects the arms (and what they carry) stand closest to, within the collision
    margin and a centimetre (the rows that hold a stuck arm off), closest first: which
    object is in the way, the clearance the rows keep from it, and, for a box or cylinder
    whose capsule reaches well above its top face, how far (a gap to that capsule is not a
    gap to the object)."""
    report = controller.clearance
    model = controller.collisions
    if report is None or model is None or not report.objects:
        return []
    limit = model.settings.margin + 0.01
    near = sorted((gap, i, body, name) for (i, body, name), gap in report.objects.items()
                  if gap < limit)
    seen, lines = set(), []
    for gap, i, body, name in near:
        agent = goc.agent_names[i]
        part = f"{agent}'s {body.removeprefix('held:')} (held)" if body.startswith("held:") \
            else body if "." in body else f"{agent}.{body}"
        if (part, name) in seen:
            continue
        seen.add((part, name))
        # the palm and fingers keep only close_margin from objects (they come down beside
        # the one they grasp), links and held objects the full margin
        gripper = not body.startswith("held:") and ("gripper" in body or "finger" in body)
        keep = model.settings.close_margin if gripper else model.settings.margin
        what = "the gripper" if gripper else "it"
        line = (f"{part} is {100 * gap:.1f} cm from {name} (collision avoidance keeps "
                f"{what} {100 * keep:.1f} cm clear")
        over = _capsule_overreach(model.objects.get(name))
        if over is not None:
            line += (f"; {name} counts as the capsule around it, which reaches "
                     f"{100 * over:.1f} cm above its top face")
        lines.append(line + ")")
        if len(lines) == most:
            break
    return lines


#: a capsule reaching less than this (m) above its object's top face is not worth naming
#: (a 5 cm cube's: 1.45 cm)
_OVERREACH_NOTED = 0.02


def _capsule_overreach(info) -> float | None:
    """How far (m) above the top face of an upright box or cylinder its collision capsules
    reach, if more than ``_OVERREACH_NOTED``: a tall box (a post) is one capsule reaching
    2.2 cm above its top face or more, and what stands on it may be inside that capsule (a
    wide box or cylinder is tiled: about 1.5 cm, a thin one (a tray) 1.5 mm,
    :func:`gocmpc.geometry.bodies.box_capsules`, :func:`~gocmpc.geometry.bodies.cylinder_capsules`)."""
    if info is None or info.shape not in ("box", "cylinder") or \
            any(abs(a) > 1e-6 for a in info.orientation[:2]):
        return None
    top = info.size[2] / 2 if info.shape == "box" else info.size[1] / 2
    reach = max(max(a[2], b[2]) + r for a, b, r in shape_capsules(info.shape, info.size))
    return reach - top if reach - top > _OVERREACH_NOTED else None


def _stopped_on(controller: Controller, most: int = 3) -> str:
    """The relations the waypoint solver stopped on in the last cycle that found no
    waypoints: per solve tried (one per candidate assignment, in the order tried), the row of
    the largest residual at IPOPT's last iterate, where the spec wrote it, and by how much it
    is off (in the row's units: the relation's, m or rad; the squared distance for the reach
    and separation rows the problem adds itself); "" if no solve got that far."""
    seen, lines = set(), []
    for r in controller.failed_solves:
        if not r.worst or (r.worst, r.worst_at) in seen or \
                not (r.not_a_number or np.isfinite(r.violation)):
            continue
        seen.add((r.worst, r.worst_at))
        where = r.worst_at or '<waypoint problem>'
        lines.append(f"{where}: note: the waypoint solver stopped on `{r.worst}`, "
                     + ("whose value or derivative is not a number (NaN) there"
                        if r.not_a_number else f"beyond its bounds by {r.violation:.4g}"))
        if len(lines) == most:
            break
    return "\nwhere it stopped (the largest residual):\n" + "\n".join(lines) if lines else ""


def _not_a_number(controller: Controller) -> str:
    """The waypoint stop's reason when the last solves failed on a NaN ("" if not): the
    problem has no derivative where the solver evaluated it, whatever is feasible (trial
    15: a norm at zero was blamed on the arms' bodies)."""
    solves = controller.failed_solves
    if not solves or not all(r.not_a_number for r in solves):
        return ""
    rows = sorted({f"`{r.worst}`" for r in solves})
    return ("the waypoint solver met a value that is not a number (NaN) in "
            + ", ".join(rows) + ": a relation without a derivative where the solver "
            "evaluated it (e.g. sqrt(x) at x = 0, or a division by zero); write it in a form "
            "defined everywhere (a squared distance instead of its root)")


def _unexplained(controller: Controller) -> str:
    """The waypoint stop's reason when no constraint is infeasible on its own: several nodes
    left conflict between them; one left holds on its own only without what the solver adds
    (the agents' reach and bodies, the path from where they are)."""
    remaining = sorted(controller.remaining)
    if len(remaining) == 1:
        return (f"the constraints of {remaining[0]}, the only node left, hold on their own "
                "from the current scene, yet the waypoint solver found no point meeting them "
                "from where the agents are (a local infeasibility: see where it stopped)")
    return ("each remaining node's constraints hold on their own from the current scene, so "
            "they conflict between nodes (remaining: " + ", ".join(remaining) + ")")


def _bodies_reason(controller: Controller, obs: Observation) -> str:
    """What to add to "they conflict between nodes" when the arms' bodies are the conflict:
    the waypoints exist once the body cuts between meeting arms are left out."""
    meetings = controller.body_conflict(obs)
    if not meetings:
        return ""
    return (": without the cuts that keep the arms' bodies apart the waypoints exist, so the "
            "arms cannot both be where " + ", ".join(meetings) + " put them (one arm's wrist "
            "or forearm would be where the other's is; e.g. a hand-over's taker coming down "
            "over the giver's wrist: swap which keypoints they hold, or the arms' roles)")


def _time_limit_reason(controller: Controller, goc: Goc, obs: Observation,
                       events: list[Event]) -> str:
    """Why a run used up its time: the unmet constraints of the nodes it was working towards
    and, when agents kept giving way to each other, who to whom at which node how often
    (a livelock: two arms that cannot be at their nodes at once), and the nodes re-opened
    again and again (a grasp that keeps losing its object)."""
    yields: dict[tuple[str, str, str], int] = {}
    for e in events:
        if e.kind == EventKind.YIELD:
            key = (e.agent or "?", e.detail.removeprefix("gives way to "), e.node or "?")
            yields[key] = yields.get(key, 0) + 1
    lines = [f"{a} gave way to {b} {n} times at {node}"
             for (a, b, node), n in sorted(yields.items(), key=lambda kv: -kv[1]) if n >= 2]
    reopened: dict[str, list[Event]] = {}
    for e in events:
        if e.kind == EventKind.REOPEN and e.node:
            reopened.setdefault(e.node, []).append(e)
    lines += [f"{node} re-opened {len(es)} times (the last: {es[-1].detail})"
              for node, es in sorted(reopened.items(), key=lambda kv: -len(kv[1]))
              if len(es) >= 3]
    lines += _unmet_frontier(controller, goc, obs)
    return "time limit reached" + (":\n" + "\n".join(lines) if lines else "")


def _unmet_frontier(controller: Controller, goc: Goc, obs: Observation) -> list[str]:
    """The unmet completion checks (strict) of the remaining nodes without a remaining
    predecessor, one located line each."""
    remaining = controller.remaining
    lines = []
    for n in goc.nodes:
        if n not in remaining or any(u in remaining for u in goc.graph.predecessors(n)):
            continue
        # what completion checks (strict): the waypoint relations and the paths out of it
        out = [("path", c) for q in goc.graph.successors(n) for c in goc.edge(n, q).path]
        for kind, c in [("waypoint", c) for c in goc.node(n).waypoint] + out:
            if c.residual is None:
                continue
            v = controller.checkable_violation(c, obs, strict=True)
            if v is not None and v > 0.0:
                where = c.span.location() if c.span is not None else "<spec>"
                lines.append(f"{where}: error: {n} ({kind}): `{c.label}` not reached "
                             f"(beyond its tolerance by {v:.3g} now)")
    return lines


class _Stop(Exception):
    """Internal: the run ends before its first cycle."""


def _judge(controller: Controller, goc: Goc, backend, obs: Observation,
           collisions: CollisionSummary | None = None
           ) -> tuple[bool, str, tuple[FailedRelation, ...]]:
    """Success and its reason once the graph is done.

    A :class:`~gocmpc.mpc.interface.SimulatedBackend` (PyBullet) first lets physics run on
    (``settle``) and is judged on its ground truth, and must be ``at_rest``: a tower must
    still stand, not only have stood while the controller looked; its ``physical_failure``
    also judges what keypoints cannot show (where poured liquid went): the reason the run
    failed, or None. In a world whose contact report measures the real bodies
    (``contacts_are_physical``: PyBullet), a run whose deepest unplanned contact went beyond
    ``settings.run.max_penetration`` fails, whatever else it achieved (on a real cell that contact
    was a protective stop or a broken gripper), and that is its reason; the kinematic world's
    capsules are conservative by up to ~2 cm, so its figures are reported only. Every check
    runs, so what they record (the pour count) is there either way.
    """
    ok, reason, failed = _judge_task(controller, goc, backend, obs)
    if ok and controller.path_violations:
        ok = False
        reason = ("path relations broken beyond their tolerance for longer than "
                  f"{goc.settings.path_grace:g} s:\n"
                  + "\n".join(v.message() for v in controller.path_violations))
    limit = goc.settings.run.max_penetration
    physical = getattr(backend, "contacts_are_physical", False)
    if physical and collisions is not None and collisions.max_penetration > limit:
        return False, (f"unplanned contact {collisions.max_penetration * 1e3:.1f} mm deep "
                       f"({collisions.deepest}; the limit is {limit * 1e3:.1f} mm)"), failed
    return ok, reason, failed


def _judge_task(controller: Controller, goc: Goc, backend, obs: Observation
                ) -> tuple[bool, str, tuple[FailedRelation, ...]]:
    """Whether the task itself succeeded (settled, at rest, physically), and why not."""
    simulated = isinstance(backend, SimulatedBackend)
    if simulated:
        obs = backend.settle()
        # something still rocking (a marker just stood upright) is given a little longer,
        # and judged where it comes to rest
        run = goc.settings.run
        waited = 0.0
        while not backend.at_rest() and waited < run.settle_more - 1e-9:
            obs = backend.settle(run.settle_step)
            waited += run.settle_step
        controller.keypoints.update(obs.keypoints)
    failed = failed_relations(controller, goc.success, obs)
    # judged whatever else failed: the pour count it records is reported either way
    failure = backend.physical_failure() if simulated else None
    if failed:
        return False, ("graph done but the success test fails:\n"
                       + "\n".join(f.message() for f in failed)), failed
    if simulated and not backend.at_rest():
        return False, "objects still moving after the run settled", ()
    if failure is not None:
        return False, failure, ()
    return True, "success", ()


def failed_relations(controller: Controller, constraints, obs: Observation
                     ) -> tuple[FailedRelation, ...]:
    """Each of ``constraints`` that does not hold on ``obs``, with its residual and limit,
    in the order the spec lists them."""
    out = []
    for c in constraints:
        excess = controller.violation(c, obs)
        if excess <= 0.0:
            continue
        limit = controller.tolerance(c)
        out.append(FailedRelation(c.label, c.span.location() if c.span is not None else None,
                                  float(excess + limit), float(limit)))
    return tuple(out)


def _fire(backend, pending: list[Disturbance], now: float,
          fired: list[tuple[float, str, str]], events: list[Event]) -> list[Disturbance]:
    """Apply the disturbances that are due; return those still pending. Each one applied
    is recorded in ``events`` (the runner logs them with the next cycle)."""
    left = []
    for d in pending:
        due = d.at is not None and now >= d.at
        if d.on is not None:
            kind, name = d.on
            hits = [t for t, k, n in fired if k == kind and (n == name or (
                step_of(n) if k == EventKind.COMPLETE else object_of(n)) == name)]
            due = bool(hits) and now >= hits[0] + d.delay
        if due:
            log.info("disturbance %s %s at %.2f s", d.kind, d.target, now)
            backend.disturb(DisturbanceAction(
                d.kind, d.target, np.array(d.delta) if d.delta else None,
                np.array(d.to) if d.to else None))
            # a knock's delta is a velocity (PyBullet's throw), a push's a displacement
            amount = ((f" at {list(d.delta)} m/s" if d.kind == "knock" else
                       f" by {list(d.delta)} m") if d.delta else "") + (
                f" to {list(d.to)} m" if d.to else "")
            events.append(Event(now, EventKind.DISTURBANCE,
                                detail=f"{d.kind} {d.target}{amount}"))
        else:
            left.append(d)
    return left
