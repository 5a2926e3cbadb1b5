"""The generated stacking family: N blocks, M arms, towers of three.

Checks that the sizes the paper's scalability runs use compile into graphs of the right
shape, that the layout is physically sensible (reach, no overlapping blocks, shared tower
spots), that the generated spec survives both writers, and that bad parameters are refused.
"""

from __future__ import annotations

import itertools
import math

import pytest

from gocmpc.errors import SpecError
from gocmpc.ir.compile import compile_spec
from gocmpc.spec.ast import TaskSpec
from gocmpc.spec.families import (
    ARM_RADIUS,
    BLOCK,
    CLEARANCE,
    FAMILIES,
    family_spec,
    stacking_spec,
)
from gocmpc.spec.format import to_goc, to_yaml
from gocmpc.spec.loader import parse_spec_text

SIZES = [(3, 2), (11, 4), (20, 6)]


def _corners(position: list) -> list[tuple[float, float]]:
    """The x/y corners of an object's position range (a fixed coordinate is its own range)."""
    x, y = ((c, c) if isinstance(c, float) else tuple(c) for c in position[:2])
    return list(itertools.product(x, y))


def _interval(position: list) -> list[tuple[float, float]]:
    return [(c, c) if isinstance(c, float) else tuple(c) for c in position[:2]]


def _dist(p, q, dz: float = 0.0) -> float:
    return math.hypot(p[0] - q[0], p[1] - q[1], dz)


@pytest.mark.parametrize(("blocks", "arms"), SIZES)
def test_family_compiles_to_five_nodes_per_block(blocks: int, arms: int) -> None:
    goc = compile_spec(stacking_spec(blocks, arms))
    towers = math.ceil(blocks / 3)
    assert len(goc.nodes) == 5 * blocks
    assert goc.agent_names == tuple(f"arm{i}" for i in range(arms))
    # one open assignment per block, any arm may take it
    assert [s.id for s in goc.subtasks] == [f"?b{k}" for k in range(blocks)]
    assert all(len(s.steps) == 1 and s.eligible == goc.agent_names for s in goc.subtasks)
    order = [(a, b) for a, b in goc.graph.edges if goc.edge(a, b).kind == "order"]
    assert len(order) == blocks - towers
    assert all(a.endswith(".retreat") and b.endswith(".carry") for a, b in order)
    assert len(goc.manipulations) == blocks
    assert len(goc.success) == blocks


@pytest.mark.parametrize(("blocks", "arms"), SIZES)
def test_towers_hold_at_most_three_blocks(blocks: int, arms: int) -> None:
    spec = stacking_spec(blocks, arms)
    bases = [p for p in spec.plan if p.action == "pick_place"]
    assert len(bases) == math.ceil(blocks / 3)
    on = {p.args[1]: p.args[2] for p in spec.plan if p.action == "stack"}
    for block in on:  # follow each stacked block down to its tower's base
        depth, below = 1, on[block]
        while below in on:
            depth, below = depth + 1, on[below]
        assert depth <= 2
    spots = [tuple(p.args[2]) for p in bases]
    assert len(set(spots)) == len(spots)


