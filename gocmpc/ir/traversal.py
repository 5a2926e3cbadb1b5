"""How agents traverse the remaining subgraph: pure queries on a :class:`~gocmpc.ir.goc.Goc`.

Under a concrete assignment (subtask id -> agent) every node has concrete agents. Each agent's
waypoints are its nodes in a deterministic topological order of the remaining subgraph (the
paper's topologically ordered traversal), with the orderings that one gripper per agent implies
added (:func:`ordering_graph`). The timing problem turns these sequences into arrival
constraints (:func:`gocmpc.problem.timing.arrival_constraints`).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping

import networkx as nx

from gocmpc.errors import SolverError
from gocmpc.ir.goc import Goc


def node_agents(goc: Goc, node: str, assignment: Mapping[str, str]) -> tuple[str, ...]:
    """The concrete agents of a node under ``assignment`` (subtask id -> agent)."""
    return tuple(dict.fromkeys(a.resolve(assignment) for a in goc.node(node).agents))


def remaining_order(goc: Goc, remaining: Iterable[str]) -> list[str]:
    """Remaining nodes in the deterministic topological order of the whole graph."""
    rem = set(remaining)
    return [n for n in goc.nodes if n in rem]


def ordering_graph(goc: Goc, remaining: Iterable[str], assignment: Mapping[str, str]
                   ) -> nx.DiGraph:
    """The remaining subgraph plus the orderings one gripper per agent implies.

    An agent holds one thing at a time, so two of its grasp intervals that the graph leaves
    unordered must not interleave: one is released before the other is grasped. The order
    chosen is the one that keeps the graph acyclic (an interval already under way goes first).
    Raises :class:`SolverError` when neither order is possible: the assignment is infeasible.
    """
    rem = set(remaining)
    g = nx.DiGraph(goc.graph.subgraph(rem))
    by_agent: dict[str, list] = defaultdict(list)
    for m in goc.manipulations:
        if m.release is not None and m.release in rem:
            by_agent[m.agent.resolve(assignment)].append(m)
    for agent, ms in by_agent.items():
        for i, m1 in enumerate(ms):
            for m2 in ms[i + 1:]:
                if _precedes(g, m1.release, m2.grasp) or _precedes(g, m2.release, m1.grasp):
                    continue
                for first, second in ((m1, m2), (m2, m1)):
                    if second.grasp in rem and not nx.has_path(g, second.grasp, first.release):
                        g.add_edge(first.release, second.grasp)
                        break
                else:
                    raise SolverError(f"{agent} would hold {m1.keypoints[0]} and "
                                      f"{m2.keypoints[0]} at once")
    return g


def one_gripper_feasible(goc: Goc, remaining: Iterable[str],
                         assignment: Mapping[str, str]) -> bool:
    """Whether every agent can do its grasp intervals one at a time (see ordering_graph)."""
    try:
        ordering_graph(goc, remaining, assignment)
    except SolverError:
        return False
    return True


def _precedes(g: nx.DiGraph, a: str, b: str) -> bool:
    return a in g and b in g and (a == b or nx.has_path(g, a, b))


def agent_sequences(goc: Goc, remaining: Iterable[str], assignment: Mapping[str, str]
                    ) -> dict[str, list[str]]:
    """For every agent, the remaining nodes it visits, in a topological order of
    :func:`ordering_graph` (so it never needs two grippers).

    Ties follow the plan, except that an agent finishes what it is doing first: a stage
    directly after a release of its own step, by an agent of that release (a retreat), comes
    as soon as it may, at once if the release is done: an arm that went on to an earlier
    subtask of the plan first left the object it had let go of sideways, its fingers still
    beside it, and dragged it off a tray in PyBullet (specs/examples/sort4_bins.yaml, once
    the tray's capsules no longer reached 8.5 cm above it and pushed the gripper up). So do
    the stages up to the release of an object it holds now: an arm given an earlier subtask
    of the plan mid-carry (its agent disabled) went to that subtask's approach with the
    object still in its hand."""
    seqs: dict[str, list[str]] = {a: [] for a in goc.agent_names}
    g = ordering_graph(goc, remaining, assignment)
    index = {n: i for i, n in enumerate(goc.graph.nodes)}  # ties follow the plan
    first = _after_release(goc, g, assignment) | _until_release(goc, g, assignment)
    for n in nx.lexicographical_topological_sort(g, key=lambda v: (v not in first, index[v])):
        for a in node_agents(goc, n, assignment):
            seqs[a].append(n)
    return seqs


def _after_release(goc: Goc, g: nx.DiGraph, assignment: Mapping[str, str]) -> set[str]:
    """The nodes of ``g`` that directly follow a release node of the same step (remaining
    or done) and share an agent with it."""
    out = set()
    for u in goc.graph:
        info = goc.node(u)
        if not info.releases:
            continue
        # a done step's slot may be out of the assignment (its agent disabled: abandoned)
        agents = {a.resolved(assignment) for a in info.agents} - {None}
        out |= {v for v in goc.graph.successors(u) if v in g and goc.node(v).step == info.step
                and agents & set(node_agents(goc, v, assignment))}
    return out


def _until_release(goc: Goc, g: nx.DiGraph, assignment: Mapping[str, str]) -> set[str]:
    """The nodes of ``g`` up to and including the remaining release of a grasp interval whose
    grasp is done (the object is held now) that share the holding agent."""
    out = set()
    for m in goc.manipulations:
        if m.release is None or m.release not in g or m.grasp in g:
            continue
        agent = m.agent.resolved(assignment)
        out |= {v for v in nx.ancestors(g, m.release) | {m.release}
                if agent in node_agents(goc, v, assignment)}
    return out
