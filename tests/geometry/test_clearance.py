"""Scene-wide clearances between agents, objects and the table."""

from __future__ import annotations

import numpy as np
import pytest

from gocmpc.geometry.bodies import Capsules, UR5eBody, with_held
from gocmpc.geometry.clearance import (
    Box,
    object_box,
    obstacle_linearisation,
    pair_distances,
    pair_linearisation,
    pairwise_clearance,
    scene_clearance,
)
from gocmpc.geometry.distance import capsule_distance
from gocmpc.geometry.ur5e import pose_matrix
from gocmpc.ir.scene import AgentInfo, ObjectInfo

LEFT = AgentInfo("left", "ur5e", (0.0, -0.5, 0.0, 0.0, 0.0, 0.0), "pose", (0.4, -0.2, 0.2),
                 0.5, 1.0, 0.85)
RIGHT = AgentInfo("right", "ur5e", (0.0, 0.5, 0.0, 0.0, 0.0, 0.0), "pose", (0.4, 0.2, 0.2),
                  0.5, 1.0, 0.85)


def _arms_at(y_left: float, y_right: float, n: int = 1):
    left, right = UR5eBody(LEFT), UR5eBody(RIGHT)
    pl = np.tile([0.45, y_left, 0.2], (n, 1))
    pr = np.tile([0.45, y_right, 0.2], (n, 1))
    cl, _ = left.at_pose(pl, np.zeros((n, 3)))
    cr, _ = right.at_pose(pr, np.zeros((n, 3)))
    return {"left": cl, "right": cr}


def test_pairwise_clearance_is_the_minimum_over_all_capsule_pairs():
    bodies = _arms_at(-0.1, 0.1)
    c = pairwise_clearance(bodies)
    left, right = bodies["left"], bodies["right"]
    brute = min(float(capsule_distance(left.a[0, i], left.b[0, i], left.radius[i],
                                       right.a[0, j], right.b[0, j], right.radius[j]).distance)
                for i in range(len(left)) for j in range(len(right)))
    assert c.distance == pytest.approx(brute)
    assert c.first[0] == "left" and c.second[0] == "right"
    i, j = left.index(c.first[1]), right.index(c.second[1])
    assert pair_distances(left, right)[0, i, j] == pytest.approx(brute)
    # the grippers face each other 0.2 m apart: they (or their fingers) are the closest parts
    assert c.first[1] in ("gripper", "finger_left", "finger_right")


def test_arms_driven_into_each_other_overlap_and_apart_are_clear():
    apart = pairwise_clearance(_arms_at(-0.15, 0.15))
    touching = pairwise_clearance(_arms_at(-0.01, 0.01))
    assert apart.distance > 0.05
    assert touching.distance < 0
    assert "left/" in touching.describe() and "right/" in touching.describe()


def test_pairwise_clearance_over_configurations_reports_the_worst_one():
    left, right = UR5eBody(LEFT), UR5eBody(RIGHT)
    ys = np.linspace(-0.2, -0.02, 6)
    cl, _ = left.at_pose(np.c_[np.full(6, 0.45), ys, np.full(6, 0.2)], np.zeros((6, 3)))
    cr, _ = right.at_pose(np.tile([0.45, 0.2, 0.2], (6, 1)), np.zeros((6, 3)))
    c = pairwise_clearance({"left": cl, "right": cr})
    assert c.index == (5,)
    per = [pairwise_clearance({"left": _row(cl, k), "right": _row(cr, k)}).distance
           for k in range(6)]
    assert c.distance == pytest.approx(min(per))
    assert per == sorted(per, reverse=True)


def _row(caps: Capsules, k: int) -> Capsules:
    return Capsules(caps.a[k], caps.b[k], caps.radius, caps.names)


def test_held_objects_count_as_the_holders_body():
    bodies = _arms_at(-0.15, 0.15)
    without = pairwise_clearance(bodies).distance
    # the left arm holds a long bar sticking out towards the right arm along +y
    q_tool = UR5eBody(LEFT).at_pose(np.array([[0.45, -0.15, 0.2]]), np.zeros((1, 3)))[1]
    tool = UR5eBody(LEFT).tool_poses(q_tool)
    bar_in_tool = pose_matrix(np.array([0.0, -0.12, 0.0]), np.eye(3))  # tool y = world -y
    bodies["left"] = with_held(bodies["left"], tool, "box", (0.02, 0.3, 0.02), bar_in_tool,
                               "bar")
    c = pairwise_clearance(bodies)
    assert c.distance < without
    assert c.first == ("left", "held:bar")


