"""The kinematic world sees collisions on the capsule body model (gocmpc/backends/kinematic/contacts.py):
clearance and penetration between agents, what they hold, and the objects, with the planned
grasp contact left out, and every run's figures in its summary."""

from __future__ import annotations

import numpy as np
import pytest

from gocmpc.backends.kinematic import KinematicWorld
from gocmpc.ir.compile import compile_spec
from gocmpc.ir.scene import AgentInfo, ObjectInfo, Scene, SceneObject
from gocmpc.mpc.interface import AgentCommand, CollisionSummary
from gocmpc.mpc.runner import run_episode
from gocmpc.spec.loader import parse_spec_text


def two_agents(kind: str, objects=()) -> Scene:
    return Scene((AgentInfo("left", kind, (0.0, -0.5, 0.0), "xyz", (0.30, -0.35, 0.30), 0.5,
                            2.0, 0.85),
                  AgentInfo("right", kind, (0.0, 0.5, 0.0), "xyz", (0.30, 0.35, 0.30), 0.5,
                            2.0, 0.85)), tuple(objects), 0)


def block(name: str, pos) -> SceneObject:
    info = ObjectInfo(name, "box", (0.05, 0.05, 0.05), pos, (0.0, 0.0, 0.0),
                      {"center": (0.0, 0.0, 0.0)})
    return SceneObject(info, np.array(pos, dtype=float), np.zeros(3))


def go(world: KinematicWorld, targets: dict, duration: float = 1.0, gripper=None):
    """Straight lines to ``targets`` over ``duration``; the observation every 0.05 s."""
    obs = world.observe()
    commands = {}
    for name, end in targets.items():
        start = obs.agents[name].position
        n = int(round(duration / 0.05))
        s = (np.arange(1, n + 1) / n)[:, None]
        commands[name] = AgentCommand(start + (np.asarray(end) - start) * s,
                                      np.zeros((n, 3)), np.zeros((n, 3)), 0.05,
                                      gripper.get(name) if gripper else None)
    world.command(commands)
    out = []
    for _ in range(int(round(duration / 0.05)) + 2):
        world.advance(0.05)
        out.append(world.observe())
    return out


@pytest.mark.parametrize("kind", ["point", "ur5e"])
def test_agents_driven_into_each_other_report_clearance_then_penetration(kind):
    world = KinematicWorld()
    first = world.start(two_agents(kind))
    assert first.collisions.contacts == ()
    assert first.collisions.min_clearance > 0.3
    if kind == "ur5e":  # the world's own IK gives the joints the body model needs
        assert first.agents["left"].joints.shape == (6,)
    observations = go(world, {"left": (0.32, 0.0, 0.2), "right": (0.32, 0.0, 0.2)})
    summary = CollisionSummary.of(o.collisions for o in observations)
    assert summary.contacts > 0
    assert summary.max_penetration > 0.05  # the tool points coincide: deep inside
    assert summary.min_clearance == pytest.approx(-summary.max_penetration)
    a, _, b = summary.deepest.partition(" vs ")
    assert a.startswith("left.") and b.startswith("right.")


def test_held_block_moves_with_the_tool_and_its_grasp_is_not_a_contact():
    world = KinematicWorld()
    world.start(two_agents("point", [block("red", (0.30, -0.20, 0.025))]))
    seen = go(world, {"left": (0.30, -0.20, 0.11)})
    seen += go(world, {"left": (0.30, -0.20, 0.025)})
    seen += go(world, {"left": (0.30, -0.20, 0.20)}, gripper={"left": "close"})
    contacts = [c for o in seen for c in o.collisions.contacts]
    # the planned grasp contact is not reported; the gripper meets the table as its exact
    # boxes (the finger capsules reach 0.7 mm past the tips; they reached 7 mm, 2 mm into
    # the table with the tool at a block's centre)
    assert {c.bodies for c in contacts} <= {"left.gripper vs table"}
    assert max((c.depth for c in contacts), default=0.0) < 0.003
    assert seen[-1].attached == {"red.center": "left"}
    # carried into the other gripper: the block's capsule is reported by name
    seen = go(world, {"left": (0.30, 0.30, 0.26)}, duration=2.0)
    bodies = {c.bodies for o in seen for c in o.collisions.contacts}
    assert "held red vs right.gripper" in bodies


SWAP = """
task: swap
agents:
  left:  {kind: point, start: [0.30, -0.20, 0.20]}
  right: {kind: point, start: [0.30, 0.20, 0.20]}
plan:
  - id: l
    action: go
    args: [left, [0.30, 0.20, 0.20]]
  - id: r
    action: go
    args: [right, [0.30, -0.20, 0.20]]
actions:
  - name: go
    params: ['?a: agent', 'to: vector']
    stages:
      - {name: there, agents: ['?a'], waypoint: ['at(?a.ee, to)']}
settings:
  min_agent_distance: 0.0
  collision_avoidance: false
"""


