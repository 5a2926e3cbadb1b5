"""The waypoint problem: one configuration per remaining node, for a fixed assignment.

Decision variables: for every remaining node v and every agent j that visits it, the
configuration ``q[v, j] = [x, y, z, angles...]`` (position in m, then the angles the agent's
``dof`` controls, rad). Parameters (new every cycle): the observed configuration of every
agent ``Q0`` (M, 6) = [x, y, z, roll, pitch, yaw] and every keypoint ``P0`` (K, 3).

Cost (the paper's surrogate path length): for every agent, the length of the polyline from its
current position through its waypoints in order, plus ``ANGLE_WEIGHT`` m/rad of rotation.

Constraints: waypoint constraints at v; path constraints of edge (a, v) at both W(a) and W(v);
reach of each arm. The transition model (paper: h-bar) is built into the expressions: a
keypoint is where it is observed unless the graph says an agent carries it, in which case it
is rigidly attached to that agent's configuration from the grasp node on, and a released
keypoint stays where its release node put it.

A problem is built once per (remaining nodes, assignment) and solved many times with new
parameters and a warm start (:class:`gocmpc.solvers.waypoints.WaypointSolver`).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from gocmpc.errors import SolverError
from gocmpc.ir.expr import AgentAngle, AgentPos, Constraint, Expr, KeypointPos, evaluate
from gocmpc.ir.goc import Goc
from gocmpc.ir.scene import DOF_ANGLES
from gocmpc.problem.paths import agent_sequences, node_agents, remaining_order
from gocmpc.problem.symbolic import CASADI, rotation, smooth_norm

ANGLE_WEIGHT = 0.1  # m of path per rad of rotation in the surrogate cost
AXES = ("roll", "pitch", "yaw")


@dataclass
class WaypointProblem:
    """A built NLP with its variable layout. ``solver`` is a CasADi ``nlpsol`` (IPOPT)."""

    remaining: frozenset[str]
    assignment: tuple[tuple[str, str], ...]
    slots: dict[tuple[str, str], slice]  # (node, agent) -> slice of x
    dims: dict[str, int]  # agent -> configuration size
    n_x: int
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    solver: ca.Function
    sequences: dict[str, list[str]]
    agent_index: dict[str, int]
    keypoint_index: dict[str, int]
    build_time: float
    constraint_labels: list[str] = field(default_factory=list)
    nlp: dict | None = field(default=None, repr=False)
    cold_options: dict | None = field(default=None, repr=False)
    _cold: ca.Function | None = field(default=None, repr=False)

    def cold_solver(self) -> ca.Function:
        """IPOPT set up for a start without multipliers (default barrier, no warm init),
        built on first use: the warm-start settings make cold solves fail or crawl."""
        if self._cold is None:
            self._cold = ca.nlpsol("waypoints_cold", "ipopt", self.nlp, self.cold_options)
        return self._cold

    def parameters(self, q0: np.ndarray, p0: np.ndarray) -> np.ndarray:
        """Pack Q0 (M, 6) and P0 (K, 3) into the parameter vector.

        CasADi's ``vec`` of the (6, M) and (3, K) symbols is column-major, i.e. agent by agent
        and keypoint by keypoint, which is NumPy's row-major order of (M, 6) and (K, 3)."""
        return np.concatenate([np.asarray(q0, float).ravel(), np.asarray(p0, float).ravel()])