def test_scene_clearance_against_boxes_and_table():
    bodies = _arms_at(-0.15, 0.15)
    block = ObjectInfo("red", "box", (0.05, 0.05, 0.05), (0.45, -0.15, 0.025), (0, 0, 0), {})
    box = object_box(block, np.array([0.45, -0.15, 0.025]), np.zeros(3))
    c = scene_clearance(bodies, [box], table_height=0.0)
    # the gripper's finger tips are 0.2 - 0.02 - capsule slack above the table, above the block
    assert c.second in (("red", ""), ("table", ""))
    assert 0.05 < c.distance < 0.2
    lowered = _arms_at(-0.15, 0.15)
    # open fingers straddle the block when centred over it ...
    lowered["left"], _ = UR5eBody(LEFT).at_pose(np.array([[0.45, -0.15, 0.06]]),
                                                np.zeros((1, 3)))
    assert scene_clearance(lowered, [box], table_height=None).distance > 0
    # ... but one comes down on it 5 cm to the side
    lowered["left"], _ = UR5eBody(LEFT).at_pose(np.array([[0.45, -0.10, 0.06]]),
                                                np.zeros((1, 3)))
    c = scene_clearance(lowered, [box], table_height=0.0)
    assert c.distance < 0 and c.first[0] == "left" and c.second == ("red", "")
    # exempting the object the left arm is grasping leaves the table as the closest
    c = scene_clearance(lowered, [box], table_height=0.0, exempt=[("left", "red")])
    assert c.second == ("table", "")
    # the mounted bases are not reported as touching the table
    assert scene_clearance(bodies, [], table_height=0.0).first[1] not in ("base", "shoulder")


def test_unknown_configuration_is_not_reported_safe():
    bodies = _arms_at(-0.15, 0.15)
    bodies["left"].a[0, 3] = np.nan
    assert np.isnan(pairwise_clearance(bodies).distance)
    assert np.isnan(scene_clearance(bodies, [Box("b", np.eye(4), np.full(3, 0.01))]).distance)


def _linearised_arms(dp_left=np.zeros(3), dp_right=np.zeros(3)):
    left, right = UR5eBody(LEFT), UR5eBody(RIGHT)
    ramp = np.linspace(0, 1, 5)[:, None]
    pl = np.array([0.45, -0.2, 0.22]) + ramp * [0.02, 0.1, 0.0] + dp_left
    pr = np.array([0.47, 0.2, 0.25]) - ramp * [0.0, 0.1, 0.02] + dp_right
    ang = ramp * [0.3, 0.0, 0.2]
    # the same seeds with and without the perturbation, so the same IK branch
    seeds = (left.kinematics.home_seed(pl[0] - dp_left),
             right.kinematics.home_seed(pr[0] - dp_right))
    return left.linearise(pl, ang, seeds[0]), right.linearise(pr, ang, seeds[1])


def test_pair_linearisation_gradients_match_finite_differences_through_ik():
    la, lb = _linearised_arms()
    lin = pair_linearisation(la, lb)
    assert lin.distance.shape == (5, len(la.capsules), len(lb.capsules))
    near = lin.distance < 0.3  # the pairs a QP would look at
    assert near.sum() > 20
    eps = 1e-6
    for axis in range(3):
        e = np.zeros(3)
        e[axis] = eps
        for which in ("left", "right"):
            kw_p = {f"dp_{which}": e}
            kw_m = {f"dp_{which}": -e}
            fd = (pair_linearisation(*_linearised_arms(**kw_p)).distance
                  - pair_linearisation(*_linearised_arms(**kw_m)).distance) / (2 * eps)
            grad = lin.grad_first if which == "left" else lin.grad_second
            np.testing.assert_allclose(grad[..., axis][near], fd[near], atol=2e-5)


def test_obstacle_linearisation_gradients_match_finite_differences():
    block = Box("red", pose_matrix(np.array([0.47, -0.1, 0.05]), np.eye(3)), np.full(3, 0.025))
    la, _ = _linearised_arms()
    lin = obstacle_linearisation(la, [block], table_height=0.0)
    assert lin.names == ("red", "table") and lin.distance.shape == (5, len(la.capsules), 2)
    base = la.capsules.index("base")
    assert np.isinf(lin.distance[:, base, 1]).all()
    finite = np.isfinite(lin.distance) & (lin.distance > 0)
    eps = 1e-6
    for axis in range(3):
        e = np.zeros(3)
        e[axis] = eps
        plus = obstacle_linearisation(_linearised_arms(dp_left=e)[0], [block]).distance
        minus = obstacle_linearisation(_linearised_arms(dp_left=-e)[0], [block]).distance
        np.testing.assert_allclose(lin.grad[..., axis][finite],
                                   (plus[finite] - minus[finite]) / (2 * eps), atol=2e-5)
