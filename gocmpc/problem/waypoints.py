"""The waypoint problem: one configuration per node, for a fixed assignment.

Decision variables: for every node v in the problem's scope and every agent j that visits
it, the configuration ``q[v, j] = [x, y, z, angles...]`` (position in m, then the angles the
agent's ``dof`` controls, rad). Parameters (new every cycle): the observed configuration of
every agent ``Q0`` (M, 6) = [x, y, z, roll, pitch, yaw], every keypoint ``P0`` (K, 3), and
which nodes remain ``R`` (N,) in {0, 1} (N = all nodes of the graph, in ``Goc.nodes`` order).

Cost (the paper's surrogate path length): for every agent, the length of the polyline from its
current position through its *remaining* waypoints in order, plus
``settings.waypoints.angle_weight`` m/rad of rotation, plus, for every remaining waypoint
relation with a tolerance band (and every such path relation, at both ends of its edge), a
pull towards the band's middle (``settings.waypoints.centre``,
the spec's ``weights.centre``: ``centre |aim|^2 / band``, m of path, with
``Constraint.aim`` and ``band``). Its slope, ``2 centre |aim| / band``, meets the path
length's (at most 2: in to the waypoint and out again) a quarter of the band from the middle
at the default 4. Without it a waypoint sat on the band's edge nearest the agent
(pick_and_pour's tip at the corner of its spout box and at 1.75 of 1.85 +- 0.1 rad), where
tracking error and tracker noise put the real pose outside the band. A finished node drops out of the polyline through ``R``
(a running "last visited point" that a finished node leaves unchanged), so one NLP serves
every remaining set that keeps the agents' order.

Constraints: waypoint constraints at v; path constraints of edge (a, v) at both W(a) and W(v);
reach of each arm; and, for every pair of agents that meet at a node,
``settings.waypoints.cuts`` linear *body cuts* ``g_a . x_a + g_b . x_b >= c`` whose
coefficients are parameters ``C`` and whose bound the caller sets each solve (off: -inf). The controller fills them from the agents' capsule
models at the last solution (:mod:`gocmpc.problem.collision`): a linearised signed distance
between the arms' links and what they hold, so that agents meeting at a node do not meet
inside each other; re-linearised every cycle, like the horizon's rows. A constraint row is active while its nodes remain; the others get infinite
bounds, and a finished node's variables are fixed (IPOPT then drops them). The transition model
(paper: h-bar) is built into the expressions: a keypoint is where it is observed unless the
graph says an agent carries it, in which case it is rigidly attached to that agent's
configuration from the grasp node on (from its current pose once the grasp is done), and a
released keypoint stays where its release node put it. Whether the grasp/release is done is
again read from ``R``.

A problem is built once per (assignment, agent orders) and solved many times with new
parameters and a warm start (:class:`gocmpc.solvers.waypoints.WaypointSolver`): completing a
node changes parameters and bounds, never the NLP.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from gocmpc.errors import SolverError
from gocmpc.ir.expr import AgentAngle, AgentPos, Constraint, Expr, KeypointPos, evaluate
from gocmpc.ir.goc import Goc
from gocmpc.ir.scene import DOF_ANGLES
from gocmpc.ir.traversal import node_agents
from gocmpc.problem.symbolic import CASADI, smooth_norm
from gocmpc.rotation import AXES, rotation_symbolic

NO_NODE = -1


@dataclass(frozen=True)
class Cut:
    """A body cut ``coef_a . x_a + coef_b . x_b >= lower`` on two agents' positions at one
    node: coef_a, coef_b (3,), lower in m."""

    coef_a: np.ndarray
    coef_b: np.ndarray
    lower: float


@dataclass
class WaypointProblem:
    """A built NLP with its variable layout. ``solver`` is a CasADi ``nlpsol`` (IPOPT).

    ``orders`` is, per agent, the node sequence the cost's polylines follow; the problem serves
    any remaining set whose agent sequences are these orders restricted to it (``serves``)."""

    assignment: tuple[tuple[str, str], ...]
    orders: dict[str, tuple[str, ...]]
    scope: frozenset[str]
    slots: dict[tuple[str, str], slice]  # (node, agent) -> slice of x
    dims: dict[str, int]  # agent -> configuration size
    n_x: int
    lbx: np.ndarray  # (n_x,) bounds while the slot's node remains
    ubx: np.ndarray
    lbg: np.ndarray  # (n_g,) bounds while the row's nodes remain
    ubg: np.ndarray
    row_nodes: np.ndarray  # (n_g, 2) node indices a row needs remaining (NO_NODE: none)
    slot_nodes: np.ndarray  # (n_x,) node index of each variable
    reach_rows: np.ndarray  # (n_g,) bool: the row is an arm's reach
    position_vars: np.ndarray  # (n_x,) 0, 1, 2 for x, y, z of a configuration, else -1
    node_index: dict[str, int]
    solver: ca.Function
    agent_index: dict[str, int]
    keypoint_index: dict[str, int]
    build_time: float
    constraint_labels: list[str] = field(default_factory=list)
    #: (n_g,) where the spec wrote each row's relation (``file:line:col``; None for the rows
    #: the problem adds itself: reach, separation, body cuts)
    constraint_locations: list[str | None] = field(default_factory=list)
    #: (node, agent a, agent b) -> the indices of its cut rows in g and of their 6 per cut
    #: coefficients (g_a, g_b per cut) in C
    cut_rows: dict[tuple[str, str, str], tuple[np.ndarray, np.ndarray]] = \
        field(default_factory=dict)
    n_cut_params: int = 0
    #: (grasp node, agent) -> index in x of the yaw of an agent that controls its yaw and
    #: grasps there (pinned at 0 unless :meth:`bounds` is given a grasp yaw for the node)
    grasp_yaw_vars: dict[tuple[str, str], int] = field(default_factory=dict)
    nlp: dict | None = field(default=None, repr=False)
    cold_options: dict | None = field(default=None, repr=False)
    _cold: ca.Function | None = field(default=None, repr=False)
    _nan_check: ca.Function | None = field(default=None, repr=False)

    def not_a_number(self, x: np.ndarray, params: np.ndarray) -> int | None:
        """The first row of g whose value or derivative is not a number at ``x`` (-1: the
        cost's), None if every one is finite: where a solve that IPOPT ended with
        ``Invalid_Number_Detected`` met it (built on first use)."""
        if self._nan_check is None:
            assert self.nlp is not None
            nlp = self.nlp
            self._nan_check = ca.Function("waypoints_nan", [nlp["x"], nlp["p"]], [
                nlp["g"], ca.jacobian(nlp["g"], nlp["x"]), ca.gradient(nlp["f"], nlp["x"])])
        g, jac, grad = (ca.DM(v).full() for v in self._nan_check(np.nan_to_num(x), params))
        bad = ~np.isfinite(g.ravel()) | ~np.all(np.isfinite(jac), axis=1) if g.size \
            else np.zeros(0, bool)
        if bad.any():
            return int(np.argmax(bad))
        return None if np.all(np.isfinite(grad)) else -1

    def cold_solver(self) -> ca.Function:
        """IPOPT set up for a start without multipliers (default barrier, no warm init),
        built on first use: the warm-start settings make cold solves fail or crawl."""
        if self._cold is None:
            self._cold = ca.nlpsol("waypoints_cold", "ipopt", self.nlp, self.cold_options)
        return self._cold

    def serves(self, remaining: frozenset[str], sequences: Mapping[str, list[str]]) -> bool:
        """Whether this NLP is the problem for ``remaining`` with these agent sequences."""
        return remaining <= self.scope and restricts(self.orders, remaining, sequences)

    def active(self, remaining: frozenset[str]) -> np.ndarray:
        """(N,) 1.0 for the remaining nodes of the graph, else 0.0."""
        r = np.zeros(len(self.node_index))
        for n in remaining:
            r[self.node_index[n]] = 1.0
        return r

    def parameters(self, q0: np.ndarray, p0: np.ndarray, remaining: frozenset[str],
                   cuts: Mapping[tuple[str, str, str], Sequence[Cut]] | None = None
                   ) -> np.ndarray:
        """Pack Q0 (M, 6), P0 (K, 3), R (N,) and the cut coefficients C into the parameter
        vector.

        CasADi's ``vec`` of the (6, M) and (3, K) symbols is column-major, i.e. agent by agent
        and keypoint by keypoint, which is NumPy's row-major order of (M, 6) and (K, 3)."""
        c = np.zeros(self.n_cut_params)
        for key, given in (cuts or {}).items():
            if key in self.cut_rows:
                _, params = self.cut_rows[key]
                for k, cut in enumerate(given[:params.size // 6]):
                    c[params[6 * k:6 * k + 6]] = np.concatenate([cut.coef_a, cut.coef_b])
        return np.concatenate([np.asarray(q0, float).ravel(), np.asarray(p0, float).ravel(),
                               self.active(remaining), c])

    def bounds(self, remaining: frozenset[str], x_fixed: np.ndarray, relax_reach: bool = False,
               cuts: Mapping[tuple[str, str, str], Sequence[Cut]] | None = None,
               grasp_yaw: Mapping[str, float] | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(lbx, ubx, lbg, ubg) for ``remaining``: a finished node's variables are fixed at
        ``x_fixed`` (n_x,) and its rows are unbounded. ``relax_reach`` drops the arms' reach
        (only the table stays): where the task wants things, whoever does it. ``cuts`` bound
        the body cuts of nodes still open (the others stay off). ``grasp_yaw`` (grasp node ->
        rad) pins the yaw of an agent that controls it at that grasp to the given angle
        instead of 0 (a grasp turned so that the fingers clear a neighbouring object)."""
        base_lo, base_hi = self.lbx, self.ubx
        if grasp_yaw:
            base_lo, base_hi = base_lo.copy(), base_hi.copy()
            for (node, _), k in self.grasp_yaw_vars.items():
                if node in grasp_yaw:
                    base_lo[k] = base_hi[k] = float(grasp_yaw[node])
        if relax_reach:
            pos = self.position_vars >= 0
            base_lo = np.where(pos, -np.inf, base_lo)
            base_lo = np.where(self.position_vars == 2, 0.0, base_lo)
            base_hi = np.where(pos, np.inf, base_hi)
        r = np.append(self.active(remaining), 1.0)  # index NO_NODE (-1) reads the 1.0
        live_x = r[self.slot_nodes] > 0.5
        fixed = np.clip(x_fixed, base_lo, base_hi)
        lbx = np.where(live_x, base_lo, fixed)
        ubx = np.where(live_x, base_hi, fixed)
        live_g = (r[self.row_nodes[:, 0]] > 0.5) & (r[self.row_nodes[:, 1]] > 0.5) \
            if self.row_nodes.size else np.zeros(0, bool)
        if relax_reach:
            live_g &= ~self.reach_rows
        lbg = np.where(live_g, self.lbg, -np.inf)
        ubg = np.where(live_g, self.ubg, np.inf)
        for key, given in (cuts or {}).items():
            if key in self.cut_rows and not relax_reach:
                rows, _ = self.cut_rows[key]
                for k, cut in enumerate(given[:rows.size]):
                    if live_g[rows[k]]:
                        lbg[rows[k]] = cut.lower
        return lbx, ubx, lbg, ubg

    def remaining_slots(self, remaining: frozenset[str]) -> list[tuple[str, str]]:
        return [slot for slot in self.slots if slot[0] in remaining]


def restricts(orders: Mapping[str, Sequence[str]], remaining: frozenset[str],
              sequences: Mapping[str, Sequence[str]]) -> bool:
    """Whether every agent's ``sequences`` entry is its ``orders`` entry restricted to
    ``remaining`` (agent -> node sequences, as :func:`gocmpc.ir.traversal.agent_sequences`)."""
    return all([n for n in orders.get(a, ()) if n in remaining] == list(seq)
               for a, seq in sequences.items())


def build_waypoint_problem(goc: Goc, assignment: Mapping[str, str],
                           orders: Mapping[str, list[str] | tuple[str, ...]],
                           ipopt_options: Mapping[str, object] | None = None) -> WaypointProblem:
    """Build the NLP under ``assignment`` (subtask id -> agent) whose scope is the nodes of
    ``orders`` (agent -> node sequence, as :func:`gocmpc.ir.traversal.agent_sequences`)."""
    t0 = time.perf_counter()
    agents = goc.agent_names
    angle_weight = goc.settings.waypoints.angle_weight
    agent_index = {a: i for i, a in enumerate(agents)}
    keys = goc.keypoint_keys()
    keypoint_index = {k: i for i, k in enumerate(keys)}
    node_index = goc.node_index
    M, K, N = len(agents), len(keys), len(node_index)
    Q0 = ca.SX.sym("Q0", 6, M)  # columns: agents
    P0 = ca.SX.sym("P0", 3, K)
    R = ca.SX.sym("R", N)
    cut_syms: list[ca.SX] = []
    cut_rows: dict[tuple[str, str, str], tuple[np.ndarray, np.ndarray]] = {}
    dims = {a: 3 + len(DOF_ANGLES[goc.agent(a).dof]) for a in agents}
    scope = {n for seq in orders.values() for n in seq}
    order = [n for n in goc.nodes if n in scope]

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

    def pending(node: str | None) -> ca.SX | None:
        """1 while ``node`` remains, 0 once done; None: outside the scope (done for good)."""
        return R[node_index[node]] if node is not None and node in scope else None

    def blend(flag: ca.SX | None, if_pending, if_done):
        # flag is exactly 0 or 1, so the blend is exact
        if flag is None:
            return if_done()
        return flag * if_pending() + (1 - flag) * if_done()

    kp_memo: dict[tuple[str, str], ca.SX] = {}

    def keypoint(key: str, node: str) -> ca.SX:
        """World position of keypoint ``key`` when ``node`` is reached."""
        memo = (key, node)
        if memo in kp_memo:
            return kp_memo[memo]
        state = goc.keypoint_states.get(node, {}).get(key)
        if state is None:
            raise SolverError(f"no transition model for {key} at {node}")
        observed = P0[:, keypoint_index[key]]
        if state.kind == "initial":
            out = observed
        elif state.kind == "placed":
            m = goc.manipulation(state.manipulation)
            out = blend(pending(m.release), lambda: keypoint(key, m.release), lambda: observed)
        else:
            m = goc.manipulation(state.manipulation)
            holder = m.agent.resolve(assignment)
            ee_v, rpy_v = pose(node, holder)
            now_p, now_r = pose(None, holder)
            flag = pending(m.grasp)
            # before the grasp: carried from where the grasp node finds it; after: from now
            base = blend(flag, lambda: keypoint(key, m.grasp), lambda: observed)
            ee_g = blend(flag, lambda: pose(m.grasp, holder)[0], lambda: now_p)
            rel = base - ee_g
            if DOF_ANGLES[goc.agent(holder).dof]:
                rpy_g = blend(flag, lambda: pose(m.grasp, holder)[1], lambda: now_r)
                rel = rotation_symbolic(rpy_v) @ (rotation_symbolic(rpy_g).T @ rel)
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
    locations: list[str | None] = []
    rows: list[tuple[int, int]] = []
    is_reach: list[bool] = []

    def row(expr: ca.SX, lo: float, hi: float, label: str, nodes: tuple[str, ...],
            reach: bool = False, location: str | None = None) -> None:
        n = expr.numel()
        is_reach.extend([reach] * n)
        g.append(expr)
        lbg.extend([lo] * n)
        ubg.extend([hi] * n)
        labels.extend([label] * n)
        locations.extend([location] * n)
        ids = [node_index[v] for v in nodes] + [NO_NODE] * (2 - len(nodes))
        rows.extend([tuple(ids)] * n)

    def add(c: Constraint, node: str, where: str, nodes: tuple[str, ...]) -> None:
        if c.residual is None:
            return  # holding/gripper: structural here, checked from observations by the MPC
        r = ca.vec(evaluate(c.residual, lookup_at(node), CASADI))
        at = c.span.location() if c.span is not None else None
        if c.kind == "le":
            row(r, -np.inf, 0.0, f"{where}: {c.label}", nodes, location=at)
        else:
            row(r, -c.tol, c.tol, f"{where}: {c.label}", nodes, location=at)

    separation = goc.settings.collision.min_agent_distance
    n_cuts = goc.settings.waypoints.cuts
    pulls: list[tuple[str, ca.SX]] = []  # (node, |aim|^2 / band) of toleranced relations

    def pull(c: Constraint, node: str) -> None:
        if c.aim is not None and c.band > 0:
            aim = ca.vec(evaluate(c.aim, lookup_at(node), CASADI))
            pulls.append((node, ca.sumsqr(aim) / c.band))
    for v in order:
        together = node_agents(goc, v, assignment)
        for j in together:
            cfg(v, j)
        # agents that meet at a node must stay as far apart as the horizon QP will keep them,
        # or the waypoint is one the tracking can never reach
        for i, a in enumerate(together):
            for b in together[i + 1:]:
                row(separation ** 2 - ca.sumsqr(cfg(v, a)[0:3] - cfg(v, b)[0:3]), -np.inf, 0.0,
                    f"{v}: separation of {a} and {b}", (v,))
                first_row, first_param = len(lbg), 6 * len(cut_syms)
                for k in range(n_cuts):
                    c = ca.SX.sym(f"C_{v}_{a}_{b}_{k}", 6)
                    cut_syms.append(c)
                    row(ca.dot(c[0:3], cfg(v, a)[0:3]) + ca.dot(c[3:6], cfg(v, b)[0:3]),
                        -np.inf, np.inf, f"{v}: bodies of {a} and {b} apart", (v,))
                cut_rows[(v, a, b)] = (np.arange(first_row, first_row + n_cuts),
                                       np.arange(first_param, first_param + 6 * n_cuts))
        # stages reached together (`order: a = b`): their agents are there at one time too
        for w in goc.sync_group(v):
            if w == v or w not in scope or order.index(w) < order.index(v):
                continue
            for a in together:
                for b in node_agents(goc, w, assignment):
                    if a != b:
                        row(separation ** 2 - ca.sumsqr(cfg(v, a)[0:3] - cfg(w, b)[0:3]),
                            -np.inf, 0.0, f"{v} = {w}: separation of {a} and {b}", (v, w))
        info = goc.node(v)
        for c in info.waypoint:
            add(c, v, v, (v,))
            pull(c, v)
        for u in goc.graph.predecessors(v):
            path = goc.edge(u, v).path
            for c in path:
                # A path band is pulled to its middle at both ends of the edge, like a
                # waypoint's: left on the edge nearest the agent (a carried cup tilted to the
                # edge of `path tilt(..., 0, 0.2)` to shorten the tool's path by 1 cm), the
                # motion between the two ends swings past it and breaks the path relation.
                add(c, v, f"{u}->{v}", (v,))
                pull(c, v)
                if u in scope:
                    add(c, u, f"{u}->{v} (start)", (u, v))
                    pull(c, u)

    cost = ca.SX(0)
    for a, seq in orders.items():
        # the last point the agent visits before the next node: its current pose, then each
        # remaining node in turn (a finished node leaves it unchanged)
        prev_p, prev_r = pose(None, a)
        controlled = DOF_ANGLES[goc.agent(a).dof]
        for v in seq:
            w = R[node_index[v]]
            p, r = pose(v, a)
            cost += w * smooth_norm(p - prev_p)
            if controlled:
                cost += w * angle_weight * smooth_norm(r - prev_r)
            prev_p = w * p + (1 - w) * prev_p
            prev_r = w * r + (1 - w) * prev_r
    centre = goc.settings.waypoints.centre
    for v, pull in pulls if centre > 0 else ():
        cost += R[node_index[v]] * centre * pull

    # reach of each arm, and nothing below the table
    lbx = np.full(offset, -np.inf)
    ubx = np.full(offset, np.inf)
    slot_nodes = np.zeros(offset, dtype=int)
    position_vars = np.full(offset, -1, dtype=int)
    grasp_yaw_vars: dict[tuple[str, str], int] = {}
    for (v, a), sl in slots.items():
        slot_nodes[sl] = node_index[v]
        position_vars[sl.start:sl.start + 3] = (0, 1, 2)
        info = goc.agent(a)
        base = np.asarray(info.base[:3])
        lbx[sl.start:sl.start + 3] = base - info.reach
        ubx[sl.start:sl.start + 3] = base + info.reach
        lbx[sl.start + 2] = max(0.0, base[2] - info.reach)
        q = syms[v, a]
        if info.kind == "ur5e":
            row(ca.sumsqr(q[0:3] - ca.DM(base)) - info.reach ** 2, -np.inf, 0.0,
                f"{v}: reach of {a}", (v,), reach=True)
        # Grasps happen in the neutral tool orientation (gripper down): this pins the frame in
        # which a carried object's rotation is measured, which is otherwise free (a gauge
        # freedom that stalls IPOPT and would tilt the gripper for no reason).
        grasping = any(e.agent.resolve(assignment) == a for e in goc.node(v).grasps)
        for i in range(3, sl.stop - sl.start):
            lbx[sl.start + i] = 0.0 if grasping else -np.pi
            ubx[sl.start + i] = 0.0 if grasping else np.pi
        # ... except a yaw the controller turns to clear the fingers of a neighbour (bounds)
        controlled = DOF_ANGLES[info.dof]
        if grasping and "yaw" in controlled:
            grasp_yaw_vars[(v, a)] = sl.start + 3 + controlled.index("yaw")

    x = ca.vertcat(*xs) if xs else ca.SX.zeros(0)
    p = ca.vertcat(ca.vec(Q0), ca.vec(P0), R, *cut_syms)
    nlp = {"x": x, "p": p, "f": cost, "g": ca.vertcat(*g) if g else ca.SX.zeros(0)}
    ws = goc.settings.waypoints
    opts = {
        "expand": True,
        "print_time": False,
        "error_on_fail": False,
        # CasADi writes its evaluation warnings (a NaN in a derivative) to the user's
        # terminal, a hundred a run; the solver reports them as its status instead
        # (:meth:`WaypointProblem.not_a_number` finds the row). The multipliers of the
        # parameters are never used, and computing them printed one more warning each.
        "show_eval_warnings": False,
        "calc_lam_p": False,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "ipopt.max_iter": ws.max_iter,
        "ipopt.tol": ws.tol,
        "ipopt.acceptable_tol": ws.acceptable_tol,
        "ipopt.acceptable_iter": ws.acceptable_iter,
        "ipopt.warm_start_init_point": "yes",
        "ipopt.warm_start_bound_push": ws.warm_bound_push,
        "ipopt.warm_start_mult_bound_push": ws.warm_bound_push,
        "ipopt.mu_init": ws.warm_mu_init,
        # Mehrotra-style probing of the barrier parameter for warm starts: on 165 recorded
        # pick-and-pour solves it took 8 iterations where the monotone default took 24.
        # Cold solves keep the monotone default, which found seed 4's first plan (probing
        # did not).
        "ipopt.mu_strategy": "adaptive",
        "ipopt.mu_oracle": "probing",
    }
    opts.update(ipopt_options or {})
    cold = {k: v for k, v in opts.items() if not k.startswith("ipopt.warm_start")
            and k not in ("ipopt.mu_init", "ipopt.mu_strategy", "ipopt.mu_oracle")}
    cold["ipopt.max_iter"] = max(int(opts["ipopt.max_iter"]), ws.cold_max_iter)
    solver = ca.nlpsol("waypoints", "ipopt", nlp, opts)
    return WaypointProblem(
        assignment=tuple(sorted(assignment.items())),
        orders={a: tuple(seq) for a, seq in orders.items()}, scope=frozenset(scope),
        slots=slots, dims=dims, n_x=offset, lbx=lbx, ubx=ubx, lbg=np.array(lbg),
        ubg=np.array(ubg), row_nodes=np.array(rows, dtype=int).reshape(-1, 2),
        slot_nodes=slot_nodes, reach_rows=np.array(is_reach, dtype=bool),
        position_vars=position_vars, node_index=dict(node_index), solver=solver,
        agent_index=agent_index, keypoint_index=keypoint_index,
        build_time=time.perf_counter() - t0, constraint_labels=labels,
        constraint_locations=locations, nlp=nlp,
        cold_options=cold, cut_rows=cut_rows, n_cut_params=6 * len(cut_syms),
        grasp_yaw_vars=grasp_yaw_vars)
