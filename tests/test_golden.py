"""Golden tests: the paper specs compile to the GoCs stored in tests/golden/*.json.

Each spec is compiled from both its ``.yaml`` and its ``.goc`` twin, and both must give the
stored ``Goc.to_dict()``. Regenerate with ``pytest tests/test_golden.py --update-golden``
(then read the diff). The explicit assertions below state the key facts of each graph in
words, so a golden-file change that breaks one of them is caught even if someone updates
the goldens without looking.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gocmpc.ir.compile import compile_spec
from gocmpc.ir.expr import AgentRef, KeypointPos, evaluate
from gocmpc.ir.goc import Goc
from gocmpc.spec.loader import load_spec

ROOT = Path(__file__).parent.parent
SPECS = ROOT / "specs"
GOLDEN = Path(__file__).parent / "golden"
TASKS = ["block_stacking", "pick_and_pour", "cloth_folding"]


def _compile(task: str, suffix: str) -> Goc:
    path = SPECS / f"{task}{suffix}"
    return compile_spec(load_spec(path), sources={str(path): path.read_text()})


@pytest.fixture(scope="module", params=TASKS)
def task(request: pytest.FixtureRequest) -> str:
    return request.param


@pytest.mark.parametrize("suffix", [".yaml", ".goc"])
def test_spec_compiles_to_the_golden_goc(task: str, suffix: str, update_golden: bool) -> None:
    actual = _compile(task, suffix).to_dict()
    golden = GOLDEN / f"{task}.json"
    if update_golden:  # always from the YAML, so the .goc twin is still checked against it
        golden.write_text(json.dumps(_compile(task, ".yaml").to_dict(), indent=2) + "\n")
    assert golden.exists(), f"no golden file {golden}; run pytest --update-golden"
    assert actual == json.loads(golden.read_text())


def test_yaml_and_goc_twins_compile_to_the_same_goc(task: str) -> None:
    a, b = _compile(task, ".yaml"), _compile(task, ".goc")
    assert a.to_dict() == b.to_dict()
    assert a.structure_hash() == b.structure_hash()


# ------------------------------------------------------------------ block stacking

@pytest.fixture(scope="module")
def stacking() -> Goc:
    return _compile("block_stacking", ".yaml")


def test_block_stacking_has_five_stages_per_block(stacking: Goc) -> None:
    assert len(stacking.nodes) == 15
    assert {stacking.node(n).step for n in stacking.nodes} == {
        "blue_to_spot", "red_on_blue", "green_on_red"}
    assert not any(stacking.node(n).synchronised for n in stacking.nodes)


def test_block_stacking_every_block_is_an_open_assignment(stacking: Goc) -> None:
    assert [(s.id, s.steps, s.eligible) for s in stacking.subtasks] == [
        ("?b", ("blue_to_spot",), ("left", "right")),
        ("?r", ("red_on_blue",), ("left", "right")),
        ("?g", ("green_on_red",), ("left", "right")),
    ]
    assert stacking.distinct == ()  # one arm may move every block


def test_block_stacking_red_is_carried_by_its_subtask_agent(stacking: Goc) -> None:
    moves = stacking.edge_motion("red_on_blue.grasp", "red_on_blue.carry")
    assert moves == {"red.center": AgentRef("?r", slot=True)}
    # blue is already placed on the way to red's carry (the order edge guarantees it)
    assert stacking.keypoint_states["red_on_blue.carry"]["blue.center"].kind == "placed"


def test_block_stacking_orders_towers_with_order_edges(stacking: Goc) -> None:
    order = sorted((a, b) for a, b in stacking.graph.edges
                   if stacking.edge(a, b).kind == "order")
    assert order == [("blue_to_spot.retreat", "red_on_blue.carry"),
                     ("red_on_blue.retreat", "green_on_red.carry")]
    # order edges only sequence: their target's path constraints live on the stage edge
    assert all(stacking.edge(a, b).path == () for a, b in order)
    assert stacking.edge("red_on_blue.grasp", "red_on_blue.carry").path


def test_block_stacking_picks_may_run_in_parallel(stacking: Goc) -> None:
    starts = sorted(n for n in stacking.graph.nodes if stacking.graph.in_degree(n) == 0)
    assert starts == ["blue_to_spot.approach", "green_on_red.approach", "red_on_blue.approach"]


# ------------------------------------------------------------------ pick and pour

@pytest.fixture(scope="module")
def pouring() -> Goc:
    return _compile("pick_and_pour", ".yaml")


def test_pick_and_pour_has_a_fetcher_and_a_pourer(pouring: Goc) -> None:
    assert len(pouring.nodes) == 13
    assert pouring.distinct == ()  # one arm may do both if it reaches both cups
    assert {s.id: s.steps for s in pouring.subtasks} == {
        "?a": ("fetch_cup", "pour", "set_cup"),
        "?b": ("fetch_target",),
    }
    assert all(s.eligible == ("left", "right") for s in pouring.subtasks)


def test_pick_and_pour_pours_once_the_target_stands_and_its_arm_is_clear(pouring: Goc) -> None:
    assert not [n for n in pouring.nodes if pouring.node(n).synchronised]
    after = sorted((a, b) for a, b in pouring.graph.edges if pouring.edge(a, b).kind == "after")
    assert after == [("fetch_cup.grasp", "pour.meet"), ("fetch_target.retreat", "pour.meet"),
                     ("pour.upright", "set_cup.carry")]


def test_pick_and_pour_each_cup_stays_with_one_arm(pouring: Goc) -> None:
    assert [(m.agents, m.grasp, m.release) for m in pouring.manipulations] == [
        ((AgentRef("?a", slot=True),), "fetch_cup.grasp", "set_cup.put"),
        ((AgentRef("?b", slot=True),), "fetch_target.grasp", "fetch_target.put"),
    ]
    assert set(pouring.manipulations[0].keypoints) == {"cup.base", "cup.center", "cup.rim"}


def _broken_at(goc: Goc, node: str, keypoints: dict[str, np.ndarray]) -> list[str]:
    """Labels of ``node``'s waypoint relations that ``keypoints`` (and a tool at roll, pitch,
    yaw 0) break, within no tolerance beyond their own."""
    def lookup(sym):
        return keypoints[sym.key] if isinstance(sym, KeypointPos) else 0.0
    out = []
    for c in goc.node(node).waypoint:
        r = np.atleast_1d(np.asarray(evaluate(c.residual, lookup), float))
        if (r.max() > 1e-9) if c.kind == "le" else (np.abs(r).max() > c.tol + 1e-9):
            out.append(c.label)
    return out


@pytest.mark.parametrize("stage, angle, up", [("pour.meet", 1.2, 0.09),
                                               ("pour.tip", 1.85, 0.07)])
def test_pick_and_pour_tips_toward_x_not_its_mirror_image(pouring: Goc, stage: str,
                                                          angle: float, up: float) -> None:
    # The spout where the stage wants it, the cup's axis `angle` from vertical: leaning
    # toward +x (the pour the offset is measured along) or its mirror image toward -x.
    # tilt() and offset() accept both; the mirror image poured 0 of 30 particles at 10 mm
    # of tracker noise (docs/robustness.md), so the stage must refuse it.
    rim_t = np.array([0.36, 0.03, 0.10])
    spout = rim_t + np.array([-0.015, 0.0, up])
    broken = {}
    for side in (1.0, -1.0):
        axis = 0.1 * np.array([side * np.sin(angle), 0.0, np.cos(angle)])  # rim - base
        rim = spout - 0.33 * axis
        broken[side] = _broken_at(pouring, stage, {
            "cup.rim": rim, "cup.base": rim - axis, "cup.center": rim - axis / 2,
            "target.rim": rim_t, "target.base": rim_t - [0, 0, 0.1],
            "target.center": rim_t - [0, 0, 0.05]})
    assert broken[1.0] == []
    assert broken[-1.0] == ["dot(cup.rim - cup.base, [1, 0, 0]) >= 0.05"]


# ------------------------------------------------------------------ cloth folding

@pytest.fixture(scope="module")
def folding() -> Goc:
    return _compile("cloth_folding", ".yaml")


def test_cloth_folding_is_one_synchronised_fold(folding: Goc) -> None:
    assert folding.nodes == ["fold.grasp", "fold.lift", "fold.lay"]
    assert all(folding.node(n).synchronised for n in folding.nodes)
    assert folding.distinct == (("?a", "?b"),)
    assert [s.id for s in folding.subtasks] == ["?a", "?b"]


def test_cloth_folding_moves_corners_not_the_cloth(folding: Goc) -> None:
    assert folding.edge_motion("fold.lift", "fold.lay") == {
        "cloth.c1": AgentRef("?a", slot=True), "cloth.c2": AgentRef("?b", slot=True)}
    lay = folding.keypoint_states["fold.lay"]
    assert lay["cloth.c3"].kind == "initial" and lay["cloth.c4"].kind == "initial"
