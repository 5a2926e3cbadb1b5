"""The collision model's rows: the broad phase leaves out only pairs beyond the band, held
objects move with the tool, standing objects follow their keypoints."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gocmpc.geometry.distance import capsule_distance
from gocmpc.geometry.ur5e import rotation_matrices
from gocmpc.ir.compile import compile_spec
from gocmpc.mpc.controller import Controller
from gocmpc.spec.loader import load_spec

SPECS = Path(__file__).resolve().parents[2] / "specs"


@pytest.fixture(scope="module")
def model():
    ctl = Controller(compile_spec(load_spec(SPECS / "pick_and_pour.yaml")))
    return ctl.collisions


def _plan(rng, h=5):
    """Two tool paths (2, h, 6) over the table, the arms' tools 5-40 cm apart."""
    left = np.array([0.35, -0.1, 0.2]) + rng.uniform(-0.05, 0.05, 3)
    right = left + np.array([0.0, rng.uniform(0.05, 0.4), rng.uniform(-0.05, 0.05)])
    steps = np.linspace(0.0, 1.0, h)[:, None] * rng.uniform(-0.03, 0.03, 3)
    plan = np.zeros((2, h, 6))
    plan[0, :, :3], plan[1, :, :3] = left + steps, right - steps
    return plan


def _bodies(model, plan, held_local=None):
    held = [("cup", held_local)] if held_local is not None else []
    return model.samples_all([("left", plan[0, :, :3], plan[0, :, 3:], None, held),
                              ("right", plan[1, :, :3], plan[1, :, 3:], None, [])])


@pytest.mark.parametrize("seed", range(12))
def test_every_capsule_pair_within_the_band_gets_its_row(model, seed):
    rng = np.random.default_rng(seed)
    plan = _plan(rng)
    bodies = _bodies(model, plan, np.zeros(3))
    rows, report = model.rows(plan, bodies, [], set(), np.array([True, True]), scene=False)
    a, b = bodies
    d = capsule_distance(a.a[:, :, None], a.b[:, :, None], a.radius[:, None],
                         b.a[:, None], b.b[:, None], b.radius[None]).distance  # brute force
    limit = model.settings.margin + model.settings.band
    want = int(np.count_nonzero(np.any(d < limit, axis=0)))
    assert len(rows.agent_i) == min(want, model.settings.max_rows)
    # where the pair is near, the reported clearance is the exact smallest distance
    if d[0].min() < limit:
        assert report.pairs[(0, 1)] == pytest.approx(d[0].min(), abs=1e-12)
    else:
        assert report.pairs[(0, 1)] <= d[0].min() + 1e-12


def test_a_held_cup_turns_with_the_tool(model):
    plan = np.zeros((2, 1, 6))
    plan[0, 0, :3], plan[1, 0, :3] = [0.35, -0.2, 0.25], [0.35, 0.3, 0.25]
    upright = _bodies(model, plan, np.zeros(3))[0]
    tipped_plan = plan.copy()
    tipped_plan[0, 0, 4] = 1.85
    tipped = _bodies(model, tipped_plan, np.zeros(3))[0]
    cup = np.array([o == "cup" for o in upright.owner])
    assert cup.sum() == 18  # the cage: 8 wall lines, 8 rim segments, 2 across the bottom
    rot = rotation_matrices(np.array([0.0, 1.85, 0.0]))
    centre = plan[0, 0, :3]
    for ends in ("a", "b"):
        got = getattr(tipped, ends)[0, cup]
        want = centre + (getattr(upright, ends)[0, cup] - centre) @ rot.T
        np.testing.assert_allclose(got, want, atol=1e-12)


def test_standing_objects_follow_their_keypoints(model):
    keypoints = {"target.base": np.array([0.4, 0.0, 0.0]),
                 "target.center": np.array([0.4, 0.0, 0.05]),
                 "target.rim": np.array([0.4, 0.0, 0.10])}
    first = model.obstacles(keypoints, carried=set())
    assert {ob.name for ob in first} == {"target"}
    moved = {k: v + [0.0, 0.1, 0.0] for k, v in keypoints.items()}
    second = model.obstacles(moved, carried=set())
    for x, y in zip(first, second, strict=True):
        np.testing.assert_allclose(y.a - x.a, [0.0, 0.1, 0.0], atol=1e-12)
    assert model.obstacles(moved, carried={"target"}) == []