def _check_layout(spec: TaskSpec) -> None:
    arms = len(spec.agents)
    arms_xy = [(a.base[0], a.base[1]) for a in spec.agents.values()]
    for a in spec.agents.values():
        assert math.hypot(a.base[0], a.base[1]) == pytest.approx(ARM_RADIUS, abs=1e-3)
        assert a.reach == 0.85
        assert _dist(a.start, a.base, a.start[2] - a.base[2]) < a.reach
    reach = 0.85
    for name, o in spec.objects.items():
        # every corner of the block's range, approached from above, is reached by some arm
        ok = any(all(_dist(c, b, BLOCK / 2 + CLEARANCE) < reach for c in _corners(o.position))
                 for b in arms_xy)
        assert ok, name
    for (n1, o1), (n2, o2) in itertools.combinations(spec.objects.items(), 2):
        # axis-aligned 5 cm cubes never overlap wherever the seed puts them: their ranges
        # are at least a block apart along x or along y
        gaps = [max(lo2 - hi1, lo1 - hi2) for (lo1, hi1), (lo2, hi2) in
                zip(_interval(o1.position), _interval(o2.position), strict=True)]
        assert max(gaps) >= BLOCK, (n1, n2)
    top = BLOCK / 2 + 2 * BLOCK + CLEARANCE
    for step in spec.plan:
        if step.action == "pick_place":
            spot = step.args[2]
            reached = sum(_dist(spot, b, top) < reach for b in arms_xy)
            assert reached >= min(2, arms), step.id
            for o in spec.objects.values():
                assert all(_dist(spot, c) > BLOCK for c in _corners(o.position))
    # one arm can do each block alone: it reaches the block and the block's tower (no task
    # that needs a hand-over the plan does not have)
    on = {p.args[1]: p.args[2] for p in spec.plan if p.action == "stack"}
    spot_of = {p.args[1]: p.args[2] for p in spec.plan if p.action == "pick_place"}
    for name, o in spec.objects.items():
        base = name
        while base in on:
            base = on[base]
        spot = spot_of[base]
        assert any(all(_dist(c, b, BLOCK / 2 + CLEARANCE) < reach for c in _corners(o.position))
                   and _dist(spot, b, top) < reach for b in arms_xy), name


@pytest.mark.parametrize(("blocks", "arms"), SIZES)
def test_layout_is_within_reach_and_free_of_overlaps(blocks: int, arms: int) -> None:
    _check_layout(stacking_spec(blocks, arms))


def test_every_size_the_family_accepts_has_a_sound_layout() -> None:
    accepted = 0
    for arms in range(1, 9):
        for blocks in range(1, 41):
            try:
                spec = stacking_spec(blocks, arms)
            except SpecError:
                continue
            _check_layout(spec)
            accepted += 1
    assert accepted > 150  # the sweep is not vacuous


@pytest.mark.parametrize(("blocks", "arms"), SIZES)
def test_generated_spec_round_trips_through_both_writers(blocks: int, arms: int) -> None:
    spec = stacking_spec(blocks, arms)
    again = parse_spec_text(to_yaml(spec), "family.yaml", "yaml")
    assert again.model_dump() == spec.model_dump()
    assert parse_spec_text(to_goc(spec), "family.goc", "goc").model_dump() == spec.model_dump()
    assert compile_spec(again).to_dict() == compile_spec(spec).to_dict()


def test_seed_ranges_off_gives_fixed_positions() -> None:
    fixed = stacking_spec(11, 4, seed_ranges=False)
    ranged = stacking_spec(11, 4)
    for name, o in fixed.objects.items():
        assert all(isinstance(c, float) for c in o.position)
        (xl, xh), (yl, yh) = ranged.objects[name].position[:2]
        assert xl < o.position[0] < xh and yl < o.position[1] < yh
    scenes = [compile_spec(ranged).sample_scene(seed) for seed in (0, 1)]
    assert scenes[0].objects[0].position[0] != scenes[1].objects[0].position[0]


def test_family_spec_takes_cli_style_parameters() -> None:
    assert isinstance(family_spec("stacking", {"blocks": 11, "arms": 4}), TaskSpec)
    assert family_spec("stacking", {"blocks": 11, "arms": 4}).model_dump() == \
        stacking_spec(11, 4).model_dump()
    assert family_spec("stacking").model_dump() == stacking_spec(3, 2).model_dump()
    assert family_spec("stacking", {"arms": 3}).agents.keys() == {"arm0", "arm1", "arm2"}
    assert "stacking" in FAMILIES


@pytest.mark.parametrize(("name", "params", "message"), [
    ("stack", {}, "unknown task family 'stack'"),
    ("stacking", {"boxes": 3}, "no parameter 'boxes'"),
    ("stacking", {"blocks": 0}, "'blocks' must be a whole number >= 1"),
    ("stacking", {"arms": -1}, "'arms' must be a whole number >= 1"),
    ("stacking", {"blocks": 10, "arms": 2}, "towers of 3 do not fit"),
    ("stacking", {"blocks": 500, "arms": 4}, "do not fit in front of 4 arms"),
])
def test_bad_family_parameters_are_spec_errors(name: str, params: dict, message: str) -> None:
    with pytest.raises(SpecError) as info:
        family_spec(name, params)
    assert message in info.value.first.message
