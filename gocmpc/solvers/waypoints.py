"""Solving the waypoint problem: a cache of built NLPs, warm starts, and typed results.

:class:`WaypointSolver` keeps built :class:`WaypointProblem` s per assignment - normally one,
whose agent orders are those of the whole graph, so that completing (or re-opening) nodes only
changes its parameters - and, for each, the last primal/dual solution to warm-start IPOPT
from. A problem seen for the first time is initialised from the last solution of *any*
problem for the same (node, agent) slots, else from a geometric guess (the first keypoint the
node's constraints mention, or the agent's current position); after failed solves of a
problem, the guess's angles change to the next restart angle each time.
"""

from __future__ import annotations

import logging
import time
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from gocmpc.errors import SolverError
from gocmpc.ir.goc import Goc
from gocmpc.ir.traversal import agent_sequences, node_agents
from gocmpc.problem.waypoints import Cut, WaypointProblem, build_waypoint_problem, restricts
from gocmpc.solvers.status import SolveStatus

log = logging.getLogger(__name__)

_IPOPT_STATUS = {
    "Solve_Succeeded": SolveStatus.SOLVED,
    "Solved_To_Acceptable_Level": SolveStatus.SOLVED_INACCURATE,
    "Infeasible_Problem_Detected": SolveStatus.INFEASIBLE,
    "Maximum_Iterations_Exceeded": SolveStatus.MAX_ITER,
    "Maximum_CpuTime_Exceeded": SolveStatus.MAX_ITER,
}



@dataclass(frozen=True)
class WaypointResult:
    """Waypoints for every (node, agent) slot: configuration (d,) = [x, y, z, angles...]."""

    status: SolveStatus
    cost: float
    waypoints: dict[tuple[str, str], np.ndarray]
    sequences: dict[str, list[str]]
    assignment: dict[str, str]
    violation: float
    iterations: int
    solve_time: float
    build_time: float = 0.0
    #: the row of the largest residual (``violation``) where IPOPT stopped ("" if none)
    worst: str = field(default="")
    lengths: dict[str, float] = field(default_factory=dict)  # agent -> polyline length, m
    #: where the spec wrote ``worst``'s relation (None: a row the problem adds itself)
    worst_at: str | None = None
    #: the solve met a value or derivative that is not a number (NaN; ``worst`` is its row,
    #: ``violation`` is NaN): a failure of the problem's formulation, not an infeasibility
    not_a_number: bool = False

    def score(self, makespan_weight: float) -> float:
        """Total path length plus ``makespan_weight`` times the longest agent's: comparable
        across assignments (a positive weight prefers spreading work over the agents)."""
        if not self.lengths:
            return self.cost
        return sum(self.lengths.values()) + makespan_weight * max(self.lengths.values())


