"""Where two agents are required at one place: a stage that ``min_agent_distance`` forbids.

The waypoint problem keeps the end-effectors of agents that are at a node together (a
synchronised stage, or stages that ``order: a = b`` reaches together) at least
``settings.min_agent_distance`` apart. A stage that pins both end-effectors to the same
point - a hand-over whose taker comes to the centre of the block the giver holds by its
centre - can then never be reached: a run moves nothing until it gives up. This module finds
what can be known from the graph alone.

A *pin* is an equality relation that fixes one agent's end-effector at a keypoint plus a
constant offset (``at(?a.ee, o.center)``, ``offset(?a.ee, o.c, [0, 0, 0.05])``) or at a
constant point, found by probing the residual (it must be ``x - k - v`` up to sign). An agent
that carries an object it grasped at a pin is pinned there too (the hold keeps the offset;
rotated by the tool, so only its length is known for an agent that controls angles). Two pins
on keypoints of one rigid object are ``| |p - q| - |u - v| |`` apart at least, whatever the
object's pose; that lower bound, less the relations' tolerances, ``epsilon`` each and the hold
tolerance, below ``min_agent_distance`` means the stage cannot be reached.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from gocmpc.ir.expr import AgentAngle, AgentPos, AgentRef, Constraint, KeypointPos, evaluate
from gocmpc.ir.goc import KeypointState, Manipulation, NodeInfo
from gocmpc.ir.refs import object_of
from gocmpc.ir.scene import DOF_ANGLES, AgentInfo, ObjectInfo


@dataclass(frozen=True)
class Pin:
    """``agent``'s end-effector at keypoint ``key`` (None: the world origin) plus ``offset``
    (3,), within ``slack`` m; ``rotated``: the offset turns with the tool (its direction is
    unknown)."""

    agent: AgentRef
    key: str | None
    offset: np.ndarray
    slack: float
    rotated: bool = False


@dataclass(frozen=True)
class Crowding:
    """Two agents a stage needs closer together than ``min_agent_distance``."""

    node: str
    a: AgentRef
    b: AgentRef
    distance: float  # the most the pins allow between them, m


def pin_of(c: Constraint) -> Pin | None:
    """The pin an equality relation puts on one end-effector, or None if it is none."""
    if c.kind != "eq" or c.residual is None or c.residual.shape != (3,):
        return None
    syms = list(c.symbols())
    agents = {s.agent for s in syms if isinstance(s, AgentPos)}
    keys = {s.key for s in syms if isinstance(s, KeypointPos)}
    if len(agents) != 1 or len(keys) > 1 or any(isinstance(s, AgentAngle) for s in syms):
        return None

    def r(x: np.ndarray, k: np.ndarray) -> np.ndarray:
        return np.asarray(evaluate(c.residual, lambda s: x if isinstance(s, AgentPos) else k),
                          float)

    zero = np.zeros(3)
    r0 = r(zero, zero)
    sign = float(r(np.array([1.0, 0, 0]), zero)[0] - r0[0])
    if sign not in (1.0, -1.0):
        return None
    # affine with Jacobians sign*I (agent) and -sign*I (keypoint): check at a generic point
    x, k = np.array([0.31, -0.17, 0.53]), np.array([-0.23, 0.41, 0.07])
    expected = r0 + sign * x - (sign * k if keys else 0.0)
    if not np.allclose(r(x, k), expected, atol=1e-9):
        return None
    return Pin(next(iter(agents)), next(iter(keys), None), -r0 / sign, float(c.tol))


def node_pins(info: NodeInfo, states: Mapping[str, KeypointState],
              manipulations: Mapping[str, Manipulation], nodes: Mapping[str, NodeInfo],
              agents: Mapping[str, AgentInfo], hold_tolerance: float) -> dict[AgentRef, Pin]:
    """Per agent of ``info``, a pin of its end-effector at this node (explicit, or through
    what it holds), if there is one."""
    out: dict[AgentRef, Pin] = {}
    for c in info.waypoint:
        p = pin_of(c)
        if p is not None and p.agent in info.agents:
            out.setdefault(p.agent, p)
    for key, st in sorted(states.items()):
        if st.kind != "held" or st.manipulation is None:
            continue
        m = manipulations[st.manipulation]
        if m.agent not in info.agents or m.agent in out or m.grasp == info.id:
            continue
        obj = object_of(key)
        for c in nodes[m.grasp].waypoint:
            p = pin_of(c)
            if p is None or p.agent != m.agent or p.key is None or object_of(p.key) != obj:
                continue
            agent = agents.get(m.agent.name)
            rotated = agent is None or bool(DOF_ANGLES[agent.dof])
            out[m.agent] = Pin(m.agent, p.key, p.offset, p.slack + hold_tolerance, rotated)
            break
    return out


def closest(a: Pin, b: Pin, objects: Mapping[str, ObjectInfo]) -> float | None:
    """A lower bound on the distance between two pinned end-effectors, m (None: unknown)."""
    if a.key is None and b.key is None:
        gap = float(np.linalg.norm(a.offset - b.offset))
    elif a.key is None or b.key is None:
        return None  # one at a fixed point, one at a keypoint: depends on the scene
    else:
        oa, ob = a.key.split(".", 1), b.key.split(".", 1)
        if oa[0] != ob[0] or objects[oa[0]].deformable:
            return None  # different objects, or cloth keypoints that move apart
        kps = objects[oa[0]].keypoints
        apart = float(np.linalg.norm(np.subtract(kps[oa[1]], kps[ob[1]])))
        if a.rotated or b.rotated:
            if a.key != b.key:
                return None
            gap = abs(float(np.linalg.norm(a.offset)) - float(np.linalg.norm(b.offset)))
        else:
            gap = abs(apart - float(np.linalg.norm(a.offset - b.offset)))
    return gap + a.slack + b.slack


def crowded(groups: Iterable[tuple[str, ...]], nodes: Mapping[str, NodeInfo],
            states: Mapping[str, Mapping[str, KeypointState]],
            manipulations: Iterable[Manipulation], agents: Mapping[str, AgentInfo],
            objects: Mapping[str, ObjectInfo], min_distance: float, epsilon: float,
            hold_tolerance: float) -> list[Crowding]:
    """For each group of nodes reached together (one synchronised node, or an ``=`` group),
    the agent pairs whose pins keep them closer than ``min_distance``."""
    manips = {m.id: m for m in manipulations}
    out = []
    for group in groups:
        pins: list[tuple[str, Pin]] = []
        for n in group:
            for p in node_pins(nodes[n], states.get(n, {}), manips, nodes, agents,
                               hold_tolerance).values():
                pins.append((n, p))
        for i, (na, pa) in enumerate(pins):
            for nb, pb in pins[i + 1:]:
                if pa.agent == pb.agent:
                    continue
                d = closest(pa, pb, objects)
                if d is not None and d + 2 * epsilon < min_distance:
                    out.append(Crowding(nb if nb != na else na, pa.agent, pb.agent,
                                        d + 2 * epsilon))
    return out
