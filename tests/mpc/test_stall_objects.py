"""What a stall says about the objects collision avoidance holds an arm off: the clearance
that applies to the part (the gripper keeps only ``close_margin``), and when the object's
capsule reaches far above its top face (a coaster, a tall post)."""

from __future__ import annotations

from types import SimpleNamespace

from gocmpc.ir.scene import ObjectInfo
from gocmpc.ir.settings import CollisionSettings
from gocmpc.mpc.runner import _closest_objects
from gocmpc.problem.collision import Clearance


def _box(name: str, size: tuple[float, ...], shape: str = "box") -> ObjectInfo:
    return ObjectInfo(name=name, shape=shape, size=size, position=(0.5, 0.0, size[-1] / 2),
                      orientation=(0.0, 0.0, 0.0), keypoints={"center": (0.0, 0.0, 0.0)})


def _lines(gaps: dict[tuple[int, str, str], float]) -> list[str]:
    model = SimpleNamespace(settings=CollisionSettings(), objects={
        "shelf": _box("shelf", (0.16, 0.16, 0.10)), "red": _box("red", (0.05, 0.05, 0.05)),
        "coaster": _box("coaster", (0.08, 0.02), "cylinder"),
        "post": _box("post", (0.05, 0.05, 0.30))})
    controller = SimpleNamespace(clearance=Clearance(objects=gaps), collisions=model)
    return _closest_objects(controller, SimpleNamespace(agent_names=["right"]))


def test_a_finger_held_off_a_post_names_the_gripper_margin_and_the_capsule() -> None:
    # the fingers stand at their 5 mm: "keeps 3 cm clear" sent the reader looking for a
    # 3 cm gap, and the post's top face is 2.2 cm further down than its capsule's
    (line,) = _lines({(0, "finger_right", "post"): 0.005})
    assert line.startswith("right.finger_right is 0.5 cm from post")
    assert "keeps the gripper 0.5 cm clear" in line
    assert "reaches 2.2 cm above its top face" in line


def test_a_coaster_is_tiled_so_its_capsules_need_no_note() -> None:
    # a coaster 16 cm across was one capsule reaching 7.1 cm above its top; tiled, 1.45 cm
    (line,) = _lines({(0, "finger_right", "coaster"): 0.005})
    assert line == ("right.finger_right is 0.5 cm from coaster (collision avoidance keeps the "
                    "gripper 0.5 cm clear)")


def test_a_platform_is_tiled_so_its_capsules_need_no_note() -> None:
    # a 16 x 16 x 10 cm box's one capsule reached 5.5 cm above its top; its tiling 1.5 cm
    (line,) = _lines({(0, "finger_right", "shelf"): 0.005})
    assert line == ("right.finger_right is 0.5 cm from shelf (collision avoidance keeps the "
                    "gripper 0.5 cm clear)")


def test_a_held_block_keeps_the_full_margin_and_a_cube_needs_no_capsule_note() -> None:
    (line,) = _lines({(0, "held:red", "red"): 0.031})
    assert line == "right's red (held) is 3.1 cm from red (collision avoidance keeps it 3.0 cm clear)"


def test_an_arm_held_off_a_disabled_one_is_named_with_it() -> None:
    from gocmpc.mpc.runner import _closest_agents

    # three_arm_disable (trial 12): left stood 2.9 cm from the frozen far arm, and the stall
    # named neither; a pair further apart than margin + 1 cm is not what holds anyone off
    controller = SimpleNamespace(
        clearance=Clearance(pairs={(0, 2): 0.029, (0, 1): 0.30, (1, 2): 0.035}),
        collisions=SimpleNamespace(settings=CollisionSettings()), disabled={"far"})
    lines = _closest_agents(controller, SimpleNamespace(agent_names=["left", "right", "far"]))
    assert lines == [
        "left is 2.9 cm from far (collision avoidance keeps arms 3.0 cm apart; far is "
        "disabled: its body stays where it stopped)",
        "right is 3.5 cm from far (collision avoidance keeps arms 3.0 cm apart; far is "
        "disabled: its body stays where it stopped)"]
