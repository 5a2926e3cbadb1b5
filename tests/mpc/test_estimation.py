"""The keypoint estimator: noise, dropout, occlusion of a held keypoint, outliers, real jumps."""

from __future__ import annotations

import numpy as np
import pytest

from gocmpc.ir.settings import EstimatorSettings
from gocmpc.mpc.estimation import KeypointEstimator

K = "red.center"


def test_free_keypoints_at_rest_are_kept_and_hold_through_dropout():
    est = KeypointEstimator()
    p = np.array([0.4, 0.1, 0.02])
    assert np.array_equal(est.update({K: p})[K], p)
    for _ in range(5):
        assert np.array_equal(est.update({K: p.copy()})[K], p)  # clean input: exactly kept
    q = p + [0.01, 0.0, 0.0]  # moved 1 cm on clean input: a move, taken as seen
    assert np.array_equal(est.update({K: q})[K], q)
    assert np.array_equal(est.update({})[K], q)  # a dropped frame keeps the estimate
    assert np.array_equal(est.update({K: np.array([np.nan, 0, 0])})[K], q)  # so does NaN
    taken = KeypointEstimator(EstimatorSettings(free_gain=1.0))
    for z in (p, q, p):
        assert np.array_equal(taken.update({K: z})[K], z)  # free_gain 1: taken as seen


def test_a_clean_moving_keypoint_is_followed():
    for step in (0.01, 0.001):  # 20 cm/s and 2 cm/s at 20 Hz
        est = KeypointEstimator()
        p = np.array([0.4, 0.1, 0.02])
        lag = []
        for i in range(60):
            z = p + [step * i, 0.0, 0.0]
            lag.append(np.linalg.norm(est.update({K: z})[K] - z))
        assert max(lag) < 0.003, (step, max(lag))


def test_noise_on_a_free_keypoint_at_rest_averages_out():
    rng = np.random.default_rng(1)
    est = KeypointEstimator()
    p = np.array([0.4, 0.1, 0.02])
    err = []
    for _ in range(400):
        err.append(np.linalg.norm(est.update({K: p + rng.normal(0.0, 0.01, 3)})[K] - p))
    raw = np.linalg.norm(rng.normal(0.0, 0.01, (400, 3)), axis=1)
    assert np.mean(err[20:]) < 0.35 * raw.mean()  # 17 mm of raw error is about 5 mm
    assert max(err[20:]) < 0.7 * raw.max()


def test_a_noisy_keypoint_that_is_pushed_is_followed():
    rng = np.random.default_rng(2)
    est = KeypointEstimator()
    p = np.array([0.4, 0.1, 0.02])
    for _ in range(40):
        est.update({K: p + rng.normal(0.0, 0.01, 3)})
    q = p + [0.04, 0.0, 0.0]  # pushed 4 cm: inside the gate, so no jump
    err = [np.linalg.norm(est.update({K: q + rng.normal(0.0, 0.01, 3)})[K] - q)
           for _ in range(40)]
    assert np.mean(err[-10:]) < 0.008  # caught up within 1.5 s


def test_a_lone_outlier_is_ignored_and_a_real_jump_is_followed():
    est = KeypointEstimator(EstimatorSettings(gate=0.05, confirm=3))
    p = np.array([0.4, 0.1, 0.02])
    est.update({K: p})
    spike = p + [0.3, 0.0, 0.0]
    assert np.array_equal(est.update({K: spike})[K], p)  # a mis-detection
    assert np.array_equal(est.update({K: p})[K], p)
    moved = p + [0.0, 0.08, 0.0]  # knocked 8 cm aside: three agreeing frames
    for expect in (p, p, moved):
        np.testing.assert_allclose(est.update({K: moved + 1e-4})[K], expect + (
            1e-4 if expect is moved else 0.0))
    assert est.rejected == 3 and est.jumps == 1