def test_a_pose_from_collinear_keypoints_does_not_spin_about_their_line():
    """A cup's rim and base fix its axis, not its turn about it: the pose takes the shortest
    turn (identity's about the axis), the same under tracker noise every cycle, where Kabsch
    left that turn to the SVD of a rank-one matrix and a standing cup's cage spun."""
    from gocmpc.ir.scene import ObjectInfo
    from gocmpc.problem.collision import object_pose
    from gocmpc.rotation import shortest_turn

    cup = ObjectInfo("cup", "cup", (0.04, 0.1), (0.4, 0.0, 0.05), (0.0, 0.0, 0.0),
                     {"base": (0.0, 0.0, -0.05), "rim": (0.0, 0.0, 0.05)})
    rng = np.random.default_rng(3)
    centre = np.array([0.4, 0.0, 0.05])
    for _ in range(20):
        noise = rng.normal(0.0, 2e-4, (2, 3))
        seen = {"cup.base": centre + [0, 0, -0.05] + noise[0],
                "cup.rim": centre + [0, 0, 0.05] + noise[1]}
        _, rot = object_pose(cup, seen)
        assert np.allclose(rot, np.eye(3), atol=2e-2)  # 0.2 mm of noise tilts a few mrad
        assert abs(rot[0, 1]) < 1e-4 and abs(rot[1, 0]) < 1e-4  # and turns it about z not at all
    tilted = {"cup.base": centre - [0.05, 0, 0], "cup.rim": centre + [0.05, 0, 0]}
    found, rot = object_pose(cup, tilted)
    np.testing.assert_allclose(rot, shortest_turn(np.array([0, 0, 1.0]), np.array([1.0, 0, 0])))
    np.testing.assert_allclose(found, centre, atol=1e-12)


def _spread_plan(seed: int, h: int = 5) -> np.ndarray:
    """Two tool paths (2, h, 6) from touching to 1.5 m apart (then out of reach: the
    gripper alone stands for the arm), turned tools."""
    rng = np.random.default_rng(100 + seed)
    plan = np.zeros((2, h, 6))
    left = np.array([0.35, -0.3, 0.2]) + rng.uniform(-0.15, 0.15, 3)
    right = left + np.array([rng.uniform(-0.2, 0.2), rng.uniform(0.0, 1.5),
                             rng.uniform(-0.1, 0.2)])
    steps = np.linspace(0.0, 1.0, h)[:, None] * rng.uniform(-0.1, 0.1, 3)
    plan[0, :, :3], plan[1, :, :3] = left + steps, right - steps
    plan[:, :, 3:] = rng.uniform(-0.3, 0.3, (2, 1, 3))
    return plan


@pytest.mark.parametrize("seed", range(24))
def test_bodies_skipped_as_far_apart_are_beyond_the_band_and_change_no_row(model, seed,
                                                                         monkeypatch):
    # the whole-body bound (collision._hull_gap) may leave a pair out only if brute force
    # finds every capsule pair at every step beyond margin + band; the rows are the ones
    # made without it, bit for bit
    from gocmpc.problem import collision

    plan = _spread_plan(seed)
    bodies = _bodies(model, plan, np.zeros(3) if seed % 2 else None)
    skipped = []
    real = collision._hull_gap

    def spy(one, two):
        gap = real(one, two)
        skipped.append(gap > model.settings.margin + model.settings.band)
        return gap

    monkeypatch.setattr(collision, "_hull_gap", spy)
    rows, report = model.rows(plan, bodies, [], set(), np.array([True, True]), scene=False)
    monkeypatch.setattr(collision, "_hull_gap", lambda one, two: -np.inf)
    want, want_report = model.rows(plan, bodies, [], set(), np.array([True, True]),
                                   scene=False)
    for f in ("agent_i", "agent_j", "coef_i", "coef_j", "lower"):
        assert np.array_equal(getattr(rows, f), getattr(want, f))
    a, b = bodies
    d = capsule_distance(a.a[:, :, None], a.b[:, :, None], a.radius[:, None],
                         b.a[:, None], b.b[:, None], b.radius[None]).distance
    limit = model.settings.margin + model.settings.band
    assert skipped == [bool(skipped[0])]
    if skipped[0]:
        assert d.min() > limit
        assert limit < report.pairs[(0, 1)] <= want_report.pairs[(0, 1)] <= d[0].min() + 1e-12
    else:
        assert report.pairs == want_report.pairs


def test_the_whole_body_bound_skips_far_pairs_and_keeps_near_ones(model):
    # of the configurations above, both kinds occur (else the test above proves nothing)
    from gocmpc.problem import collision

    outcomes = set()
    for seed in range(24):
        plan = _spread_plan(seed)
        a, b = _bodies(model, plan)
        gap = collision._hull_gap(collision._enclosing(*collision._swept_spheres(a.a, a.b, a.radius)),
                                  collision._enclosing(*collision._swept_spheres(b.a, b.b, b.radius)))
        outcomes.add(bool(gap > model.settings.margin + model.settings.band))
    assert outcomes == {True, False}
