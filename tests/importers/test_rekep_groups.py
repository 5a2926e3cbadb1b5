"""Rigid keypoint groups and rotation inferred from ReKep programs without scene files, the
``--object`` override, and the four shapes (a marker stood upright into a holder, a
screwdriver's tip into a box by its handle, two fruits on one tray, a cube into a bin under a
height limit) run to success in the kinematic world; the held object turns with the tool."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from gocmpc.backends.kinematic import KinematicWorld
from gocmpc.errors import UsageError
from gocmpc.importers.rekep import import_rekep
from gocmpc.importers.rekep_groups import named_keypoints, parse_objects, same_object
from gocmpc.ir.compile import compile_spec
from gocmpc.mpc.runner import run_episode
from gocmpc_cli.main import app

PROGRAMS = Path(__file__).resolve().parent / "programs"
SHAPES = ("pen_upright", "screwdriver_in_box", "two_on_one", "bin_small_arm")


def groups(result) -> list[tuple[int, ...]]:
    return [g.keypoints for g in result.groups if len(g.keypoints) > 1]


def test_marker_keypoints_are_one_object_found_from_the_directions_it_must_point():
    result = import_rekep(PROGRAMS / "pen_upright")
    assert groups(result) == [(0, 1, 2)]
    (marker,) = [g for g in result.groups if len(g.keypoints) > 1]
    assert any("as a direction" in r for r in marker.reasons)
    # it lies along x: standing it up is a pitch, so the arm gets the whole pose
    assert result.dof == "pose"
    goc = compile_spec(result.spec)
    assert goc.agents[0].dof == "pose"
    assert goc.manipulations[0].keypoints == tuple(
        f"rigid_kp0_kp1_kp2.kp{i}" for i in range(3))
    # the holder's rim markers stay fixed markers
    assert all(o.decl.get("fixed") for o in result.objects if o.name != "rigid_kp0_kp1_kp2")


@pytest.mark.slow
def test_an_object_lying_along_y_is_stood_up_by_roll_alone(tmp_path):
    d = tmp_path / "pen_y"
    shutil.copytree(PROGRAMS / "pen_upright", d)
    meta = json.loads((d / "metadata.json").read_text())
    for p in meta["init_keypoint_positions"][:3]:
        p[0], p[1] = 0.42, p[0] - 0.42
    (d / "metadata.json").write_text(json.dumps(meta))
    result = import_rekep(d)
    assert groups(result) == [(0, 1, 2)]
    assert result.dof == "xyz_tilt"
    (marker,) = [o for o in result.objects if len(o.keypoints) == 3]
    assert abs(abs(marker.decl["orientation"][2]) - np.pi / 2) < 1e-6  # the box along y
    goc = compile_spec(result.spec)
    episode = run_episode(goc, KinematicWorld(), seed=0, time_limit=15.0)
    assert episode.success, episode.reason


def test_screwdriver_tip_joins_the_handle_because_something_must_move_it():
    result = import_rekep(PROGRAMS / "screwdriver_in_box")
    assert groups(result) == [(0, 1)]
    assert "needs keypoint 1 moved while keypoint 0 is held" in result.groups[0].reasons[0]
    assert result.dof == "xyz"  # the tip goes into the box by translation alone
    # the box's keypoints are not on the screwdriver (farther than NEAR, never needed moved)
    owners = {i: o.name for o in result.objects for i in o.keypoints}
    assert owners[2] != owners[0] and owners[3] != owners[0]


@pytest.mark.parametrize("name", ["two_on_one", "bin_small_arm", "sorting", "stacking"])
def test_targets_related_by_offsets_stay_separate_objects(name):
    result = import_rekep(PROGRAMS / name)
    assert groups(result) == []
    assert result.dof == "xyz"


def test_docstring_names():
    names = named_keypoints(["Align the end-effector with the white pen's grasping point "
                             "(keypoint 1).", "The pen holder opening (mean of keypoints 3, 4,"
                             " 5, 6)", "Raise the screwdriver's tip (keypoint 1)",
                             "keypoints 7-8 on the red mug"])
    assert names[1] == {"white pen", "raise screwdriver"}
    assert names[3] == {"pen holder opening"} and names[6] == {"pen holder opening"}
    assert names[7] == names[8] == {"red mug"}
    assert same_object("pen", "white pen")
    assert not same_object("pen", "pen holder")
    assert not same_object("white pen", "black pen")


def test_docstring_numbers_that_name_no_keypoint_are_left_out():
    # a 4,401-digit "keypoint" in a docstring stopped int() (ValueError, the 100k fuzz run at
    # seed 14); a range up to a huge end would fill memory; leading zeros are still digits
    huge = "9" * 4401
    names = named_keypoints([f"grasping the green block (keypoint {huge})",
                             "keypoints 2-99999999999 on the red mug",
                             f"the blue block (keypoint {'0' * 5000}3)"])
    assert set(names) == {2, 3}
    assert names[2] == {"red mug"} and names[3] == {"blue block"}


def test_object_option_wins_over_inference():
    result = import_rekep(PROGRAMS / "pen_upright", objects=("marker=0,1", "cap=2"))
    assert [(g.name, g.keypoints, g.given) for g in result.groups if g.given] == [
        ("marker", (0, 1), True), ("cap", (2,), True)]
    owners = {i: o.name for o in result.objects for i in o.keypoints}
    assert owners[0] == owners[1] == "marker" and owners[2] == "cap"


@pytest.mark.parametrize(("objects", "message"), [
    (("pen=0,9",), "keypoint 9 does not exist"),
    (("pen=0,1", "cap=1,2"), "keypoint 1 is in both 'pen' and 'cap'"),
    (("pen",), "expected NAME=I,J"),
    (("pen=0,x",), "'x' is not a keypoint index"),
    (("pen=0", "pen=1"), "given twice"),
])
def test_wrong_object_option_is_a_usage_error(objects, message):
    with pytest.raises(UsageError, match=message):
        parse_objects(objects, 7)


def test_cli_prints_groups_and_dof_and_a_wrong_object_exits_2(tmp_path):
    runner = CliRunner()
    r = runner.invoke(app, ["import", "rekep", str(PROGRAMS / "pen_upright"), "-o",
                            str(tmp_path / "p.yaml")])
    assert r.exit_code == 0, r.output
    assert "object rigid_kp0_kp1_kp2 = keypoints 0, 1, 2 (inferred: " in r.stderr
    assert "dof pose (stage2_subgoal_constraint1 relates keypoints [0, 2]" in r.stderr
    r = runner.invoke(app, ["import", "rekep", str(PROGRAMS / "pen_upright"), "-o",
                            str(tmp_path / "q.yaml"), "--object", "pen=1,2",
                            "--object", "cap=2"])
    assert r.exit_code == 2
    assert r.stderr.strip().splitlines() == [
        "error: --object: keypoint 2 is in both 'pen' and 'cap'"]
    assert not (tmp_path / "q.yaml").exists()


RUNS = [(n, r) for n in SHAPES for r in ("point", "ur5e")]


@pytest.mark.slow
@pytest.mark.parametrize(("name", "robot"), RUNS)
def test_program_runs_to_success_in_the_kinematic_world(name, robot):
    result = import_rekep(PROGRAMS / name, robot=robot)
    goc = compile_spec(result.spec)
    final = {}
    episode = run_episode(goc, KinematicWorld(), seed=0, time_limit=15.0,
                          on_cycle=lambda obs, _: final.update(obs.keypoints))
    assert episode.success, episode.reason
    assert episode.completion_time < 10.0
    if name == "pen_upright":
        # turned with the tool: the marker stands in the holder, cap end down
        key = "rigid_kp0_kp1_kp2.kp"
        axis = final[key + "2"] - final[key + "0"]
        assert axis[2] / np.linalg.norm(axis) > 0.95
        opening = np.mean([final[f"kp{i}.center"] for i in range(3, 7)], axis=0)
        assert np.linalg.norm(final[key + "0"][:2] - opening[:2]) < 0.03
        assert final[key + "0"][2] < 0.05  # down in the holder
    if name == "screwdriver_in_box":
        tip = final["rigid_kp0_kp1.kp1"]
        assert np.linalg.norm(tip - final["kp2.center"] - [0, 0, 0.03]) < 0.03


@pytest.mark.slow
def test_a_ur5e_asked_to_put_its_forearm_through_the_table_stops_and_names_it(tmp_path):
    # the marker taken in its middle (as pen_upright did before): standing it with its cap
    # 2 cm above the holder's floor puts the tool 11 cm up with its axis horizontal, and
    # the UR5e's wrist hangs 10 cm below the tool - into the table, which the rows refuse
    d = tmp_path / "pen_middle"
    shutil.copytree(PROGRAMS / "pen_upright", d)
    meta = json.loads((d / "metadata.json").read_text())
    meta["init_keypoint_positions"][1] = [0.42, 0.0, 0.02]
    meta["init_keypoint_positions"][2] = [0.51, 0.0, 0.02]
    (d / "metadata.json").write_text(json.dumps(meta))
    goc = compile_spec(import_rekep(d, robot="ur5e").spec)
    episode = run_episode(goc, KinematicWorld(), seed=0, time_limit=15.0)
    assert not episode.success
    assert episode.reason.startswith("no progress for")
    assert "move_rigid_kp0_kp1_kp2.stage3 (waypoint)" in episode.reason