def test_a_held_keypoint_rides_the_tool_while_occluded():
    est = KeypointEstimator()
    tool = np.array([0.4, 0.0, 0.1])
    est.update({K: tool.copy()}, {K: tool})
    for _ in range(40):  # two seconds at 20 Hz, carried 1 cm per cycle, never seen
        tool = tool + [0.01, 0.0, 0.0]
        got = est.update({}, {K: tool})[K]
    np.testing.assert_allclose(got, tool)


def test_noise_on_a_held_keypoint_is_averaged_but_a_slip_shows():
    rng = np.random.default_rng(0)
    est = KeypointEstimator()
    tool = np.array([0.4, 0.0, 0.1])
    drift = []
    for _ in range(400):
        z = tool + rng.normal(0.0, 0.01, 3)  # 10 mm noise per axis
        drift.append(np.linalg.norm(est.update({K: z}, {K: tool})[K] - tool))
    raw = np.linalg.norm(rng.normal(0.0, 0.01, (400, 3)), axis=1)
    assert max(drift[10:]) < 0.03 <= raw.max()  # noise alone never reaches hold_tolerance
    assert np.mean(drift[10:]) < 0.4 * raw.mean()
    slip = tool + [0.0, 0.0, -0.04]  # 4 cm out of the fingers: inside the gate
    for _ in range(25):
        got = est.update({K: slip}, {K: tool})[K]
    assert np.linalg.norm(got - tool) > 0.035  # shown (almost) in full, the grasp re-opens


def test_settings_are_checked():
    for bad in ({"gate": 0.0}, {"confirm": 0}, {"held_gain": 0.0}, {"free_gain": 1.5}):
        with pytest.raises(ValueError):
            EstimatorSettings(**bad)


def test_held_keypoints_of_one_object_share_their_offset():
    """Rigid with the tool: ``rim - base`` keeps its grasp-time geometry under noise."""
    rng = np.random.default_rng(3)
    est = KeypointEstimator()
    tool = {"cup.rim": np.array([0.4, 0.0, 0.15]), "cup.base": np.array([0.4, 0.0, 0.05])}
    est.update(dict(tool), tool)
    tilt = []
    for _ in range(200):
        got = est.update({k: v + rng.normal(0.0, 0.01, 3) for k, v in tool.items()}, tool,
                         {k: "cup@left" for k in tool})
        axis = got["cup.rim"] - got["cup.base"]
        tilt.append(np.arccos(axis[2] / np.linalg.norm(axis)))
    assert max(tilt) < 1e-9  # the shared offset moves both alike
    alone = KeypointEstimator()  # the same noise on one keypoint: smoothed, not removed
    alone.update({"cup.rim": tool["cup.rim"]}, {"cup.rim": tool["cup.rim"]})
    off = [np.linalg.norm(alone.update({"cup.rim": tool["cup.rim"] + rng.normal(0.0, 0.01, 3)},
                                       {"cup.rim": tool["cup.rim"]})["cup.rim"]
                          - tool["cup.rim"]) for _ in range(50)]
    assert max(off) > 0.001


def test_a_held_keypoint_seen_out_of_the_hand_is_doubted_until_confirmed():
    est = KeypointEstimator(EstimatorSettings(confirm=3))
    tool = np.array([0.4, 0.0, 0.1])
    est.update({"red.center": tool}, held={"red.center": tool})
    assert est.doubted() == set()
    knocked = np.array([0.46, 0.06, 0.025])  # out of the hand, 10 cm away: beyond the gate
    out = est.update({"red.center": knocked}, held={"red.center": tool})
    assert np.allclose(out["red.center"], tool)  # still believed held ...
    assert est.doubted() == {"red.center"}  # ... but doubted
    est.update({"red.center": knocked}, held={"red.center": tool})
    assert est.doubted() == {"red.center"}
    out = est.update({"red.center": knocked}, held={"red.center": tool})
    assert np.allclose(out["red.center"], knocked) and est.doubted() == set()
