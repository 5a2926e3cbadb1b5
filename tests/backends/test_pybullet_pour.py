"""Pouring in PyBullet: the liquid's particles, the welded cup that tips them out, the
particle criterion that judges a pour, and a whole pick-and-pour episode."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gocmpc.backends.pybullet import PyBulletBackend
from gocmpc.backends.pybullet.liquid import inside, layout
from gocmpc.backends.pybullet.objects import Geometry
from gocmpc.errors import BackendError
from gocmpc.ir.compile import compile_spec
from gocmpc.ir.scene import AgentInfo, ObjectInfo, Scene, SceneObject, rotation_matrix
from gocmpc.mpc.interface import AgentCommand
from gocmpc.mpc.runner import run_episode
from gocmpc.spec.loader import load_spec

SPECS = Path(__file__).resolve().parents[2] / "specs"
KEYPOINTS = {"base": (0.0, 0.0, -0.05), "center": (0.0, 0.0, 0.0), "rim": (0.0, 0.0, 0.05)}
SOURCE = np.array([0.0, 0.0, 0.05])
TARGET = np.array([0.0, 0.25, 0.05])


def cup(name: str, radius: float, position) -> SceneObject:
    pos = tuple(float(v) for v in position)
    return SceneObject(ObjectInfo(name, "cup", (radius, 0.10), pos, (0.0, 0.0, 0.0), KEYPOINTS),
                       np.array(pos), np.zeros(3))


def pour_scene(target=TARGET) -> Scene:
    hand = AgentInfo("hand", "point", (0.0,) * 6, "xyz_tilt", (0.0, 0.0, 0.2), 0.5, 2.0, 0.85)
    return Scene((hand,), (cup("cup", 0.035, SOURCE), cup("target", 0.045, target)), 0)


def move(b: PyBulletBackend, position, roll: float, duration: float, gripper=None,
         dt: float = 0.05) -> None:
    """Drive the hand in a straight line (position and roll) to the pose in ``duration``."""
    st = b.observe().agents["hand"]
    n = max(1, round(duration / dt))
    s = (np.arange(1, n + 1) / n)[:, None]
    pos = st.position + (np.asarray(position, float) - st.position) * s
    ang = st.angles + (np.array([roll, 0.0, 0.0]) - st.angles) * s
    b.command({"hand": AgentCommand(pos, np.zeros_like(pos), ang, dt, gripper)})
    b.advance(duration + 0.1)


def in_cup(b: PyBulletBackend, name: str) -> int:
    geo = Geometry("cup", (0.035, 0.10) if name == "cup" else (0.045, 0.10))
    return int(inside(b.particle_positions(), *b.object_pose(name), geo).sum())


def grasp_and_tip(b: PyBulletBackend, centre: np.ndarray, roll: float) -> None:
    """Grasp the source cup at its centre, carry it above ``centre`` and tip it there."""
    move(b, SOURCE, 0.0, 0.8)
    move(b, SOURCE, 0.0, 0.1, "close")
    assert b.holder("cup") == "hand"
    move(b, centre + [0.0, 0.0, 0.08], 0.0, 1.2)
    move(b, centre, 0.0, 0.5)
    move(b, centre, roll, 1.0)
    b.advance(1.0)


@pytest.fixture
def backend():
    b = PyBulletBackend()
    yield b
    b.close()


def test_scene_builds_with_every_particle_in_the_source_cup(backend):
    backend.start(pour_scene())
    particles = backend.particle_positions()
    assert particles.shape == (30, 3)
    assert in_cup(backend, "cup") == 30
    backend.advance(0.5)  # the pile settles on the bottom without falling through it
    assert in_cup(backend, "cup") == 30
    count = backend.pour_count()
    assert (count.source, count.target, count.inside, count.total) == ("cup", "target", 0, 30)
    assert "0/30" in backend.physical_failure()


def test_liquid_options_and_which_cup_is_filled(backend):
    backend.start(pour_scene())
    assert backend.pour_count().source == "cup"  # the smaller cup
    b = PyBulletBackend(pour=("target", "cup"), particles=12, particle_radius=0.008)
    try:
        b.start(pour_scene())
        assert b.particle_positions().shape == (12, 3)
        assert b.pour_count().source == "target"
        assert in_cup(b, "target") == 12
    finally:
        b.close()
    none = PyBulletBackend(particles=0)
    try:
        none.start(pour_scene())
        assert none.particle_positions().shape == (0, 3)
        assert none.pour_count() is None and none.physical_failure() is None
    finally:
        none.close()
    with pytest.raises(BackendError, match="not a cup"):
        PyBulletBackend(pour=("cup", "table")).start(pour_scene())
    for bad in ({"particles": -1}, {"particle_radius": 0.0}, {"pour_fraction": 1.5},
                {"pour": ("cup", "cup")}):
        with pytest.raises(BackendError):
            PyBulletBackend(**bad)


def test_a_specs_liquid_reaches_the_backend_and_the_caller_still_wins():
    from gocmpc.ir.scene import LiquidInfo

    def scene(liquid: LiquidInfo, friction: float | None = None) -> Scene:
        base = pour_scene()
        big = base.objects[1]
        # the larger cup declares the liquid: without it the smaller one would be filled
        big = SceneObject(ObjectInfo(big.info.name, "cup", big.info.size, big.info.position,
                                     (0.0, 0.0, 0.0), KEYPOINTS, friction=friction,
                                     liquid=liquid), big.position, big.orientation)
        return Scene(base.agents, (base.objects[0], big), 0)

    b = PyBulletBackend()
    try:
        b.start(scene(LiquidInfo(7, 0.007, None, 0.5), friction=1.3))
        assert b.particle_positions().shape == (7, 3)
        assert b.particle_radius == 0.007 and b.pour_fraction == 0.5
        count = b.pour_count()
        assert (count.source, count.target) == ("target", "cup")
        assert in_cup(b, "target") == 7
        body = b._objects["target"].body
        assert b._pb.getDynamicsInfo(body, -1)[1] == pytest.approx(1.3)
        # a new scene without liquid: back to the defaults
        b.start(pour_scene())
        assert b.particle_positions().shape == (30, 3) and b.pour_count().source == "cup"
    finally:
        b.close()
    explicit = PyBulletBackend(particles=4)
    try:
        explicit.start(scene(LiquidInfo(7, 0.007, "cup", 0.5)))
        assert explicit.particle_positions().shape == (4, 3)  # the caller's count
        assert explicit.pour_count().target == "cup"
    finally:
        explicit.close()


def test_layout_refuses_more_particles_than_the_cup_holds():
    rng = np.random.default_rng(0)
    geo = Geometry("cup", (0.035, 0.10))
    pts = layout(geo, 30, 0.006, rng)
    assert inside(pts, np.zeros(3), np.eye(3), geo).all()
    gaps = np.linalg.norm(pts[:, None] - pts[None], axis=2) + 10 * np.eye(30)
    assert gaps.min() >= 2 * 0.006  # no two particles start interpenetrating
    with pytest.raises(BackendError, match="above the rim"):
        layout(geo, 200, 0.006, rng)
    with pytest.raises(BackendError, match="do not fit"):
        layout(geo, 5, 0.04, rng)


def test_tipping_a_welded_cup_pours_its_particles_out(backend):
    # no target below: the particles must leave the cup and the cup must turn with the hand
    backend.start(pour_scene(target=(0.6, 0.6, 0.05)))
    centre = np.array([0.0, 0.1, 0.25])
    move(backend, SOURCE, 0.0, 0.8)
    move(backend, SOURCE, 0.0, 0.1, "close")
    move(backend, centre, 0.0, 1.2)
    assert in_cup(backend, "cup") == 30  # carried upright, nothing spills
    move(backend, centre, 2.0, 1.0)
    backend.advance(1.0)
    _, rot = backend.object_pose("cup")
    assert np.degrees(np.arccos(rot[2, 2])) == pytest.approx(np.degrees(2.0), abs=3.0)
    assert in_cup(backend, "cup") <= 3
    assert backend.pour_count().inside == 0


def test_scripted_pour_over_the_target_fills_it(backend):
    backend.start(pour_scene())
    roll = 2.0
    rim = TARGET + [0.0, 0.0, 0.05]
    # the source rim 6.5 cm above the target's rim, 3 cm back from the stream's side
    centre = rim + [0.0, 0.03, 0.065] - rotation_matrix(np.array([roll, 0, 0])) @ [0, 0, 0.05]
    grasp_and_tip(backend, centre, roll)
    assert backend.pour_count().inside >= 27
    move(backend, centre + [0.0, 0.0, 0.05], 0.0, 1.0)
    backend.settle()
    assert backend.physical_failure() is None
    assert backend.last_pour.fraction >= 0.9


def test_particle_criterion_counts_a_hand_placed_configuration(backend):
    backend.start(pour_scene())
    pb = backend.client
    bodies = backend.particle_bodies
    pos, rot = backend.object_pose("target")
    inner = [(0, 0, -0.04), (0.035, 0, -0.04), (0, -0.035, 0.0), (0.02, 0.02, 0.045)]
    outer = [(0.05, 0.0, 0.0),      # beside the cup, outside its wall
             (0.0, 0.0, 0.06),      # above the rim
             (0.0, 0.0, -0.049)]    # in the bottom disc, below its top face
    places = [inner[i % len(inner)] for i in range(24)] + [outer[i % 3] for i in range(6)]
    for body, local in zip(bodies, places, strict=True):
        pb.resetBasePositionAndOrientation(body, (pos + rot @ np.array(local)).tolist(),
                                           [0, 0, 0, 1])
    count = backend.pour_count()
    assert (count.inside, count.total) == (24, 30)
    assert backend.physical_failure() is None  # exactly 80 %
    pb.resetBasePositionAndOrientation(bodies[0], (pos + [0.3, 0.0, 0.0]).tolist(), [0, 0, 0, 1])
    reason = backend.physical_failure()
    assert reason is not None and "23/30" in reason and "target" in reason


def test_inside_uses_the_cups_current_pose():
    geo = Geometry("cup", (0.045, 0.10))
    lying = rotation_matrix(np.array([np.pi / 2, 0.0, 0.0]))  # axis along world -y
    centre = np.array([0.1, 0.2, 0.045])
    pts = np.array([centre + lying @ [0, 0, 0.03],    # inside, towards the (now side) rim
                    centre + [0.0, 0.0, 0.04],        # inside: within the radius of the axis
                    centre + [0.0, 0.0, 0.06]])       # outside, beyond the wall
    assert inside(pts, centre, lying, geo).tolist() == [True, True, False]


def test_pick_and_pour_episode_pours_into_the_target():
    goc = compile_spec(load_spec(SPECS / "pick_and_pour.yaml"))
    backend = PyBulletBackend(seed=0)
    r = run_episode(goc, backend, seed=0, time_limit=40.0)
    assert r.success, r.reason
    assert backend.last_pour is not None and backend.last_pour.fraction >= 0.8
    assert backend.unreachable_count == {"left": 0, "right": 0}
    # a successful pour says how much it poured too, not only a failed one
    count = backend.last_pour
    assert r.summary()["poured"] == {"target": count.target, "inside": count.inside,
                                     "total": count.total, "needed": backend.pour_fraction}
