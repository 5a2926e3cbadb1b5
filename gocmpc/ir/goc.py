"""The Graph of Constraints (GoC): the compiled task, as pure data.

A :class:`Goc` holds a networkx DAG whose nodes are stages (waypoint constraints, agents,
grasp/release effects) and whose edges carry path constraints; the table of assignable
subtasks (rows of the paper's assignment matrix A, with eligible agents); the grasp intervals
(:class:`Manipulation`) and, derived from them, where every keypoint is at every node
(:class:`KeypointState`) - the transition model the waypoint problem needs.

Nothing here solves anything; :mod:`gocmpc.problem` builds solvers from it.
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Literal

import networkx as nx

from gocmpc.ir.expr import AgentRef, Constraint, to_text
from gocmpc.ir.scene import AgentInfo, ObjectInfo, Scene, sample_scene
from gocmpc.ir.settings import ControllerSettings
from gocmpc.source import Span

_NAME = re.compile(r"(?<![\w.?])\??[A-Za-z_]\w*(?![\w(])")


def bound_text(text: str, bound: tuple[tuple[str, str], ...]) -> str:
    """``text`` (a relation as the action wrote it) with the step's bound arguments in place
    of the action's parameters: ``at(?a.ee, o.center)`` -> ``at(?b.ee, red.center)``. A name
    after a dot (a keypoint) or before ``(`` (a function) is left alone."""
    names = dict(bound)
    if not names:
        return text
    return _NAME.sub(lambda m: names.get(m.group(0), m.group(0)), text)


@dataclass(frozen=True)
class Subtask:
    """An assignable subtask: one plan variable (``?x``), i.e. one row of A."""

    id: str
    steps: tuple[str, ...]
    eligible: tuple[str, ...]
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class Effect:
    """A grasp or release at node completion: ``agent`` attaches/detaches ``keypoints``."""

    kind: Literal["grasp", "release"]
    agent: AgentRef
    keypoints: tuple[str, ...]
    target: str  # the object or keypoint as written
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class NodeInfo:
    """A stage of a plan step: the agents that visit it and what must hold there."""

    id: str
    step: str
    stage: str
    action: str
    agents: tuple[AgentRef, ...]
    waypoint: tuple[Constraint, ...]
    effects: tuple[Effect, ...] = ()
    span: Span | None = field(default=None, compare=False, repr=False)
    dwell: float = 0.0  # s the waypoint relations must hold before the node is done
    #: (parameter, bound argument as written) of the step, for pictures: ``o`` -> ``red``
    bound: tuple[tuple[str, str], ...] = field(default=(), compare=False, repr=False)
    #: the plan step that bound the action: where a finding about a library stage's
    #: relation is located for the spec's author (``span`` is the library's line)
    step_span: Span | None = field(default=None, compare=False, repr=False)

    @property
    def synchronised(self) -> bool:
        return len(self.agents) > 1

    @property
    def grasps(self) -> tuple[Effect, ...]:
        return tuple(e for e in self.effects if e.kind == "grasp")

    @property
    def releases(self) -> tuple[Effect, ...]:
        return tuple(e for e in self.effects if e.kind == "release")


@dataclass(frozen=True)
class EdgeInfo:
    """A precedence between two nodes; ``path`` constraints hold while travelling along it."""

    source: str
    target: str
    kind: Literal["stage", "after", "order"]
    path: tuple[Constraint, ...] = ()


@dataclass(frozen=True)
class Manipulation:
    """A grasp interval: ``agents[0]`` holds ``keypoints`` rigidly from ``grasp`` to ``release``.

    ``release`` is None when the task ends holding. Several agents mean a joint carry,
    allowed only when they grasp in one synchronised stage.
    """

    id: str
    agents: tuple[AgentRef, ...]
    keypoints: tuple[str, ...]
    grasp: str
    release: str | None

    @property
    def agent(self) -> AgentRef:
        return self.agents[0]


@dataclass(frozen=True)
class KeypointState:
    """Where a keypoint is when a node is reached.

    ``initial``: where it is observed now (nobody moves it before this node);
    ``held``: carried rigidly by ``manipulation``'s agent (position follows the agent at this
    node); ``placed``: left where ``manipulation`` released it.
    """

    kind: Literal["initial", "held", "placed"]
    manipulation: str | None = None


@dataclass(frozen=True)
class Disturbance:
    """A scripted disturbance (resolved and checked against the spec's names)."""

    kind: str
    target: str
    at: float | None
    on: tuple[str, str] | None  # (event kind, name): ("grasp", "red"), ("complete", "s.stage")
    delay: float
    delta: tuple[float, ...] | None
    to: tuple[float, ...] | None


@dataclass(frozen=True)
class Goc:
    """A compiled task. ``graph`` is a frozen networkx DiGraph: node attribute ``info``
    (:class:`NodeInfo`), edge attribute ``info`` (:class:`EdgeInfo`)."""

    name: str
    agents: tuple[AgentInfo, ...]
    objects: tuple[ObjectInfo, ...]
    graph: nx.DiGraph = field(compare=False, repr=False)
    subtasks: tuple[Subtask, ...]
    distinct: tuple[tuple[str, str], ...]
    manipulations: tuple[Manipulation, ...]
    keypoint_states: Mapping[str, Mapping[str, KeypointState]] = field(repr=False, compare=False)
    start_path: Mapping[str, tuple[Constraint, ...]] = field(repr=False, compare=False)
    success: tuple[Constraint, ...]
    disturbances: tuple[Disturbance, ...]
    #: every tuning value of the controller (compiled from the spec's ``settings:``)
    settings: ControllerSettings
    files: tuple[str, ...] = ()
    #: groups of nodes of different steps reached together (``order: a.x = b.y``): the
    #: timing problem makes their agents arrive at once and the controller completes them in
    #: one cycle; each member has the predecessors of all of them
    synchronise: tuple[tuple[str, ...], ...] = ()

    # ------------------------------------------------------------------ access
    def node(self, node_id: str) -> NodeInfo:
        return self.graph.nodes[node_id]["info"]

    def edge(self, source: str, target: str) -> EdgeInfo:
        return self.graph.edges[source, target]["info"]

    @property
    def nodes(self) -> list[str]:
        """Node ids in a deterministic topological order; ties follow the plan (the order
        the compiler added the nodes), so an agent with several steps finishes one before
        it starts the next. (A copy: callers may change it.)"""
        return list(self._topological)

    @cached_property
    def _topological(self) -> tuple[str, ...]:
        # the graph is frozen, so the order is computed once (it is asked for every cycle)
        index = {n: i for i, n in enumerate(self.graph.nodes)}
        return tuple(nx.lexicographical_topological_sort(self.graph, key=index.__getitem__))

    @cached_property
    def node_index(self) -> dict[str, int]:
        """Node id -> position in :attr:`nodes`."""
        return {n: i for i, n in enumerate(self._topological)}

    def agent(self, name: str) -> AgentInfo:
        return self._agent_by_name[name]

    @cached_property
    def _agent_by_name(self) -> dict[str, AgentInfo]:
        # asked several times per agent in every control cycle
        return {a.name: a for a in self.agents}

    @cached_property
    def agent_names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.agents)

    def subtask(self, subtask_id: str) -> Subtask:
        for s in self.subtasks:
            if s.id == subtask_id:
                return s
        raise KeyError(subtask_id)

    def manipulation(self, manipulation_id: str) -> Manipulation:
        for m in self.manipulations:
            if m.id == manipulation_id:
                return m
        raise KeyError(manipulation_id)

    def sync_group(self, node: str) -> tuple[str, ...]:
        """The nodes reached together with ``node`` (itself included)."""
        for g in self.synchronise:
            if node in g:
                return g
        return (node,)

    def keypoint_keys(self) -> list[str]:
        return [k for o in self.objects for k in o.keypoint_keys()]

    def edge_motion(self, source: str, target: str) -> dict[str, AgentRef]:
        """Keypoints carried rigidly along edge (source, target), with who carries them."""
        out: dict[str, AgentRef] = {}
        for key, st in self.keypoint_states.get(target, {}).items():
            if st.kind != "held":
                continue
            m = self.manipulation(st.manipulation)
            if m.grasp == source or nx.has_path(self.graph, m.grasp, source):
                out[key] = m.agent
        return out

    def sample_scene(self, seed: int) -> Scene:
        return sample_scene(self.agents, self.objects, seed)

    # ------------------------------------------------------------------ export
    def to_dict(self) -> dict[str, Any]:
        """A stable, JSON-able summary (golden files, ``gocmpc compile --emit-ir``)."""

        def cons(cs: Iterable[Constraint]) -> list[str]:
            out = []
            for c in cs:
                if c.residual is not None:
                    body = f"{c.kind} {to_text(c.residual)}"
                    if c.kind == "eq" and c.tol:
                        body += f" tol {c.tol:g}"
                else:
                    body = f"{c.kind} {c.agent} {','.join(c.keypoints)}".strip()
                out.append(body)
            return out

        nodes = []
        for n in self.nodes:
            info = self.node(n)
            nodes.append({
                "id": n,
                "action": info.action,
                "agents": [str(a) for a in info.agents],
                "waypoint": cons(info.waypoint),
                "effects": [f"{e.kind} {e.agent} {e.target}" for e in info.effects],
                **({"dwell": info.dwell} if info.dwell else {}),
                "keypoints": {k: (s.kind if s.manipulation is None else f"{s.kind} {s.manipulation}")
                              for k, s in sorted(self.keypoint_states.get(n, {}).items())},
            })
        edges = []
        for a, b in sorted(self.graph.edges):
            e = self.edge(a, b)
            motion = self.edge_motion(a, b)
            edges.append({
                "source": a, "target": b, "kind": e.kind, "path": cons(e.path),
                "moves": {k: str(v) for k, v in sorted(motion.items())},
            })
        return {
            "task": self.name,
            "agents": [a.name for a in self.agents],
            "subtasks": [{"id": s.id, "steps": list(s.steps), "eligible": list(s.eligible)}
                         for s in self.subtasks],
            "distinct": [list(p) for p in self.distinct],
            "nodes": nodes,
            "edges": edges,
            "synchronised": [n for n in self.nodes if self.node(n).synchronised],
            # only when used: the golden graphs of specs without '=' stay as they were
            **({"synchronise": [list(g) for g in self.synchronise]} if self.synchronise else {}),
            "manipulations": [{"id": m.id, "agents": [str(a) for a in m.agents],
                               "keypoints": list(m.keypoints), "grasp": m.grasp,
                               "release": m.release} for m in self.manipulations],
            "start_path": {k: cons(v) for k, v in sorted(self.start_path.items()) if v},
            "success": cons(self.success),
        }

    def structure_hash(self) -> str:
        """Hash of the graph's structure and constraints (cache key for built solvers)."""
        text = json.dumps(self.to_dict(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]
