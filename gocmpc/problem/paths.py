"""Agent paths through the remaining subgraph, and the timing constraints between them.

Under a concrete assignment every node has concrete agents. Each agent's waypoints are its
nodes in a deterministic topological order of the remaining subgraph (the paper's
topologically ordered traversal). Graph edges between nodes of different agents become
``<=`` arrival constraints; a node with several agents becomes ``=`` constraints (they
arrive together).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from gocmpc.ir.goc import Goc


@dataclass(frozen=True)
class ArrivalConstraint:
    """arrival(agent_a, index_a) <= (``le``) or == (``eq``) arrival(agent_b, index_b)."""

    kind: str
    agent_a: str
    index_a: int
    agent_b: str
    index_b: int


def node_agents(goc: Goc, node: str, assignment: Mapping[str, str]) -> tuple[str, ...]:
    """The concrete agents of a node under ``assignment`` (subtask id -> agent)."""
    return tuple(dict.fromkeys(a.resolve(assignment) for a in goc.node(node).agents))


def remaining_order(goc: Goc, remaining: Iterable[str]) -> list[str]:
    """Remaining nodes in the deterministic topological order of the whole graph."""
    rem = set(remaining)
    return [n for n in goc.nodes if n in rem]


def agent_sequences(goc: Goc, remaining: Iterable[str], assignment: Mapping[str, str]
                    ) -> dict[str, list[str]]:
    """For every agent, the remaining nodes it visits, in order."""
    seqs: dict[str, list[str]] = {a: [] for a in goc.agent_names}
    for n in remaining_order(goc, remaining):
        for a in node_agents(goc, n, assignment):
            seqs[a].append(n)
    return seqs


def arrival_constraints(goc: Goc, remaining: Iterable[str], assignment: Mapping[str, str],
                        sequences: Mapping[str, list[str]]) -> list[ArrivalConstraint]:
    """The ``<=`` and ``=`` timing constraints among the agents' waypoints."""
    rem = set(remaining)
    index = {(a, n): i for a, seq in sequences.items() for i, n in enumerate(seq)}
    out: list[ArrivalConstraint] = []
    sub = goc.graph.subgraph(rem)
    # Same-agent edges are implied by the agent's own (topological) order; every other edge
    # is a constraint, so orderings through a third agent's nodes follow by transitivity.
    for a, b in sub.edges:
        for ja in node_agents(goc, a, assignment):
            for jb in node_agents(goc, b, assignment):
                if ja != jb:
                    out.append(ArrivalConstraint("le", ja, index[ja, a], jb, index[jb, b]))
    for n in rem:
        agents = node_agents(goc, n, assignment)
        for j in agents[1:]:
            out.append(ArrivalConstraint("eq", agents[0], index[agents[0], n], j, index[j, n]))
    return _dedupe(out)


def _dedupe(cs: list[ArrivalConstraint]) -> list[ArrivalConstraint]:
    seen, out = set(), []
    for c in cs:
        k = (c.kind, c.agent_a, c.index_a, c.agent_b, c.index_b)
        if k not in seen:
            seen.add(k)
            out.append(c)
    return out
