"""A grasp next to a neighbouring block: an arm that turns its wrist (``dof: xyz_yaw``) grasps
turned by 90 degrees when the fingers at yaw 0 would land in the neighbour, and an arm that
cannot turn stops pushing instead of shoving both blocks across the table (issue 10,
disturbed block stacking seed 0: a knocked block came to rest flush against the tower)."""

from __future__ import annotations

import numpy as np
import pytest

from gocmpc.backends.kinematic import KinematicWorld
from gocmpc.ir.compile import compile_spec
from gocmpc.ir.settings import GraspSettings
from gocmpc.mpc.controller import Controller
from gocmpc.mpc.runner import run_episode
from gocmpc.spec.loader import parse_spec_text

#: red with blue beside it along y, the fingers' closing axis at yaw 0, ``gap`` m between
#: their faces (5 cm blocks)
FLUSH = """
task: flush_pick
agents:
  left: {{kind: ur5e, base: [0.0, -0.5, 0.0], dof: {dof}, start: [0.30, -0.35, 0.30]}}
objects:
  red:  {{shape: box, size: [0.05, 0.05, 0.05], position: [0.35, -0.10, 0.025]}}
  blue: {{shape: box, size: [0.05, 0.05, 0.05], position: [0.35, {blue_y}, 0.025]}}
plan:
  - {{id: move_red, action: pick_place, args: [left, red, [0.45, -0.25, 0.025]]}}
success:
  - near(red.center, [0.45, -0.25, 0.025], 0.02)
  - near(blue.center, [0.35, {blue_y}, 0.025], 0.01)
"""


def _goc(dof: str = "xyz_yaw", gap: float = 0.01):
    text = FLUSH.format(dof=dof, blue_y=round(-0.10 + 0.05 + gap, 4))
    return compile_spec(parse_spec_text(text, "flush.yaml", "yaml"))


def _first_plan(goc):
    c = Controller(goc)
    c.step(KinematicWorld().start(goc.sample_scene(0)))
    return c


def test_fingers_at_yaw_zero_land_in_a_flush_neighbour_and_clear_it_turned():
    c = _first_plan(_goc())
    model = c.collisions
    blue = model.obstacles(c.keypoints, {"red"})
    blue = [ob for ob in blue if ob.name == "blue"]
    angles = np.zeros((2, 3))
    angles[1, 2] = np.pi / 2
    clear = model.gripper_clearance("left", c.keypoints["red.center"], angles, blue)
    assert clear[0] < 0.0  # a finger inside blue's capsule
    assert clear[1] > GraspSettings().clearance


@pytest.mark.parametrize("gap, yaw", [(0.01, np.pi / 2), (0.10, 0.0)])
def test_the_grasp_turns_only_when_a_neighbour_is_in_the_fingers_way(gap, yaw):
    c = _first_plan(_goc(gap=gap))
    grasp = c._last_wp.waypoints[("move_red.grasp", "left")]
    assert grasp[3] == pytest.approx(yaw, abs=1e-6)  # the yaw, pinned by the bounds
    assert np.allclose(grasp[:3], c.keypoints["red.center"], atol=2e-3)


def test_a_turned_grasp_is_pinned_and_an_unturned_one_stays_at_zero():
    c = _first_plan(_goc())
    wp = c.waypoints
    prob = next(iter(wp._problems.values()))
    k = prob.grasp_yaw_vars[("move_red.grasp", "left")]
    remaining = frozenset(c.remaining)
    x = np.zeros(prob.n_x)
    lbx, ubx, _, _ = prob.bounds(remaining, x)
    assert lbx[k] == ubx[k] == 0.0
    lbx, ubx, _, _ = prob.bounds(remaining, x, grasp_yaw={"move_red.grasp": 1.2})
    assert lbx[k] == ubx[k] == 1.2
    assert np.array_equal(np.delete(lbx, k), np.delete(prob.bounds(remaining, x)[0], k))


@pytest.mark.slow
def test_an_arm_that_turns_picks_a_block_flush_against_another():
    r = run_episode(_goc(gap=0.0), KinematicWorld(), seed=0, time_limit=20)
    assert r.success, r.reason  # blue did not move (the success test) and red is placed


@pytest.mark.slow
def test_an_arm_that_cannot_turn_does_not_get_there():
    r = run_episode(_goc("xyz", gap=0.0), KinematicWorld(), seed=0, time_limit=20)
    assert not r.success
    assert "move_red.grasp" in r.reason


@pytest.mark.slow
@pytest.mark.parametrize("dof", ["xyz", "xyz_yaw"])
def test_pybullet_an_open_gripper_does_not_shove_a_block_along(dof):
    from gocmpc.backends.pybullet.backend import PyBulletBackend

    seen = {}

    def last(obs, _):
        seen["keypoints"] = obs.keypoints

    r = run_episode(_goc(dof, gap=0.013), PyBulletBackend(seed=0), seed=0, time_limit=30,
                    on_cycle=last)
    kp = seen["keypoints"]
    if dof == "xyz_yaw":
        assert r.success, r.reason
        assert r.collisions.contacts == 0
        assert not [e for e in r.events if e.kind == "push"]
        return
    # yaw-locked fingers cannot straddle red: the arm backs off (once or twice) and stops
    # there, with the push guard's "stopping" or the stall diagnosis naming the grasp and the
    # finger held off blue; without the guard it pushed red 34 cm along y
    assert not r.success
    pushes = [e for e in r.events if e.kind == "push"]
    assert 1 <= len(pushes) <= 2
    assert "stopping" in pushes[-1].detail or (
        "move_red.grasp" in r.reason and "finger" in r.reason and "from blue" in r.reason)
    assert abs(kp["red.center"][1] - (-0.10)) < 0.05
    assert abs(kp["blue.center"][1] - (-0.037)) < 0.04


