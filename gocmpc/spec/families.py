"""Generated task families: specs built from a few integers, for scaling studies.

The one family so far is **stacking**, the paper's N-block / M-arm scalability task written in
the style of ``specs/block_stacking.yaml``:

* ``M`` UR5e arms (``arm0`` ...) stand on a circle of radius :data:`ARM_RADIUS` around the table
  centre (the world origin), each facing the centre, with reach :data:`ARM_REACH` and a start
  position :data:`START_IN` in front of its base at :data:`START_HEIGHT`;
* ``N`` 5 cm blocks (``block0`` ...) are dealt round-robin to the arms and laid out in a small
  grid in front of each arm (two rows, slots spreading sideways), so every block is well within
  reach of at least the arm it is dealt to; with ``seed_ranges`` each x/y coordinate is a
  ±:data:`JITTER` range drawn by the scene seed;
* blocks go into towers of at most three, built at fixed spots near the centre that at least
  two arms reach (one spot in the centre, or a ring of spots); block ``3t`` is put on spot
  ``t`` with std's ``pick_place``, blocks ``3t+1`` and ``3t+2`` are ``stack``-ed on the one below,
  with an ``order`` entry ``below.retreat < above.carry`` for each;
* every block's step has its own agent variable ``?b0``, ``?b1`` ..., so the assignment of
  blocks to arms is left entirely to the optimiser.

The graph has five nodes per block. :func:`family_spec` is the entry point for a CLI
(``--family stacking --set blocks=11 --set arms=4``). Units: metres, radians.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import networkx as nx

from gocmpc.errors import Diagnostic, SpecError
from gocmpc.spec.ast import TaskSpec

ARM_RADIUS = 0.75  # m, table centre to each arm base
ARM_REACH = 0.85  # m
START_IN = 0.35  # m, start position in front of the base, towards the centre
START_HEIGHT = 0.30  # m
BLOCK = 0.05  # m, block edge
# m, block rows in front of each arm (distance from its base): 16 cm apart, so the open
# fingers (62 mm from the tool axis, along the row direction) grasp one without touching the
# next, wherever the seed puts the two
ROWS = (0.28, 0.44)
SLOT_PITCH = 0.12  # m, between neighbouring block slots
# m, half-width of a block's x/y range; with SLOT_PITCH it keeps two axis-aligned blocks
# apart wherever the seed puts them, even for a diagonal pair: 0.12 cos 45° - 2 (0.015) > 0.05
JITTER = 0.015
TOWER_HEIGHT = 3  # blocks per tower at most
TOWER_PITCH = 0.13  # m, least distance between two tower spots
CLEARANCE = 0.08  # m, std's approach height above a block
REACH_MARGIN = 0.05  # m, kept free at the edge of the reach sphere
COLORS = ("red", "blue", "green", "yellow", "orange", "purple", "cyan", "magenta", "white",
          "brown")


def _fail(message: str, hint: str | None = None) -> SpecError:
    return SpecError([Diagnostic(message, None, hint)])


def _r(v: float) -> float:
    """Round to 0.1 mm so generated files read cleanly (and -0.0 never appears)."""
    return round(v, 4) + 0.0


def _arm_bases(arms: int) -> list[tuple[float, float, float]]:
    """``(x, y, yaw)`` of each base; yaw faces the table centre."""
    out = []
    for i in range(arms):
        # the first arm sits at -y like block_stacking.yaml's `left`
        theta = -math.pi / 2 + 2 * math.pi * i / arms
        x, y = ARM_RADIUS * math.cos(theta), ARM_RADIUS * math.sin(theta)
        out.append((x, y, math.atan2(-y, -x)))
    return out


def _slots(arms: int) -> list[tuple[float, float]]:
    """Block slots in front of one arm as (distance from base, sideways offset), nearest
    first; sideways offsets stay inside the arm's wedge so neighbouring arms' grids never meet."""
    slots = []
    for d in ROWS:
        rho = ARM_RADIUS - d  # distance of the row from the table centre
        half_wedge = rho * math.sin(math.pi / arms) - (SLOT_PITCH / 2 + JITTER) if arms > 1 \
            else math.inf
        k = 0
        while True:
            offsets = [0.0] if k == 0 else [k * SLOT_PITCH, -k * SLOT_PITCH]
            lateral_ok = k * SLOT_PITCH <= half_wedge
            reach_ok = math.hypot(d, k * SLOT_PITCH, BLOCK / 2 + CLEARANCE) + JITTER <= \
                ARM_REACH - REACH_MARGIN
            if not (lateral_ok and reach_ok):
                break
            slots.extend((d, s) for s in offsets)
            k += 1
    return sorted(slots, key=lambda s: (abs(s[1]), s[0], s[1]))


def _tower_spots(towers: int, top: float, bases: list[tuple[float, float, float]],
                 blocks: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Spots on a square grid round the centre, nearest first, that ``min(2, arms)`` arms
    reach up to height ``top`` and that keep clear of every block's slot; at most ``towers``."""
    n = math.ceil(ARM_RADIUS / TOWER_PITCH)
    grid = [(i * TOWER_PITCH, j * TOWER_PITCH) for i in range(-n, n + 1) for j in range(-n, n + 1)]
    grid.sort(key=lambda p: (round(math.hypot(*p), 6), math.atan2(p[1], p[0])))
    need = min(2, len(bases))
    out = []
    for p in grid:
        if len(out) == towers:
            break
        clear = all(math.hypot(p[0] - bx, p[1] - by) >= TOWER_PITCH for bx, by in blocks) \
            and all(math.hypot(p[0] - bx, p[1] - by) >= min(ROWS) for bx, by, _ in bases)
        if clear and _reaching(p, top, bases) >= need:
            out.append(p)
    return out


