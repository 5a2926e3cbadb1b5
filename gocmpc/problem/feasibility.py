"""Which constraints of a task cannot hold, located at their spec lines.

A task whose waypoint problem has no solution stalls the controller: every cycle reports "no
feasible assignment" and nothing says which stage or relation is at fault. This module says
it, two ways:

* **statically**, without a solve: a constraint that reads no agent and only keypoints that
  nothing moves before its node (the transition model's ``initial`` state) has the value it
  has in the start scene; if that value violates it, it can never hold;
* **node by node**: each node's waypoint constraints (and the path constraints of its
  incoming edges, which must hold there too) are solved on their own, in topological order,
  from the start scene: variables are the configurations of the node's agents (a plan
  variable is one agent for all its step's stages; each eligible one is tried), keypoints follow the graph's transition model (a
  held keypoint rides rigidly with its holder, rotation included, from where the grasp node's
  own solution put the gripper; a released one stays where its release node's solution left
  it). A node none of whose agent choices satisfies its constraints is reported with each
  violated constraint, its residual, whether it fails even alone, and what moves the
  keypoints it depends on.

The node-by-node check is an approximation of the whole problem: it can miss conflicts
between nodes (the controller's run-time counter, ``settings.run.max_infeasible_cycles``,
catches those) and, because an earlier node's solution is one of many, can in principle
flag a node the joint problem could satisfy; static findings are exact.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Mapping
from dataclasses import dataclass

import casadi as ca
import numpy as np

from gocmpc.ir.expr import AgentAngle, AgentPos, Constraint, KeypointPos, evaluate
from gocmpc.ir.goc import Goc
from gocmpc.ir.scene import DOF_ANGLES, Scene, rotation_matrix
from gocmpc.problem.symbolic import CASADI
from gocmpc.rotation import AXES, rotation_symbolic
from gocmpc.source import Span


def _ipopt(goc: Goc) -> dict:
    f = goc.settings.feasibility
    # quiet like the waypoint solver's (gocmpc.problem.waypoints): no CasADi warnings on
    # the user's terminal
    return {"expand": True, "print_time": False, "error_on_fail": False,
            "show_eval_warnings": False, "calc_lam_p": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.max_iter": f.max_iter,
            "ipopt.tol": f.tol, "ipopt.constr_viol_tol": f.constr_viol_tol}


@dataclass(frozen=True)
class Dependency:
    """A keypoint (``object.keypoint``) or end-effector a constraint reads, and what can move
    it at that node (``mover`` None: nothing can)."""

    key: str
    mover: str | None
    how: str

    def text(self) -> str:
        return f"{self.key} ({self.how})"


@dataclass(frozen=True)
class Finding:
    """A constraint that cannot hold at ``node``: ``residual`` > 0 is by how much (its
    units), ``static`` when found without a solve, ``alone`` when it fails even without the
    node's other constraints."""

    node: str
    where: str  # "waypoint" or "path from <node>"
    label: str
    span: Span | None
    residual: float
    depends: tuple[Dependency, ...]
    static: bool
    alone: bool = True
    origin: str = "the start scene"
    #: what else is known to stand in the way (a keypoint beyond the reach of its agent)
    note: str = ""
    #: the plan step of the node, where a relation written in a library (``<std>``) is
    #: reported: the spec's author cannot edit the library's line
    step_span: Span | None = None

    def message(self) -> str:
        what = "can never hold" if self.static else (
            "cannot hold" if self.alone else "cannot hold together with the node's other "
                                              "constraints")
        how = "found without a solve: nothing it reads moves" if self.static else \
            f"solved on its own from {self.origin}"
        deps = "; ".join(d.text() for d in self.depends) or "no keypoints"
        return (f"{self.node} ({self.where}): `{self.label}` {what} (residual "
                f"{self.residual:.3g}; {how}); depends on {deps}"
                + (f"; {self.note}" if self.note else ""))

    @property
    def location(self) -> Span | None:
        """Where the finding is shown: the relation's line, or the plan step's when the
        relation comes from another file (a library action)."""
        if self.step_span is not None and (self.span is None
                                           or self.span.file != self.step_span.file):
            return self.step_span
        return self.span

    def shown(self) -> tuple[Span | None, str]:
        """Where the finding is shown and its message there (naming the library's line
        when it is shown at the plan step)."""
        at = self.location
        text = self.message()
        if at is not self.span and self.span is not None:
            text += f" (relation at {self.span.location()})"
        return at, text

    def render(self) -> str:
        at, text = self.shown()
        where = at.location() if at is not None else "<spec>"
        return f"{where}: error: {text}"


