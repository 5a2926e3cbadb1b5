"""Choosing which agent does each assignable subtask, at any scale.

The paper enumerates all M^K assignments and solves an NLP for each; that is 4^11 at 11 blocks
and 4 arms. Here every candidate is first scored by a cheap bound - the per-agent polyline
through *anchor points* of its nodes (last solved waypoints, else the keypoints the node's
constraints mention), plus ``settings.assignment.makespan`` (the spec's
``weights.makespan``) times the longest one (0 by default, the paper's total path length;
more spreads work over the arms), plus a penalty for anchors out of an arm's reach - and only
the few best are solved as NLPs (budgets: ``settings.assignment``). Small problems are
enumerated exactly; large ones use a greedy construction followed by a first-improvement
descent over single reassignments and pairwise swaps.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from gocmpc.ir.goc import Goc
from gocmpc.ir.traversal import remaining_order


@dataclass(frozen=True)
class AssignmentProblem:
    """What the search needs to score assignments of the ``free`` subtasks."""

    goc: Goc
    remaining: frozenset[str]
    free: tuple[str, ...]  # subtask ids the search may change
    fixed: Mapping[str, str]  # subtask id -> agent, for the rest
    eligible: Mapping[str, tuple[str, ...]]
    anchors: Mapping[str, np.ndarray]  # node -> (3,) anchor point
    positions: Mapping[str, np.ndarray]  # agent -> (3,) current position


def score(problem: AssignmentProblem, assignment: Mapping[str, str]) -> float:
    """The cheap bound: sum of per-agent path lengths + makespan + reach penalties.

    An anchor closer than ``reach_margin`` to the edge of an arm's reach counts as out of
    it: anchors are node positions up to the grasp offset and the tolerances, and an arm
    chosen for a tower 1.5 cm inside its reach could not carry its block there (1 cm short)
    once it held it."""
    goc = problem.goc
    s = goc.settings.assignment
    lengths = {a: 0.0 for a in goc.agent_names}
    last = {a: problem.positions[a] for a in goc.agent_names}
    penalty = 0.0
    for n in remaining_order(goc, problem.remaining):
        anchor = problem.anchors[n]
        for ref in goc.node(n).agents:
            a = ref.resolve(assignment)
            lengths[a] += float(np.linalg.norm(anchor - last[a]))
            last[a] = anchor
            info = goc.agent(a)
            if np.linalg.norm(anchor - info.base_position) > info.reach - s.reach_margin:
                penalty += s.unreachable_penalty
    return sum(lengths.values()) + s.makespan * max(lengths.values()) + penalty


def _valid(goc: Goc, assignment: Mapping[str, str]) -> bool:
    return all(assignment[a] != assignment[b] for a, b in goc.distinct
               if a in assignment and b in assignment)


def candidates(problem: AssignmentProblem, incumbent: Mapping[str, str] | None,
               count: int) -> list[dict[str, str]]:
    """Up to ``count`` distinct assignments, best bound first; the incumbent is always kept."""
    free = problem.free
    out: list[dict[str, str]] = []
    if not free:
        return [dict(problem.fixed)]
    choices = [problem.eligible[s] for s in free]
    total = int(np.prod([len(c) for c in choices]))
    if total <= problem.goc.settings.assignment.enumeration_limit:
        scored = []
        for combo in itertools.product(*choices):
            a = dict(problem.fixed)
            a.update(zip(free, combo, strict=True))
            if _valid(problem.goc, a):
                scored.append((score(problem, a), combo, a))
        scored.sort(key=lambda t: (t[0], t[1]))
        out = [a for _, _, a in scored[:count]]
    else:
        out = _local_search(problem, incumbent, count)
    if incumbent is not None and _valid(problem.goc, incumbent):
        inc = dict(problem.fixed)
        inc.update({s: incumbent[s] for s in free if s in incumbent})
        if all(s in inc for s in free):
            out = [inc] + [a for a in out if a != inc][: max(0, count - 1)]
    return out


def _greedy(problem: AssignmentProblem) -> dict[str, str]:
    a = dict(problem.fixed)
    for s in problem.free:  # subtasks come in plan order
        best, best_score = None, np.inf
        for agent in problem.eligible[s]:
            trial = dict(a)
            trial[s] = agent
            for rest in problem.free:  # unassigned subtasks temporarily go to the same agent
                trial.setdefault(rest, agent)
            if not _valid(problem.goc, trial):
                continue
            sc = score(problem, trial)
            if sc < best_score:
                best, best_score = agent, sc
        a[s] = best if best is not None else problem.eligible[s][0]
    return a


def _local_search(problem: AssignmentProblem, incumbent: Mapping[str, str] | None,
                  count: int) -> list[dict[str, str]]:
    """First-improvement descent over single reassignments and pairwise swaps, from the
    greedy assignment and from the incumbent, until no neighbour is better (or the budget of
    bound evaluations, ``local_search_evaluations``, is spent); the ``count`` best
    assignments seen are returned."""
    max_evaluations = problem.goc.settings.assignment.local_search_evaluations
    starts = [_greedy(problem)]
    if incumbent is not None and all(s in incumbent for s in problem.free):
        inc = dict(problem.fixed)
        inc.update({s: incumbent[s] for s in problem.free})
        starts.append(inc)
    seen: dict[tuple, float] = {}

    def key(a: Mapping[str, str]) -> tuple:
        return tuple(a[s] for s in problem.free)

    def evaluate(a: Mapping[str, str]) -> float:
        k = key(a)
        if k not in seen:
            seen[k] = score(problem, a) if _valid(problem.goc, a) else np.inf
        return seen[k]

    for start in starts:
        current = dict(start)
        current_score = evaluate(current)
        improved = True
        while improved and len(seen) < max_evaluations:
            improved = False
            for trial in _neighbours(problem, current):
                if key(trial) in seen:
                    continue
                sc = evaluate(trial)
                if sc < current_score - 1e-9:
                    # move, and scan the new point's neighbours (the old list is stale)
                    current, current_score, improved = trial, sc, True
                    break
                if len(seen) >= max_evaluations:
                    break
    ranked = sorted(seen.items(), key=lambda kv: kv[1])[:count]
    out = []
    for k, sc in ranked:
        if not np.isfinite(sc):
            continue
        a = dict(problem.fixed)
        a.update(zip(problem.free, k, strict=True))
        out.append(a)
    return out or [_greedy(problem)]


def _neighbours(problem: AssignmentProblem, a: Mapping[str, str]) -> Sequence[dict[str, str]]:
    out = []
    free = problem.free
    for s in free:
        for agent in problem.eligible[s]:
            if agent != a[s]:
                t = dict(a)
                t[s] = agent
                out.append(t)
    for s1, s2 in itertools.combinations(free, 2):
        if a[s1] != a[s2] and a[s2] in problem.eligible[s1] and a[s1] in problem.eligible[s2]:
            t = dict(a)
            t[s1], t[s2] = a[s2], a[s1]
            out.append(t)
    return out