def _block_xy(base: tuple[float, float, float], slot: tuple[float, float]) -> tuple[float, float]:
    """Nominal x, y of a block in ``slot`` (distance ahead, offset sideways) of an arm."""
    x, y, yaw = base
    d, side = slot
    ux, uy = math.cos(yaw), math.sin(yaw)  # the arm faces the centre along yaw
    return x + d * ux - side * uy, y + d * uy + side * ux


def _reaching(spot: tuple[float, float], height: float,
              bases: list[tuple[float, float, float]]) -> int:
    return sum(math.hypot(spot[0] - x, spot[1] - y, height) <= ARM_REACH - REACH_MARGIN
               for x, y, _ in bases)


def stacking_spec(blocks: int, arms: int, seed_ranges: bool = True) -> TaskSpec:
    """The N-block / M-arm stacking task as a :class:`TaskSpec` (see the module docstring).

    Raises :class:`SpecError` when the numbers do not fit the layout (fewer than one block
    or arm, more blocks than the arms' grids hold, tower spots out of reach).
    """
    for name, value in (("blocks", blocks), ("arms", arms)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise _fail(f"stacking: '{name}' must be a whole number >= 1, got {value!r}")
    bases = _arm_bases(arms)
    slots = _slots(arms)
    per_arm = math.ceil(blocks / arms)
    if per_arm > len(slots):
        raise _fail(f"stacking: {blocks} blocks do not fit in front of {arms} arms "
                    f"({len(slots)} slots per arm)", hint=f"at most {len(slots) * arms} blocks, "
                    "or add arms")
    towers = math.ceil(blocks / TOWER_HEIGHT)
    # the highest point a tower asks for: the top block's carry waypoint
    top = BLOCK / 2 + BLOCK * (min(blocks, TOWER_HEIGHT) - 1) + CLEARANCE
    positions = [_block_xy(bases[k % arms], slots[k // arms]) for k in range(blocks)]
    spots = _tower_spots(towers, top, bases, positions)
    if len(spots) < towers:
        raise _fail(f"stacking: {towers} towers of {TOWER_HEIGHT} do not fit where two arms "
                    f"reach ({len(spots)} spots with {arms} arms)",
                    hint=f"at most {len(spots) * TOWER_HEIGHT} blocks, or add arms")

    dealt = _deal_to_towers(positions, spots, bases, top, arms)
    if dealt is None:
        raise _fail(f"stacking: with {arms} arms, {blocks} blocks cannot all go to a tower "
                    "that the arm in front of them reaches", hint="change blocks or arms")
    positions = dealt

    agents: dict[str, Any] = {}
    for i, (x, y, yaw) in enumerate(bases):
        ux, uy = math.cos(yaw), math.sin(yaw)  # the arm faces the centre along yaw
        agents[f"arm{i}"] = {
            "kind": "ur5e",
            "base": [_r(x), _r(y), 0.0, 0.0, 0.0, _r(yaw)],
            "start": [_r(x + START_IN * ux), _r(y + START_IN * uy), START_HEIGHT],
            "reach": ARM_REACH,
        }

    objects: dict[str, Any] = {}
    for k, (px, py) in enumerate(positions):
        xy = [[_r(c - JITTER), _r(c + JITTER)] if seed_ranges else _r(c) for c in (px, py)]
        objects[f"block{k}"] = {
            "shape": "box",
            "size": [BLOCK, BLOCK, BLOCK],
            "position": [*xy, BLOCK / 2],
            "color": COLORS[k % len(COLORS)],
        }

    plan: list[dict[str, Any]] = []
    order: list[str] = []
    success: list[str] = []
    step_of: dict[int, str] = {}
    for k in range(blocks):
        t, level = divmod(k, TOWER_HEIGHT)
        if level == 0:
            sx, sy = spots[t]
            spot = [_r(sx), _r(sy), BLOCK / 2]
            step = f"block{k}_to_tower{t}"
            plan.append({"id": step, "action": "pick_place", "args": [f"?b{k}", f"block{k}", spot]})
            success.append(f"near(block{k}.center, {_vector(spot)}, 0.02)")
        else:
            step = f"block{k}_on_block{k - 1}"
            plan.append({"id": step, "action": "stack",
                         "args": [f"?b{k}", f"block{k}", f"block{k - 1}"]})
            order.append(f"{step_of[k - 1]}.retreat < {step}.carry")
            success.append(f"near(block{k}.center, block{k - 1}.center + [0, 0, {BLOCK:g}], 0.015)")
        step_of[k] = step

    data = {
        "task": f"stacking_{blocks}_blocks_{arms}_arms",
        "description": f"Stack {blocks} blocks into {towers} tower{'s' * (towers != 1)} "
                       f"with {arms} arm{'s' * (arms != 1)} (generated: stacking family).",
        "agents": agents,
        "objects": objects,
        "plan": plan,
        "order": order,
        "success": success,
        # with many arms, the total path alone piles the blocks on the nearest arms
        "settings": {"weights": {"makespan": 1.0}},
    }
    return TaskSpec.model_validate(data)


def _deal_to_towers(positions: list[tuple[float, float]], spots: list[tuple[float, float]],
                    bases: list[tuple[float, float, float]], top: float, arms: int
                    ) -> list[tuple[float, float]] | None:
    """Block positions reordered so that blocks ``3t .. 3t+2`` (tower ``t``) lie in front of
    arms that reach tower ``t``'s spot, or None if no such order exists. Block ``k`` is laid
    out in front of arm ``k % arms``; with three or more arms a block in front of one arm
    could otherwise go to a tower only the far side reaches (a task that needs a hand-over
    the plan does not have). A bipartite matching of blocks to tower places; where blocks
    already fit, their order is kept."""
    blocks = len(positions)
    places = [(t, j) for t in range(len(spots)) for j in range(TOWER_HEIGHT)
              if t * TOWER_HEIGHT + j < blocks]
    fits = {(k, p) for k in range(blocks) for p in places
            if _reaching(spots[p[0]], top, [bases[k % arms]])}
    if all((k, places[k]) in fits for k in range(blocks)):
        return list(positions)
    g = nx.Graph()
    g.add_nodes_from(range(blocks), bipartite=0)
    g.add_nodes_from(places, bipartite=1)
    g.add_edges_from(fits)
    match = nx.bipartite.maximum_matching(g, top_nodes=range(blocks))
    if any(k not in match for k in range(blocks)):
        return None
    by_place = {match[k]: k for k in range(blocks)}
    return [positions[by_place[p]] for p in places]


def _vector(v: list[float]) -> str:
    return "[" + ", ".join(f"{c:g}" for c in v) + "]"


@dataclass(frozen=True)
class Family:
    """A generated family: its builder, its integer parameters with defaults, and a summary."""

    build: Callable[..., TaskSpec]
    defaults: Mapping[str, int] = field(default_factory=dict)
    summary: str = ""


FAMILIES: dict[str, Family] = {
    "stacking": Family(stacking_spec, {"blocks": 3, "arms": 2},
                       "N blocks into towers of three with M UR5e arms round a table"),
}


def family_spec(name: str, params: Mapping[str, int] | None = None) -> TaskSpec:
    """Build a spec of family ``name`` from integer parameters (missing ones take defaults).

    ``family_spec("stacking", {"blocks": 11, "arms": 4})``; unknown families or parameters
    raise :class:`SpecError` naming the allowed ones.
    """
    family = FAMILIES.get(name)
    if family is None:
        raise _fail(f"unknown task family '{name}'", hint="families: " + ", ".join(FAMILIES))
    params = dict(params or {})
    unknown = sorted(set(params) - set(family.defaults))
    if unknown:
        raise _fail(f"family '{name}' has no parameter '{unknown[0]}'",
                    hint="parameters: " + ", ".join(f"{k} (default {v})"
                                                    for k, v in family.defaults.items()))
    return family.build(**{**family.defaults, **params})