def diagnosis(findings: tuple[Finding, ...] | list[Finding]) -> str:
    """Every finding on its own line (``file:line:col: error: ...``)."""
    return "\n".join(f.render() for f in findings)


def _movers(goc: Goc) -> dict[str, list]:
    out: dict[str, list] = {}
    for m in goc.manipulations:
        for k in m.keypoints:
            out.setdefault(k, []).append(m)
    return out


def dependencies(goc: Goc, node: str, c: Constraint) -> tuple[Dependency, ...]:
    """What ``c`` at ``node`` reads and what can move each of those."""
    movers = _movers(goc)
    out = []
    agents = sorted({str(s.agent) for s in c.symbols() if isinstance(s, (AgentPos, AgentAngle))})
    for a in agents:
        out.append(Dependency(f"{a}.ee", a, f"moved by {a}"))
    states = goc.keypoint_states.get(node, {})
    for key in sorted(c.keypoint_keys()):
        state = states.get(key)
        ms = movers.get(key, [])
        if state is not None and state.kind == "held":
            m = goc.manipulation(state.manipulation)
            out.append(Dependency(key, str(m.agent), f"carried by {m.agent} since {m.grasp}"))
        elif state is not None and state.kind == "placed":
            m = goc.manipulation(state.manipulation)
            out.append(Dependency(key, None, f"left by {m.agent} at {m.release}"))
        elif ms:
            out.append(Dependency(key, None, "not moved before this node (grasped at "
                                             + ", ".join(m.grasp for m in ms) + ")"))
        else:
            out.append(Dependency(key, None, "nothing can move it: no stage grasps it"))
    return tuple(out)


def _static(c: Constraint, node: str, goc: Goc) -> bool:
    if c.residual is None or any(isinstance(s, (AgentPos, AgentAngle)) for s in c.symbols()):
        return False
    states = goc.keypoint_states.get(node, {})
    return all(states.get(k) is not None and states[k].kind == "initial"
               for k in c.keypoint_keys())


def _violation(c: Constraint, r: np.ndarray) -> float:
    r = np.atleast_1d(np.asarray(r, float))
    if c.kind == "le":
        return float(np.max(r))
    return float(np.max(np.abs(r) - c.tol))


def _constraints(goc: Goc, node: str) -> list[tuple[str, Constraint]]:
    out = [("waypoint", c) for c in goc.node(node).waypoint]
    for u in goc.graph.predecessors(node):
        out.extend((f"path from {u}", c) for c in goc.edge(u, node).path)
    return [(w, c) for w, c in out if c.residual is not None]


def check_feasibility(goc: Goc, scene: Scene | None = None,
                      nodes: set[str] | None = None,
                      keypoints: Mapping[str, np.ndarray] | None = None,
                      poses: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
                      assignment: Mapping[str, str] | None = None) -> list[Finding]:
    """Constraints of ``goc`` that cannot hold from ``scene`` (default: seed 0's), static
    ones first for each node (module docstring).

    With ``nodes`` only those (the remaining ones of a run) are checked, from ``keypoints``
    (key -> (3,) m, observed now) and the agents' ``poses`` now (agent -> (position (3,),
    rpy (3,))): what a finished grasp holds rides from where its holder (under
    ``assignment``) is now.

    A plan variable is one agent for all the stages of its steps: the first stage that
    reads it picks the first eligible agent that satisfies it, and the later stages keep
    that agent (a block grasped by the left arm is carried by the left arm). When a later
    stage then fails, the check is done again with the variables the failing stage reads
    bound to each of their other eligible agents, so a step that some eligible agent can
    do in all its stages is never reported because another agent did its first stage."""
    given = dict(assignment or {})
    best = _pass(goc, scene, nodes, keypoints, poses, given)
    order = {v: i for i, v in enumerate(goc.nodes)}

    def rank(result):  # no finding, then the first finding as late as possible
        findings = result[0]
        return (not findings, min((order[f.node] for f in findings), default=len(order)),
                -len(findings))

    limit = goc.settings.feasibility.max_choices
    while best[0]:
        first = min(best[0], key=lambda f: order[f.node]).node
        free = sorted(s for s in _slots_read(goc, first) if s not in given)
        if not free:
            break
        chosen = best[1]
        combos = [dict(zip(free, combo, strict=True)) for combo in
                  itertools.product(*(goc.subtask(s).eligible for s in free))]
        combos = [c for c in combos if any(c[s] != chosen.get(s) for s in free)
                  and _allowed(goc, {**given, **c})][:limit]
        tries = [(_pass(goc, scene, nodes, keypoints, poses, {**given, **c}), c)
                 for c in combos]
        better = [(r, c) for r, c in tries if rank(r) > rank(best)]
        if not better:
            if combos:  # say so: the note names only the agent the finding was solved with
                tried = "also tried with " + ", ".join(
                    f"{s} = " + " | ".join(sorted({c[s] for c in combos})) for s in free)
                best = ([dataclasses.replace(f, note="; ".join(
                    x for x in (f.note, tried + ": no better") if x))
                    if _slots_read(goc, f.node) & set(free) else f for f in best[0]], best[1])
            break
        best, pinned = max(better, key=lambda rc: rank(rc[0]))
        given.update(pinned)
    return best[0]