class WaypointSolver:
    """Solves waypoint problems for one GoC, caching built NLPs (LRU, ``max_problems``)."""

    def __init__(self, goc: Goc, max_problems: int | None = None):
        self.goc = goc
        self.max_problems = goc.settings.waypoints.max_problems if max_problems is None \
            else max_problems
        self._problems: OrderedDict[tuple, WaypointProblem] = OrderedDict()
        self._by_assignment: dict[tuple, list[tuple]] = {}
        self._full_orders: dict[tuple, dict[str, list[str]] | None] = {}
        self._warm: dict[tuple, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._last_slot: dict[tuple[str, str], np.ndarray] = {}
        self._failures: dict[tuple, int] = {}  # failed solves in a row, per problem
        self._memo_remaining: frozenset[str] | None = None
        self._memo: dict[tuple, dict[str, list[str]] | SolverError] = {}
        self.builds = 0

    def _find(self, remaining: frozenset[str], assignment: Mapping[str, str],
              sequences: Mapping[str, list[str]]) -> tuple | None:
        for key in self._by_assignment.get(tuple(sorted(assignment.items())), ()):
            if self._problems[key].serves(remaining, sequences):
                return key
        return None

    def _sequences(self, remaining: frozenset[str], assignment: Mapping[str, str]
                   ) -> dict[str, list[str]]:
        """agent_sequences for ``remaining``, memoised while the remaining set stays the same:
        the controller asks ``has_problem`` and then ``solve`` for one challenger (2 ms each
        at 100 nodes). Raises SolverError like agent_sequences."""
        if self._memo_remaining != remaining:
            self._memo_remaining, self._memo = remaining, {}
        asg = tuple(sorted(assignment.items()))
        if asg not in self._memo:
            try:
                self._memo[asg] = agent_sequences(self.goc, remaining, assignment)
            except SolverError as e:
                self._memo[asg] = e
        out = self._memo[asg]
        if isinstance(out, SolverError):
            raise out
        return out

    def has_problem(self, remaining: frozenset[str], assignment: Mapping[str, str]) -> bool:
        """Whether the NLP for this structure is already built (a solve would be cheap)."""
        try:
            sequences = self._sequences(remaining, assignment)
        except SolverError:
            return True  # rejected without building anything
        return self._find(remaining, assignment, sequences) is not None

    def problem(self, remaining: frozenset[str], assignment: Mapping[str, str]
                ) -> tuple[tuple, WaypointProblem, dict[str, list[str]]]:
        """(cache key, problem, agent sequences over ``remaining``); raises SolverError when
        the assignment is impossible (one gripper)."""
        sequences = self._sequences(remaining, assignment)
        key = self._find(remaining, assignment, sequences)
        if key is not None:
            self._problems.move_to_end(key)
            return key, self._problems[key], sequences
        asg = tuple(sorted(assignment.items()))
        # Prefer the orders of the whole graph: that NLP serves every later remaining set.
        # They differ only when the agents took their intervals in another order (a hand-over
        # of work or a re-grasp); then the orders of this remaining set.
        if asg not in self._full_orders:
            self._full_orders[asg] = None
            if all(s.id in assignment for s in self.goc.subtasks):
                try:
                    self._full_orders[asg] = agent_sequences(self.goc, self.goc.nodes,
                                                             assignment)
                except SolverError:
                    pass  # no one-gripper order over the whole graph: this remaining set's
        full = self._full_orders[asg]
        orders = sequences
        if full is not None and restricts(full, remaining, sequences):
            orders = full
        prob = build_waypoint_problem(self.goc, assignment, orders)
        self.builds += 1
        key = (asg, tuple((a, prob.orders[a]) for a in sorted(prob.orders)))
        self._problems[key] = prob
        self._by_assignment.setdefault(asg, []).append(key)
        if len(self._problems) > self.max_problems:
            old, gone = self._problems.popitem(last=False)
            self._warm.pop(old, None)
            self._failures.pop(old, None)
            self._by_assignment[gone.assignment].remove(old)
        return key, prob, sequences

    def solve(self, remaining: frozenset[str], assignment: Mapping[str, str], q0: np.ndarray,
              p0: np.ndarray, relax_reach: bool = False,
              cuts: Mapping[tuple[str, str, str], Sequence[Cut]] | None = None,
              grasp_yaw: Mapping[str, float] | None = None) -> WaypointResult:
        """Solve for ``remaining`` under ``assignment``; q0 (M, 6) agents, p0 (K, 3) keypoints.

        ``relax_reach`` solves without the arms' reach, from a cold start and without
        touching the warm starts: the places the task asks for, to rank assignments by.
        ``cuts``: body cuts per (node, agent, agent) (see :mod:`gocmpc.problem.waypoints`);
        ``grasp_yaw``: grasp node -> yaw (rad) of a turned grasp (``WaypointProblem.bounds``)."""
        t_build = time.perf_counter()
        builds = self.builds
        try:
            key, prob, sequences = self.problem(remaining, assignment)
        except SolverError as e:  # the assignment itself is impossible (one gripper)
            log.debug("assignment %s rejected: %s", dict(assignment), e)
            return WaypointResult(SolveStatus.INFEASIBLE, float("inf"), {}, {},
                                  dict(assignment), float("inf"), 0, 0.0, 0.0, str(e))
        build_time = time.perf_counter() - t_build if self.builds > builds else 0.0
        params = prob.parameters(q0, p0, remaining, cuts)
        warm = key in self._warm and not relax_reach
        x0, lam_g, lam_x = self._initial(key if warm else None, prob, q0, p0,
                                         self._failures.get(key, 0) if not relax_reach else 0)
        lbx, ubx, lbg, ubg = prob.bounds(remaining, x0, relax_reach, cuts, grasp_yaw)
        # multipliers of rows and variables that are off now carry no information
        lam_g = np.where(np.isfinite(lbg) | np.isfinite(ubg), lam_g, 0.0)
        lam_x = np.where(lbx == ubx, 0.0, lam_x)
        solver = prob.solver if warm else prob.cold_solver()
        t0 = time.perf_counter()
        try:
            sol = solver(x0=x0, p=params, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, lam_g0=lam_g,
                         lam_x0=lam_x)
            stats = solver.stats()
        except RuntimeError as e:  # CasADi raises on evaluation errors (e.g. NaN in input)
            log.warning("waypoint solve raised: %s", e)
            return self._failed(sequences, assignment, time.perf_counter() - t0, build_time)
        elapsed = time.perf_counter() - t0
        x = np.asarray(sol["x"], float).ravel()
        gval = np.asarray(sol["g"], float).ravel()
        cost = float(sol["f"])
        if stats.get("return_status") == "Invalid_Number_Detected" or \
                not (np.all(np.isfinite(x)) and np.isfinite(cost)):
            return self._not_a_number(prob, key, x, params, sequences, assignment, elapsed,
                                      build_time, relax_reach)
        viol_lo = np.maximum(lbg - gval, 0.0) if gval.size else np.zeros(0)
        viol_hi = np.maximum(gval - ubg, 0.0) if gval.size else np.zeros(0)
        viol = np.maximum(viol_lo, viol_hi)
        violation = float(viol.max()) if viol.size else 0.0
        at = int(np.argmax(viol)) if viol.size and violation > 0 else None
        worst = prob.constraint_labels[at] if at is not None else ""
        worst_at = prob.constraint_locations[at] if at is not None and \
            at < len(prob.constraint_locations) else None
        status = _IPOPT_STATUS.get(stats.get("return_status", ""), SolveStatus.FAILED)
        tol = self.goc.settings.waypoints.feasibility_tol
        if violation <= tol and status in (SolveStatus.MAX_ITER, SolveStatus.FAILED):
            status = SolveStatus.SOLVED_INACCURATE
        if violation > tol and status.usable:
            status = SolveStatus.INFEASIBLE
        live = prob.remaining_slots(remaining)
        if status.usable and not relax_reach:
            self._warm[key] = (x, np.asarray(sol["lam_g"], float).ravel(),
                               np.asarray(sol["lam_x"], float).ravel())
            for slot in live:
                self._last_slot[slot] = x[prob.slots[slot]]
            self._failures.pop(key, None)
        elif not relax_reach:
            # The next solve is a cold one from another start: retrying the same start fails
            # the same way every cycle (a warm start with stale multipliers that ran out of
            # iterations did so for 100 s; a cold one from the guess stopped at the same
            # local infeasibility for 20 cycles, a pour tipped the mirror way), and the cold
            # settings are the robust ones. (Restarting from where the failed solve stopped,
            # as this once meant to, stops there again.)
            self._warm.pop(key, None)
            self._failures[key] = self._failures.get(key, 0) + 1
        waypoints = {slot: x[prob.slots[slot]].copy() for slot in live}
        lengths = {}
        for a, seq in sequences.items():
            pts = [q0[prob.agent_index[a], :3]] + [waypoints[(v, a)][:3] for v in seq]
            lengths[a] = float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1))) \
                if len(pts) > 1 else 0.0
        return WaypointResult(status, cost, waypoints, sequences, dict(assignment),
                              violation, int(stats.get("iter_count", 0)), elapsed, build_time,
                              worst, lengths, worst_at)

    def _not_a_number(self, prob: WaypointProblem, key: tuple, x: np.ndarray,
                      params: np.ndarray, sequences: dict[str, list[str]],
                      assignment: Mapping[str, str], elapsed: float, build_time: float,
                      relax_reach: bool) -> WaypointResult:
        """A failed solve that met a NaN, with the row it met it at: the next one starts
        cold from another guess, like any failure."""
        row = prob.not_a_number(x, params)
        if row is None or row < 0:
            worst, at = "the path-length cost", None
        else:
            worst, at = prob.constraint_labels[row], prob.constraint_locations[row]
        log.debug("waypoint solve: not a number at %s (%s)", worst, at)
        if not relax_reach:
            self._warm.pop(key, None)
            self._failures[key] = self._failures.get(key, 0) + 1
        return WaypointResult(SolveStatus.FAILED, float("inf"), {}, sequences,
                              dict(assignment), float("nan"), 0, elapsed, build_time, worst,
                              {}, at, not_a_number=True)

    def _failed(self, sequences: dict[str, list[str]], assignment: Mapping[str, str],
                elapsed: float, build_time: float) -> WaypointResult:
        return WaypointResult(SolveStatus.FAILED, float("inf"), {}, sequences,
                              dict(assignment), float("inf"), 0, elapsed, build_time)

    def _initial(self, key: tuple | None, prob: WaypointProblem, q0: np.ndarray,
                 p0: np.ndarray, failures: int = 0):
        warm = self._warm.get(key)
        if warm is not None:
            return warm
        settings = self.goc.settings.waypoints
        # after n failed solves in a row, the angles of the geometric guess are the n-th of
        # the restart angles, in turn
        restarts = settings.restart_angle_guesses
        angle = restarts[(failures - 1) % len(restarts)] if failures and restarts \
            else settings.angle_guess
        x0 = np.zeros(prob.n_x)
        for (v, a), sl in prob.slots.items():
            last = self._last_slot.get((v, a))
            if last is not None and last.size == sl.stop - sl.start:
                x0[sl] = last
                continue
            guess = self._guess(v, a, q0, p0, prob, angle)
            x0[sl] = guess[: sl.stop - sl.start]
        # fresh multipliers: zero is IPOPT's own default
        return x0, np.zeros(prob.lbg.size), np.zeros(prob.n_x)

    def _guess(self, node: str, agent: str, q0: np.ndarray, p0: np.ndarray,
               prob: WaypointProblem, angle: float) -> np.ndarray:
        j = prob.agent_index[agent]
        out = np.zeros(prob.dims[agent])
        out[:3] = q0[j, :3]
        # angles start slightly off zero: tilt constraints have zero slope at exactly upright
        out[3:] = angle
        info = self.goc.node(node)
        asg = dict(prob.assignment)
        # a constraint on this agent's own position, or on what it carries, first: two
        # agents that meet at a node would otherwise both start at its first keypoint, where
        # their separation row has no gradient (two arms carrying a mat by its ends both
        # started over its left end)
        held = {k for k, st in self.goc.keypoint_states.get(node, {}).items()
                if st.kind == "held" and
                self.goc.manipulation(st.manipulation).agent.resolve(asg) == agent} \
            if len(node_agents(self.goc, node, asg)) > 1 else set()
        mine = [c for c in info.waypoint if c.keypoint_keys() and (any(
            ref.resolved(asg) == agent for ref in c.agents()) or c.keypoint_keys() & held)]
        for c in mine + [c for c in info.waypoint if c not in mine]:
            keys = sorted(c.keypoint_keys() & held) or sorted(c.keypoint_keys())
            if keys:
                out[:3] = p0[prob.keypoint_index[keys[0]]] + np.array([0.0, 0.0, 0.05])
                break
        return out