def test_kinematic_run_summary_carries_the_figures():
    goc = compile_spec(parse_spec_text(SWAP, "swap.yaml", "yaml"))
    r = run_episode(goc, KinematicWorld(), seed=0, time_limit=5.0)
    # the grippers pass through each other (no avoidance, no end-effector separation) and
    # the run says so; the kinematic world's conservative capsules report, they do not fail a run
    assert r.success, r.reason
    s = r.summary()
    assert s["contacts"] > 0 and s["max_penetration_m"] > 0.02
    assert s["deepest_contact"] == "left.gripper vs right.gripper"
    assert s["min_clearance_m"] == pytest.approx(-s["max_penetration_m"])


@pytest.mark.parametrize("kind", ["point", "ur5e"])
def test_the_floor_keeps_finger_tips_and_a_held_block_just_above_the_table(kind):
    # as PyBullet's agents: a command below the floor is clamped (and counted), and the
    # exact gripper boxes, not their capsules, meet the table, so nothing is reported
    world = KinematicWorld()
    world.start(two_agents(kind, [block("red", (0.30, -0.35, 0.025))]))
    low = go(world, {"left": (0.30, -0.20, -0.05)})[-1]
    assert low.agents["left"].position[2] == pytest.approx(0.021, abs=1e-9)
    assert world.agents["left"].floor_clamps == 1
    assert low.collisions.contacts == ()
    # over the block, close on it at its centre, then press down: the block stops 1 mm up
    go(world, {"left": (0.30, -0.35, 0.10)})
    go(world, {"left": (0.30, -0.35, 0.025)})
    go(world, {"left": (0.30, -0.35, 0.025)}, 0.1, gripper={"left": "close"})
    pressed = go(world, {"left": (0.30, -0.35, -0.05)})[-1]
    assert pressed.agents["left"].position[2] == pytest.approx(0.026, abs=1e-9)
    assert pressed.keypoints["red.center"][2] == pytest.approx(0.026, abs=1e-9)
    # released, the floor is the finger tips' again
    go(world, {"left": (0.30, -0.35, 0.026)}, 0.1, gripper={"left": "open"})
    assert world.agents["left"].floor == pytest.approx(0.021)


def test_the_gripper_below_the_table_is_reported_at_its_exact_depth():
    world = KinematicWorld()
    world.start(two_agents("point"))
    world.agents["left"].position = np.array([0.30, -0.20, 0.005])  # placed, not commanded
    report = world.observe().collisions
    depth = {(c.a, c.b): c.depth for c in report.contacts}
    # finger tips 2 cm below the TCP: 15 mm into the table (their capsules: 22 mm)
    assert depth[("left.gripper", "table")] == pytest.approx(0.015, abs=1e-9)


def test_a_block_let_go_over_an_upright_cup_it_fits_in_drops_to_its_bottom():
    """An open cup (a bin) holds a released block at its bottom, not on its rim; a block
    too wide for it rests on the rim."""
    import dataclasses

    from gocmpc.backends.kinematic.world import _cup_floor
    from gocmpc.geometry.bodies import CUP_WALL
    from gocmpc.ir.scene import ObjectInfo

    cup = ObjectInfo("bin", "cup", (0.06, 0.08), (0.4, 0.0, 0.04), (0.0, 0.0, 0.0),
                     {"center": (0.0, 0.0, 0.0)})
    pose = np.eye(4)
    pose[:3, 3] = [0.4, 0.0, 0.04]
    small, wide = np.full(3, 0.025), np.full(3, 0.07)
    assert _cup_floor(cup, pose, np.array([0.41, 0.0, 0.2]), small) == pytest.approx(CUP_WALL)
    assert _cup_floor(cup, pose, np.array([0.4, 0.0, 0.2]), wide) is None
    tipped = pose.copy()
    tipped[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]
    assert _cup_floor(cup, tipped, np.array([0.4, 0.0, 0.2]), small) is None
    assert _cup_floor(dataclasses.replace(cup, shape="box", size=(0.12, 0.12, 0.08)), pose,
                      np.array([0.4, 0.0, 0.2]), small) is None


def test_a_block_let_go_into_the_one_under_it_rests_on_it():
    """A put completes within settings.epsilon (2 cm) of its waypoint, so a block may be let
    go up to 2 cm into the block it is put on: it stays on that block (a physics engine
    pushes it out upwards); one let go with its centre below that block's top falls past it
    onto the table."""
    world = KinematicWorld()
    world.start(two_agents("point", [block("base", (0.4, 0.0, 0.025)),
                                     block("low", (0.4, 0.0, 0.062)),
                                     block("past", (0.4, 0.2, 0.025)),
                                     block("under", (0.4, 0.2, 0.045))]))
    world._settle("low")  # bottom 13 mm into base
    world._settle("under")  # centre 5 mm below past's top
    assert world._poses["low"][2, 3] == pytest.approx(0.062)
    assert world._poses["under"][2, 3] == pytest.approx(0.025)