def _slots_read(goc: Goc, node: str) -> set[str]:
    """The plan variables a node's constraints depend on: its own agents' and the holders'
    of what it reads held."""
    out = {a.name for a in goc.node(node).agents if a.slot}
    for state in goc.keypoint_states.get(node, {}).values():
        if state.kind == "held" and state.manipulation is not None:
            holder = goc.manipulation(state.manipulation).agent
            if holder.slot:
                out.add(holder.name)
    return out


def _allowed(goc: Goc, choice: Mapping[str, str]) -> bool:
    """Whether ``choice`` keeps every ``distinct`` pair of variables on different agents."""
    return all(a not in choice or b not in choice or choice[a] != choice[b]
               for a, b in goc.distinct)


def _pass(goc: Goc, scene: Scene | None, nodes: set[str] | None,
          keypoints: Mapping[str, np.ndarray] | None,
          poses: Mapping[str, tuple[np.ndarray, np.ndarray]] | None,
          assignment: Mapping[str, str]) -> tuple[list[Finding], dict[str, str]]:
    """One node-by-node check with the variables in ``assignment`` bound and each other one
    bound where it is first read; the findings and the variables' agents."""
    scene = scene or goc.sample_scene(0)
    p0 = {k: np.asarray(v, float) for k, v in scene.keypoints().items()}
    origin = "the start scene"
    if keypoints is not None:
        p0.update({k: np.asarray(v, float) for k, v in keypoints.items()})
        origin = "the current scene"
    findings: list[Finding] = []
    where = dict(p0)  # last known world position of every keypoint, in topological order
    grasps: dict = {}
    if nodes is not None and poses is not None:
        grasps[("last",)] = {a: (np.asarray(p, float), np.asarray(r, float))
                             for a, (p, r) in poses.items()}
        for m in goc.manipulations:
            if m.grasp not in nodes and (m.release is None or m.release in nodes):
                holder = m.agent.resolved(assignment)
                if holder in poses:
                    pos, rpy = poses[holder]
                    grasps[(m.grasp, holder)] = (np.asarray(pos, float),
                                                 np.asarray(rpy, float),
                                                 {k: where[k].copy() for k in m.keypoints})
    fixed_choice = dict(assignment)
    for v in goc.nodes:
        if nodes is not None and v not in nodes:
            continue
        cons = _constraints(goc, v)
        static = [(w, c) for w, c in cons if _static(c, v, goc)]
        fixed = {id(c) for _, c in static}
        for w, c in static:
            r = evaluate(c.residual, lambda s: p0[s.key])
            bad = _violation(c, r)
            if bad > goc.settings.feasibility.tolerance:
                findings.append(Finding(v, w, c.label, c.span, bad, dependencies(goc, v, c),
                                        True, origin=origin,
                                        step_span=goc.node(v).step_span))
        live = [(w, c) for w, c in cons if id(c) not in fixed]
        result = _solve_node(goc, v, live, scene, where, grasps, fixed_choice)
        if result is None:
            continue
        bad_rows, alone_fail, choice = result
        for (w, c), resid in bad_rows:
            findings.append(Finding(v, w, c.label, c.span, resid, dependencies(goc, v, c),
                                    False, alone_fail.get(id(c), True), origin,
                                    _out_of_reach(goc, v, c, choice, where),
                                    step_span=goc.node(v).step_span))
    return findings, fixed_choice