def build_waypoint_problem(goc: Goc, remaining: frozenset[str], assignment: Mapping[str, str],
                           ipopt_options: Mapping[str, object] | None = None) -> WaypointProblem:
    """Build the NLP for ``remaining`` nodes under ``assignment`` (subtask id -> agent)."""
    t0 = time.perf_counter()
    agents = goc.agent_names
    agent_index = {a: i for i, a in enumerate(agents)}
    keys = goc.keypoint_keys()
    keypoint_index = {k: i for i, k in enumerate(keys)}
    M, K = len(agents), len(keys)
    Q0 = ca.SX.sym("Q0", 6, M)  # columns: agents
    P0 = ca.SX.sym("P0", 3, K)
    dims = {a: 3 + len(DOF_ANGLES[goc.agent(a).dof]) for a in agents}
    order = remaining_order(goc, remaining)
    rem = set(remaining)

    xs: list[ca.SX] = []
    slots: dict[tuple[str, str], slice] = {}
    syms: dict[tuple[str, str], ca.SX] = {}
    offset = 0

    def cfg(node: str, agent: str) -> ca.SX:
        nonlocal offset
        key = (node, agent)
        if key not in slots:
            d = dims[agent]
            syms[key] = ca.SX.sym(f"q_{node}_{agent}", d)
            xs.append(syms[key])
            slots[key] = slice(offset, offset + d)
            offset += d
        return syms[key]

    def pose(node: str | None, agent: str) -> tuple[ca.SX, ca.SX]:
        """(position (3,), rpy (3,)) of agent at node; node None means now."""
        j = agent_index[agent]
        if node is None:
            return Q0[0:3, j], Q0[3:6, j]
        q = cfg(node, agent)
        controlled = DOF_ANGLES[goc.agent(agent).dof]
        rpy = [q[3 + controlled.index(ax)] if ax in controlled else Q0[3 + i, j]
               for i, ax in enumerate(AXES)]
        return q[0:3], ca.vertcat(*rpy)

    kp_memo: dict[tuple[str, str], ca.SX] = {}

    def keypoint(key: str, node: str) -> ca.SX:
        """World position of keypoint ``key`` when ``node`` is reached."""
        memo = (key, node)
        if memo in kp_memo:
            return kp_memo[memo]
        state = goc.keypoint_states.get(node, {}).get(key)
        if state is None:
            raise SolverError(f"no transition model for {key} at {node}")
        if state.kind == "initial":
            out = P0[:, keypoint_index[key]]
        elif state.kind == "placed":
            m = goc.manipulation(state.manipulation)
            out = keypoint(key, m.release) if m.release in rem else P0[:, keypoint_index[key]]
        else:
            m = goc.manipulation(state.manipulation)
            holder = m.agent.resolve(assignment)
            if m.grasp in rem:
                base = keypoint(key, m.grasp)
                ee_g, rpy_g = pose(m.grasp, holder)
            else:  # already held: attached where it is now
                base = P0[:, keypoint_index[key]]
                ee_g, rpy_g = pose(None, holder)
            ee_v, rpy_v = pose(node, holder)
            rel = base - ee_g
            if DOF_ANGLES[goc.agent(holder).dof]:
                rel = rotation(rpy_v) @ (rotation(rpy_g).T @ rel)
            out = ee_v + rel
        kp_memo[memo] = out
        return out

    def lookup_at(node: str):
        def lookup(sym: Expr) -> ca.SX:
            if isinstance(sym, KeypointPos):
                return keypoint(sym.key, node)
            agent = sym.agent.resolve(assignment)
            position, rpy = pose(node, agent)
            if isinstance(sym, AgentPos):
                return position
            assert isinstance(sym, AgentAngle)
            return rpy[AXES.index(sym.axis)]
        return lookup

    g: list[ca.SX] = []
    lbg: list[float] = []
    ubg: list[float] = []
    labels: list[str] = []

    def add(c: Constraint, node: str, where: str) -> None:
        if c.residual is None:
            return  # holding/gripper: structural here, checked from observations by the MPC
        r = ca.vec(evaluate(c.residual, lookup_at(node), CASADI))
        n = r.numel()
        g.append(r)
        if c.kind == "le":
            lbg.extend([-np.inf] * n)
            ubg.extend([0.0] * n)
        else:
            lbg.extend([-c.tol] * n)
            ubg.extend([c.tol] * n)
        labels.extend([f"{where}: {c.label}"] * n)

    separation = goc.settings.min_agent_distance
    for v in order:
        together = node_agents(goc, v, assignment)
        for j in together:
            cfg(v, j)
        # agents that meet at a node must stay as far apart as the horizon QP will keep them,
        # or the waypoint is one the tracking can never reach
        for i, a in enumerate(together):
            for b in together[i + 1:]:
                g.append(separation ** 2 - ca.sumsqr(cfg(v, a)[0:3] - cfg(v, b)[0:3]))
                lbg.append(-np.inf)
                ubg.append(0.0)
                labels.append(f"{v}: separation of {a} and {b}")
        info = goc.node(v)
        for c in info.waypoint:
            add(c, v, v)
        for u in goc.graph.predecessors(v):
            path = goc.edge(u, v).path
            for c in path:
                add(c, v, f"{u}->{v}")
                if u in rem:
                    add(c, u, f"{u}->{v} (start)")

    sequences = agent_sequences(goc, remaining, assignment)
    cost = ca.SX(0)
    for a, seq in sequences.items():
        prev_p, prev_r = pose(None, a)
        controlled = DOF_ANGLES[goc.agent(a).dof]
        for v in seq:
            p, r = pose(v, a)
            cost += smooth_norm(p - prev_p)
            if controlled:
                cost += ANGLE_WEIGHT * smooth_norm(r - prev_r)
            prev_p, prev_r = p, r

    # reach of each arm, and nothing below the table
    lbx = np.full(offset, -np.inf)
    ubx = np.full(offset, np.inf)
    for (v, a), sl in slots.items():
        info = goc.agent(a)
        base = np.asarray(info.base[:3])
        lbx[sl.start:sl.start + 3] = base - info.reach
        ubx[sl.start:sl.start + 3] = base + info.reach
        lbx[sl.start + 2] = max(0.0, base[2] - info.reach)
        q = syms[v, a]
        if info.kind == "ur5e":
            g.append(ca.sumsqr(q[0:3] - ca.DM(base)) - info.reach ** 2)
            lbg.append(-np.inf)
            ubg.append(0.0)
            labels.append(f"{v}: reach of {a}")
        # Grasps happen in the neutral tool orientation (gripper down): this pins the frame in
        # which a carried object's rotation is measured, which is otherwise free (a gauge
        # freedom that stalls IPOPT and would tilt the gripper for no reason).
        grasping = any(e.agent.resolve(assignment) == a for e in goc.node(v).grasps)
        for i in range(3, sl.stop - sl.start):
            lbx[sl.start + i] = 0.0 if grasping else -np.pi
            ubx[sl.start + i] = 0.0 if grasping else np.pi

    x = ca.vertcat(*xs) if xs else ca.SX.zeros(0)
    p = ca.vertcat(ca.vec(Q0), ca.vec(P0))
    nlp = {"x": x, "p": p, "f": cost, "g": ca.vertcat(*g) if g else ca.SX.zeros(0)}
    opts = {
        "expand": True,
        "print_time": False,
        "error_on_fail": False,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "ipopt.max_iter": 150,
        "ipopt.tol": 1e-6,
        "ipopt.acceptable_tol": 1e-4,
        "ipopt.acceptable_iter": 5,
        "ipopt.warm_start_init_point": "yes",
        "ipopt.warm_start_bound_push": 1e-6,
        "ipopt.warm_start_mult_bound_push": 1e-6,
        "ipopt.mu_init": 1e-3,
    }
    opts.update(ipopt_options or {})
    cold = {k: v for k, v in opts.items() if not k.startswith("ipopt.warm_start")
            and k != "ipopt.mu_init"}
    cold["ipopt.max_iter"] = max(int(opts["ipopt.max_iter"]), 300)
    solver = ca.nlpsol("waypoints", "ipopt", nlp, opts)
    return WaypointProblem(
        remaining=frozenset(remaining), assignment=tuple(sorted(assignment.items())),
        slots=slots, dims=dims, n_x=offset, lbx=lbx, ubx=ubx, lbg=np.array(lbg),
        ubg=np.array(ubg), solver=solver, sequences=sequences, agent_index=agent_index,
        keypoint_index=keypoint_index, build_time=time.perf_counter() - t0,
        constraint_labels=labels, nlp=nlp, cold_options=cold)