def _touching_step(c, obs, time, tool, red):
    """One cycle with the tool at ``tool`` and red's centre at ``red`` (3,)."""
    import dataclasses

    from gocmpc.mpc.interface import Observation

    agents = {"left": dataclasses.replace(obs.agents["left"], position=np.asarray(tool))}
    keypoints = {**obs.keypoints, "red.center": np.asarray(red)}
    return c.step(Observation(time, agents, keypoints))


@pytest.mark.parametrize("with_tool", [True, False])
def test_a_target_that_moves_with_the_touching_tool_is_a_push(with_tool):
    goc = _goc("xyz", gap=0.013)
    obs = KinematicWorld().start(goc.sample_scene(0))
    c = Controller(goc)
    c.step(obs)
    c.remaining.discard("move_red.approach")  # the arm came down from its approach
    red = np.asarray(obs.keypoints["red.center"], float)
    tool = red + [0.0, 0.04, 0.02]  # off-centre: the -y finger is on red
    _touching_step(c, obs, 0.05, tool, red)
    shift = np.array([0.0, 0.015, 0.0])
    r = _touching_step(c, obs, 0.10, tool + shift if with_tool else tool, red + shift)
    pushes = [e for e in r.events if e.kind == "push"]
    if with_tool:  # backs off: the approach is to do again
        assert len(pushes) == 1 and pushes[0].node == "move_red.grasp"
        assert "move_red.approach" in c.remaining
    else:  # red moved on its own (a disturbance): not a push
        assert not pushes
        assert "move_red.approach" not in c.remaining


#: blue resting 3 mm off the end of a 1 cm tray, where trial 13's t6 knock left it: at yaw 0
#: the fingers close along y, so the open finger_left (6.8 cm from the TCP) comes down over
#: the tray, and the grasp's tolerance has it 1.5 cm above the top face at most
BESIDE_TRAY = """
task: pick_beside_tray
agents:
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}
objects:
  tray: {shape: box, size: [0.14, 0.36, 0.01], position: [0.52, 0.0, 0.005], fixed: true}
  blue: {shape: box, size: [0.05, 0.05, 0.05], position: [0.48, 0.208, 0.025]}
plan:
  - {id: lift, action: pick, args: [right, blue]}
"""


def test_fingers_come_down_over_a_thin_tray_to_grasp_a_block_beside_it():
    # the tray's grid of 4 capsules reached 1.4 cm above its top face: collision avoidance
    # held finger_left 7 mm above the grasp's tolerance and the run stalled (83 cycles);
    # its strips reach 1.5 mm and the grasp completes in 30 cycles
    goc = compile_spec(parse_spec_text(BESIDE_TRAY, "beside_tray.yaml", "yaml"))
    r = run_episode(goc, KinematicWorld(), seed=0, time_limit=4.0)
    assert r.success, r.reason
    assert r.cycles <= 40
    assert [e.node for e in r.events if e.kind == "complete"] == ["lift.approach", "lift.grasp"]


#: blue standing on a board 40 x 60 cm and 2 cm thick (32 strips, the most a thin box gets)
ON_BOARD = """
task: pick_on_board
agents:
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}
objects:
  board: {shape: box, size: [0.40, 0.60, 0.02], position: [0.50, 0.0, 0.01], fixed: true}
  blue: {shape: box, size: [0.05, 0.05, 0.05], position: [0.40, 0.15, 0.045]}
plan:
  - {id: lift, action: pick, args: [right, blue]}
"""


def test_fingers_straddle_a_block_standing_on_a_board():
    # the board's grid of 10 capsules reached 1.45 cm above its top face; the fingers'
    # capsules, 2.75 cm under the TCP, come to 1.75 cm above it at the grasp's tolerance, and
    # keep close_margin (5 mm) from it: the run stalled (77 cycles)
    goc = compile_spec(parse_spec_text(ON_BOARD, "on_board.yaml", "yaml"))
    r = run_episode(goc, KinematicWorld(), seed=0, time_limit=4.0)
    assert r.success, r.reason
    assert r.cycles <= 40


#: a brick lying 2.3 cm off the edge of a fixed 1 cm plate, where trial 14's tri_gather knock
#: left it: at yaw 0 the open finger_left (6.2-7.4 cm from the TCP) comes down over the plate,
#: and the grasp's tolerance has the TCP at most 4 cm high (brick centre 2 cm + 2 cm)
BESIDE_PLATE = """
task: pick_beside_plate
agents:
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}
objects:
  plate: {shape: box, size: [0.30, 0.30, 0.01], position: [0.50, 0.0, 0.005], fixed: true}
  brick: {shape: box, size: [0.10, 0.05, 0.04], position: [0.45, 0.198, 0.02]}
plan:
  - {id: lift, action: pick, args: [right, brick]}
"""


def test_fingers_come_down_over_a_plate_to_grasp_a_brick_beside_it():
    # one capsule round each finger reached 7.2 mm past its tip: with close_margin it held
    # the TCP 3.6 mm above the grasp's tolerance and the run stalled (73 cycles); the tip's
    # strips reach 0.7 mm past it and the grasp completes in about 30 cycles
    goc = compile_spec(parse_spec_text(BESIDE_PLATE, "beside_plate.yaml", "yaml"))
    r = run_episode(goc, KinematicWorld(), seed=0, time_limit=4.0)
    assert r.success, r.reason
    assert r.cycles <= 40
    assert [e.node for e in r.events if e.kind == "complete"] == ["lift.approach", "lift.grasp"]