def _out_of_reach(goc: Goc, node: str, c: Constraint, choice: Mapping[str, str],
                  where: Mapping[str, np.ndarray]) -> str:
    """A note for each keypoint ``c`` relates to an agent's tool, or to what the agent holds,
    that lies beyond that agent's reach from its base (a knocked block thrown to the other
    side of the table, a put into a bin on the far side): the residual alone does not say
    why the relation cannot hold."""
    states = goc.keypoint_states.get(node, {})
    notes = []

    def known(ref) -> bool:
        return not ref.slot or ref.name in choice

    agents = {s.agent.resolve(choice) for s in c.symbols() if isinstance(s, AgentPos)
              and known(s.agent)}
    # a carry or put reads no tool, only the held keypoint riding in it
    for key in c.keypoint_keys():
        state = states.get(key)
        if state is not None and state.kind == "held" and state.manipulation is not None:
            holder = goc.manipulation(state.manipulation).agent
            if known(holder):
                agents.add(holder.resolve(choice))
    agents = sorted(agents)
    for a in agents:
        info = goc.agent(a)
        base = np.asarray(info.base_position, float)
        for key in sorted(c.keypoint_keys()):
            state = states.get(key)
            if key not in where or (state is not None and state.kind == "held"):
                continue
            far = float(np.linalg.norm(np.asarray(where[key], float) - base))
            if far > info.reach:
                notes.append(f"{key} is {far:.2f} m from {a}'s base, beyond its reach "
                             f"({info.reach:.2f} m)")
    return "; ".join(notes)


def _choices(goc: Goc, node: str, fixed: Mapping[str, str] | None = None
             ) -> list[dict[str, str]]:
    slots = sorted({a.name for a in goc.node(node).agents if a.slot})
    fixed = fixed or {}
    eligible = [(fixed[s],) if s in fixed else goc.subtask(s).eligible for s in slots]
    out = []
    for combo in itertools.islice(itertools.product(*eligible),
                                  goc.settings.feasibility.max_choices):
        choice = dict(zip(slots, combo, strict=True))
        if len(set(combo)) == len(combo) and _allowed(goc, {**fixed, **choice}):
            out.append(choice)
    return out or [{}]


def _solve_node(goc: Goc, v: str, cons: list[tuple[str, Constraint]], scene: Scene,
                where: dict[str, np.ndarray], grasps: dict,
                fixed: dict[str, str] | None = None) -> tuple | None:
    """Solve node ``v``'s constraints for each agent choice; update ``where``/``grasps``
    with the best solution. Returns None when some choice satisfies them, else the violated
    constraints with residuals, per constraint whether it fails alone, and the agent choice
    they were solved with."""
    info = goc.node(v)
    best = None
    for choice in _choices(goc, v, fixed):
        out = _nlp(goc, v, cons, choice, scene, where, grasps)
        if best is None or out["total"] < best["total"]:
            best = out
        if out["total"] <= goc.settings.feasibility.tolerance:
            break
    assert best is not None
    if fixed is not None:
        # the variables this node bound stay bound for the later stages of their steps
        fixed.update(best["choice"])
    # what the node's solution does to what its agents carry, for the nodes after it
    for key, value in best["moved"].items():
        where[key] = value
    last = grasps.setdefault(("last",), {})
    last.update(best["poses"])
    for e in info.grasps:
        agent = e.agent.resolve(best["choice"])
        pos, rpy = best["poses"][agent]
        # by (node, agent): a synchronised grasp (two arms, two cloth corners) has one each
        grasps[(v, agent)] = (pos, rpy, {k: where[k].copy() for k in e.keypoints})
    if best["total"] <= goc.settings.feasibility.tolerance:
        return None
    tol = goc.settings.feasibility.tolerance
    bad = [(wc, r) for wc, r in zip(cons, best["violations"], strict=True) if r > tol]
    alone = {}
    for (w, c), _ in bad:
        solo = _nlp(goc, v, [(w, c)], best["choice"], scene, where, grasps)
        alone[id(c)] = solo["total"] > tol
    return bad, alone, best["choice"]


def _nlp(goc: Goc, v: str, cons: list[tuple[str, Constraint]], choice: Mapping[str, str],
         scene: Scene, where: dict[str, np.ndarray], grasps: dict) -> dict:
    agents = list(dict.fromkeys(a.resolve(choice) for a in goc.node(v).agents))
    start = {a.name: np.asarray(a.start, float) for a in scene.agents}
    xs, lbx, ubx, x0 = [], [], [], []
    poses: dict[str, tuple[ca.SX, ca.SX]] = {}
    grasping = {e.agent.resolve(choice) for e in goc.node(v).grasps}
    anchor_keys = {k for _, c in cons for k in c.keypoint_keys()}
    anchor = np.mean([where[k] for k in anchor_keys], axis=0) if anchor_keys else None
    for a in agents:
        info = goc.agent(a)
        controlled = DOF_ANGLES[info.dof]
        q = ca.SX.sym(f"q_{a}", 3 + len(controlled))
        xs.append(q)
        base = np.asarray(info.base[:3], float)
        lo = base - info.reach
        lo[2] = max(0.0, lo[2])  # nothing below the table
        hi = base + info.reach
        turn = 0.0 if a in grasping else np.pi  # grasps in the neutral tool orientation
        lbx += list(lo) + [-turn] * len(controlled)
        ubx += list(hi) + [turn] * len(controlled)
        guess = anchor if anchor is not None else start[a]
        x0 += list(np.clip(guess, lo, hi)) + [0.0] * len(controlled)
        rpy = [q[3 + controlled.index(ax)] if ax in controlled else 0.0 for ax in AXES]
        poses[a] = (q[0:3], ca.vertcat(*rpy))
    states = goc.keypoint_states.get(v, {})

    def keypoint(key: str):
        state = states.get(key)
        if state is not None and state.kind == "held":
            m = goc.manipulation(state.manipulation)
            holder = m.agent.resolve(choice) if not m.agent.slot or m.agent.name in choice \
                else None
            if holder in poses and (m.grasp, holder) in grasps:
                g_pos, g_rpy, g_kps = grasps[(m.grasp, holder)]
                local = rotation_matrix(g_rpy).T @ (g_kps.get(key, where[key]) - g_pos)
                pos, rpy = poses[holder]
                return pos + rotation_symbolic(rpy) @ ca.DM(local)
        return ca.DM(where[key])

    def lookup(sym):
        if isinstance(sym, KeypointPos):
            return keypoint(sym.key)
        a = sym.agent.resolve(choice) if sym.agent.name in choice or not sym.agent.slot \
            else None
        # an agent that is not at this node stays where it starts
        pos, rpy = poses.get(a) or (ca.DM(start.get(a, np.zeros(3))), ca.DM.zeros(3))
        if isinstance(sym, AgentPos):
            return pos
        return rpy[AXES.index(sym.axis)]

    g, lbg, ubg, rows = [], [], [], []
    for i, (_, c) in enumerate(cons):
        r = ca.vec(evaluate(c.residual, lookup, CASADI))
        g.append(r)
        lo, hi = (-np.inf, 0.0) if c.kind == "le" else (-c.tol, c.tol)
        lbg += [lo] * r.numel()
        ubg += [hi] * r.numel()
        rows += [i] * r.numel()
    for a in agents:
        info = goc.agent(a)
        if info.kind == "ur5e":
            g.append(ca.sumsqr(poses[a][0] - ca.DM(info.base[:3])) - info.reach ** 2)
            lbg.append(-np.inf)
            ubg.append(0.0)
            rows.append(-1)
    moved_keys = [k for k, s in states.items() if s.kind == "held"]
    if not xs:  # no agent: every value is a constant
        vals = [_violation(c, np.asarray(evaluate(c.residual, lookup, CASADI), float))
                for _, c in cons]
        return {"total": max(vals, default=0.0), "violations": vals, "choice": dict(choice),
                "poses": {}, "moved": {}}
    x = ca.vertcat(*xs)
    f = goc.settings.feasibility
    cost = sum(f.start_weight * ca.sumsqr(poses[a][0] - ca.DM(start[a]))
               + f.angle_weight * ca.sumsqr(poses[a][1]) for a in agents)
    gv = ca.vertcat(*g) if g else ca.SX.zeros(0)
    solver = ca.nlpsol("feasibility", "ipopt", {"x": x, "f": cost, "g": gv}, _ipopt(goc))
    gfun = ca.Function("g", [x], [gv])
    # the same question as a least-squares problem: the squared violation, bounds only. A
    # norm or max that IPOPT's constrained iterates stall on (docs/rekep.md) has its kink
    # where it is satisfied, where a squared hinge is flat
    lo_g, hi_g = ca.DM(np.where(np.isfinite(lbg), lbg, -1e20)), \
        ca.DM(np.where(np.isfinite(ubg), ubg, 1e20))
    penalty = ca.sumsqr(ca.fmax(gv - hi_g, 0)) + ca.sumsqr(ca.fmax(lo_g - gv, 0)) \
        if g else ca.SX(0)
    relaxed = ca.nlpsol("feasibility_ls", "ipopt", {"x": x, "f": penalty + f.ls_cost_weight * cost},
                        {**_ipopt(goc), "ipopt.hessian_approximation": "limited-memory"})
    lbx_, ubx_ = np.array(lbx), np.array(ubx)
    starts = [np.array(x0)]
    last = grasps.get(("last",), {})
    if all(a in last for a in agents):
        starts.insert(0, np.concatenate([np.concatenate([last[a][0], _angles(goc, a, last[a][1])])
                                         for a in agents]))
    # an orientation where a direction's violation is stationary (a pen exactly level)
    # stalls a gradient method: also start turned
    # the carried keypoints moved onto the place the node's constraints are about
    held_keys = [k for k in anchor_keys if states.get(k) is not None and states[k].kind == "held"]
    if held_keys and anchor is not None:
        fk = ca.Function("held", [x], [ca.horzcat(*[keypoint(k) for k in held_keys])])
        for guess in list(starts):
            g_ = np.clip(guess, lbx_, ubx_)
            shift = anchor - np.asarray(fk(g_), float).mean(axis=1)
            moved_guess = g_.copy()
            for i in range(len(agents)):
                off = sum(3 + len(DOF_ANGLES[goc.agent(b).dof]) for b in agents[:i])
                moved_guess[off:off + 3] += shift
            starts.append(moved_guess)
    angle_vars = np.flatnonzero(_angle_mask(goc, agents))
    if angle_vars.size:
        turned = np.array(x0, float)
        turned[angle_vars] = 0.7
        starts.append(turned)
    best = None
    attempts = [(solver, guess, True) for guess in starts] + \
        [(relaxed, guess, False) for guess in starts]
    for nlp, guess, constrained in attempts:
        bounds = {"lbg": lbg, "ubg": ubg} if constrained else {}
        sol = nlp(x0=np.clip(guess, lbx_, ubx_), lbx=lbx, ubx=ubx, **bounds)
        xv = np.asarray(sol["x"], float).ravel()
        gval = np.asarray(gfun(xv), float).ravel()
        viol = []
        for i, (_, c) in enumerate(cons):
            r = np.array([gval[j] for j in range(len(rows)) if rows[j] == i])
            viol.append(_violation(c, r) if r.size else 0.0)
        if best is None or max(viol, default=0.0) < max(best[1], default=0.0):
            best = (xv, viol)
        if max(viol, default=0.0) <= goc.settings.feasibility.tolerance:
            break
    xv, viol = best
    fx = ca.Function("p", [x], [ca.vertcat(*[ca.vertcat(*poses[a]) for a in agents])])
    flat = np.asarray(fx(xv), float).ravel()
    solved = {a: (flat[6 * i:6 * i + 3], flat[6 * i + 3:6 * i + 6]) for i, a in enumerate(agents)}
    moved = {}
    for k in moved_keys:
        e = keypoint(k)
        moved[k] = np.asarray(ca.Function("k", [x], [e])(xv), float).ravel() \
            if isinstance(e, ca.SX) else np.asarray(e, float).ravel()
    return {"total": max(viol, default=0.0), "violations": viol, "choice": dict(choice),
            "poses": solved, "moved": moved}


def _angles(goc: Goc, agent: str, rpy: np.ndarray) -> np.ndarray:
    controlled = DOF_ANGLES[goc.agent(agent).dof]
    return np.array([rpy[AXES.index(ax)] for ax in controlled])


def _angle_mask(goc: Goc, agents: list[str]) -> list[bool]:
    out = []
    for a in agents:
        out += [False] * 3 + [True] * len(DOF_ANGLES[goc.agent(a).dof])
    return out


def static_findings(goc: Goc, scene: Scene | None = None) -> list[Finding]:
    """Only the findings made without a solve (exact; cheap)."""
    scene = scene or goc.sample_scene(0)
    p0 = {k: np.asarray(v, float) for k, v in scene.keypoints().items()}
    out = []
    for v in goc.nodes:
        for w, c in _constraints(goc, v):
            if _static(c, v, goc):
                bad = _violation(c, evaluate(c.residual, lambda s: p0[s.key]))
                if bad > goc.settings.feasibility.tolerance:
                    out.append(Finding(v, w, c.label, c.span, bad, dependencies(goc, v, c),
                                       True))
    return out
