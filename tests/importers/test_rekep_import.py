"""ReKep import: every test program translates, compiles and round-trips; stages map to the
graph as documented (grasp/release effects, holding on paths, segments and chains); bad
metadata and scene files are reported where they are wrong; one program runs to success."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from gocmpc.backends.kinematic import KinematicWorld
from gocmpc.errors import SpecError
from gocmpc.importers.rekep import import_rekep
from gocmpc.ir.compile import compile_spec
from gocmpc.mpc.runner import run_episode
from gocmpc.spec.format import to_goc, to_yaml
from gocmpc.spec.loader import parse_spec_text

PROGRAMS = Path(__file__).resolve().parent / "programs"
SCENES = {"stacking": None, "sorting": None, "wiping": None,
          "pen_in_holder": "scene.yaml", "pouring": "scene.yaml"}


def imported(name: str, **kw):
    scene = SCENES[name]
    return import_rekep(PROGRAMS / name, scene=PROGRAMS / name / scene if scene else None, **kw)


def copy_program(tmp_path: Path, name: str) -> Path:
    dst = tmp_path / name
    shutil.copytree(PROGRAMS / name, dst)
    return dst


@pytest.mark.parametrize("agents", [1, 2])
@pytest.mark.parametrize("name", sorted(SCENES))
def test_program_translates_compiles_and_round_trips(name, agents):
    result = imported(name, agents=agents)
    goc = compile_spec(result.spec)
    meta = json.loads((PROGRAMS / name / "metadata.json").read_text())
    stages = [n for n in goc.nodes if n.split(".")[1].startswith("stage")]
    assert len(stages) == meta["num_stages"]
    transit = [n.split(".")[1].rstrip("0123456789") for n in goc.nodes if n not in stages]
    assert set(transit) <= {"approach", "lift", "hover", "retreat"}
    assert len(compile_spec(imported(name, agents=agents, clearance=0).spec).graph) == \
        meta["num_stages"]
    assert len(goc.agents) == agents
    for syntax, write in (("yaml", to_yaml), ("goc", to_goc)):
        text = write(result.spec)
        again = parse_spec_text(text, f"<{name}.{syntax}>", syntax)
        assert write(again) == text  # canonical: `gocmpc fmt --check` accepts it
        assert compile_spec(again).structure_hash() == goc.structure_hash()


def test_stages_map_to_nodes_effects_and_paths():
    result = imported("stacking", clearance=0)
    goc = compile_spec(result.spec)
    assert goc.nodes == ["move_kp0.stage1", "move_kp0.stage2", "move_kp2.stage3",
                         "move_kp2.stage4"]
    first = goc.node("move_kp0.stage1")
    assert [(e.kind, e.target) for e in first.effects] == [("grasp", "kp0")]
    assert [c.label for c in first.waypoint] == ["dot(?a.ee - kp0, ?a.ee - kp0) / 0.02 <= 0.005"]
    second = goc.node("move_kp0.stage2")
    assert [(e.kind, e.target) for e in second.effects] == [("release", "kp0")]
    path = goc.edge("move_kp0.stage1", "move_kp0.stage2").path
    assert [c.kind for c in path] == ["holding", "le"]
    assert path[0].keypoints == ("kp0.center",)
    assert [(m.grasp, m.release) for m in goc.manipulations] == [
        ("move_kp0.stage1", "move_kp0.stage2"), ("move_kp2.stage3", "move_kp2.stage4")]
    # one agent: the program's order, one assignable variable
    assert goc.graph.has_edge("move_kp0.stage2", "move_kp2.stage3")
    assert [s.id for s in goc.subtasks] == ["?a"]


def test_success_is_each_segment_final_subgoals_without_the_end_effector():
    result = imported("stacking", squared_norms=False)
    assert result.spec.success == [
        "norm(kp0 - (kp1 + [0, 0, 0.05])) <= 0.01",
        "norm(kp2 - (kp0 + [0, 0, 0.05])) <= 0.01",
        "max(norm([kp0[0], kp0[1]] - [kp1[0], kp1[1]]), norm([kp2[0], kp2[1]] - "
        "[kp1[0], kp1[1]])) - 0.01 <= 0.01"]


def test_clearance_adds_approach_hover_and_retreat_around_grasps_and_releases():
    result = imported("stacking")
    first = result.spec.actions[0]
    assert [s.name for s in first.stages] == ["approach1", "stage1", "lift1", "hover2",
                                              "stage2", "retreat2"]
    approach, _, lift, hover, put, retreat = first.stages
    # up from the grasp (the block's start height + 8 cm), still holding
    assert lift.waypoint == ["?a.ee[2] >= 0.105"]
    assert lift.path == put.path
    # the grasp stage's end-effector subgoal, 8 cm higher
    assert approach.waypoint == [
        "dot(?a.ee - [0, 0, 0.08] - kp0, ?a.ee - [0, 0, 0.08] - kp0) / 0.02 <= 0.005"]
    # the release stage's subgoals with the carried block 8 cm higher, and its path
    assert hover.waypoint == ["dot(kp0 - [0, 0, 0.08] - (kp1 + [0, 0, 0.05]), kp0 - "
                              "[0, 0, 0.08] - (kp1 + [0, 0, 0.05])) / 0.02 <= 0.005"]
    assert hover.path == put.path == ["holding(?a, kp0)", "0.02 - kp0[2] <= 0.01"]
    # straight up from the released block, at least 8 cm
    assert retreat.waypoint == [
        "?a.ee[2] >= kp0[2] + 0.08",
        "((?a.ee[0] - kp0[0]) * (?a.ee[0] - kp0[0]) + (?a.ee[1] - kp0[1]) * "
        "(?a.ee[1] - kp0[1])) / 0.02 <= 0.005"]
    goc = compile_spec(result.spec)
    assert goc.graph.has_edge("move_kp0.retreat2", "move_kp2.approach3")
    assert "move_kp2.hover4" in goc.nodes
    # a grasp stage without an end-effector subgoal comes down on the grasped keypoint
    wiping = [s.name for a in imported("wiping").spec.actions for s in a.stages]
    assert not [n for n in wiping if not n.startswith("stage")]  # wiping grasps nothing


def test_generated_scene_blocks_stand_on_the_table_and_markers_are_fixed():
    objects = imported("stacking").spec.objects
    # grasped keypoints at 2.5 cm: 5 cm blocks standing on the table, centred on them
    for name in ("kp0", "kp2"):
        assert objects[name].size == [0.04, 0.04, 0.05]
        assert objects[name].position == [*objects[name].position[:2], 0.025]
        assert not objects[name].fixed and objects[name].keypoints == {"center": [0, 0, 0]}
    assert objects["kp1"].fixed  # the tower's base is never grasped
    sorting = imported("sorting").spec.objects
    assert sorting["kp2"].fixed and sorting["kp2"].position[2] == 0  # a bin mark
    assert sorting["kp0"].size == [0.04, 0.04, 0.04]


def test_keypoint_on_the_table_gets_a_block_with_the_keypoint_off_centre(tmp_path):
    d = copy_program(tmp_path, "sorting")
    meta = json.loads((d / "metadata.json").read_text())
    meta["init_keypoint_positions"][0][2] = 0.0  # a grasp point at table height
    (d / "metadata.json").write_text(json.dumps(meta))
    result = import_rekep(d)
    block = result.spec.objects["kp0"]
    assert block.size == [0.04, 0.04, 0.02] and block.position[2] == 0.01
    assert block.keypoints == {"kp0": [0, 0, -0.01]}
    assert "norm" not in result.spec.actions[0].stages[1].waypoint[0]
    assert "kp0.kp0" in result.spec.actions[0].stages[1].waypoint[0]


def test_ball_costs_are_written_squared_and_a_max_of_balls_as_rows():
    result = imported("stacking")
    u = "[kp0[0], kp0[1]] - [kp1[0], kp1[1]]"
    w = "[kp2[0], kp2[1]] - [kp1[0], kp1[1]]"
    assert result.spec.success == [
        "dot(kp0 - (kp1 + [0, 0, 0.05]), kp0 - (kp1 + [0, 0, 0.05])) / 0.02 <= 0.005",
        "dot(kp2 - (kp0 + [0, 0, 0.05]), kp2 - (kp0 + [0, 0, 0.05])) / 0.02 <= 0.005",
        # max(norm(u), norm(w)) - 0.01 <= 0.01: R = 0.02, one row per norm
        f"[dot({u}, {u}) / 0.04, dot({w}, {w}) / 0.04] <= 0.01"]
    sway = next(f for f in result.functions if f.name == "stage4_subgoal_constraint2")
    assert sway.ball == (-0.01, 0.04, 0.01)
    assert sway.cost.startswith("max(norm(")
    # not a ball: a lower bound, a max with a non-norm, a norm that must be below zero
    carry = next(f for f in result.functions if f.name == "stage2_path_constraint2")
    assert carry.ball is None and carry.relation == "0.02 - kp0[2] <= 0.01"
    sorting = imported("sorting")
    keep_out = next(f for f in sorting.functions if f.name == "stage4_path_constraint2")
    assert keep_out.ball is None and keep_out.relation.startswith("max(kp1[2] - 0.4, ")
    assert imported("stacking", tolerance=0.0).functions[0].ball is None


def test_dependent_segments_stay_one_chain_with_two_agents():
    # green goes on red: the second segment reads the keypoint the first one moves
    result = imported("stacking", agents=2, clearance=0)
    assert result.chains == ((1, 2),)
    goc = compile_spec(result.spec)
    assert [s.id for s in goc.subtasks] == ["?a"]
    assert goc.graph.has_edge("move_kp0.stage2", "move_kp2.stage3")


def test_independent_segments_become_parallel_branches_with_two_agents():
    one = compile_spec(imported("sorting", agents=1, clearance=0).spec)
    assert one.graph.has_edge("move_kp0.stage2", "move_kp1.stage3")
    result = imported("sorting", agents=2, clearance=0)
    assert result.chains == ((1,), (2,))
    goc = compile_spec(result.spec)
    assert not goc.graph.has_edge("move_kp0.stage2", "move_kp1.stage3")
    assert sorted(s.id for s in goc.subtasks) == ["?a1", "?a2"]
    assert {a.name for a in goc.agents} == {"arm1", "arm2"}


def test_scene_file_groups_keypoints_into_rigid_objects_and_turns_on_rotation():
    result = imported("pen_in_holder")
    owners = {o.name: sorted(o.keypoints) for o in result.objects}
    assert owners["pen"] == [0, 1, 2]
    assert owners["kp3"] == [3]
    goc = compile_spec(result.spec)
    assert goc.agents[0].dof == "xyz_tilt"  # the pen lies along y: standing it up is a roll
    assert goc.manipulations[0].keypoints == ("pen.kp0", "pen.kp1", "pen.kp2")
    assert compile_spec(imported("pen_in_holder", dof="xyz").spec).agents[0].dof == "xyz"


def test_release_of_another_keypoint_implies_one_rigid_object(tmp_path):
    d = copy_program(tmp_path, "stacking")
    meta = json.loads((d / "metadata.json").read_text())
    meta["release_keypoints"] = [-1, 1, -1, 2]  # stage 2 releases 1 while holding 0
    (d / "metadata.json").write_text(json.dumps(meta))
    result = import_rekep(d)
    assert [g.reasons for g in result.groups if len(g.keypoints) > 1] == [
        ("stage 2 releases keypoint 1 while holding 0",)]
    assert sorted(o.name for o in result.objects) == ["kp2", "rigid_kp0_kp1"]
    goc = compile_spec(result.spec)
    assert goc.manipulations[0].keypoints == ("rigid_kp0_kp1.kp0", "rigid_kp0_kp1.kp1")


def test_ur5e_arms_are_placed_within_reach():
    result = imported("sorting", agents=2, robot="ur5e")
    goc = compile_spec(result.spec)
    import numpy as np

    for a in goc.agents:
        assert a.kind == "ur5e"
        for o in goc.objects:
            assert np.linalg.norm(np.asarray(o.position) - np.asarray(a.base[:3])) < a.reach


def test_tolerance_zero_is_the_literal_rekep_bound():
    result = imported("stacking", tolerance=0.0, clearance=0)
    assert result.spec.actions[0].stages[0].waypoint == ["norm(?a.ee - kp0) <= 0"]


def _error(fn, *args, **kw) -> SpecError:
    with pytest.raises(SpecError) as e:
        fn(*args, **kw)
    return e.value


@pytest.mark.parametrize("change, message, line", [
    ({"num_stages": 3}, "grasp_keypoints has 4 entries but num_stages is 3", 5),
    ({"grasp_keypoints": [0, -1, 7, -1]}, "grasp_keypoints names keypoint 7", 5),
    ({"release_keypoints": [-1, -1, -1, 0]}, "grasps keypoint 2 while keypoint 0 is still held",
     5),
    ({"release_keypoints": [-1, 0, -1, 0], "grasp_keypoints": [0, -1, -1, -1]},
     "stage 4 releases keypoint 0, but nothing is held", 6),
    ({"num_keypoints": 5}, "num_keypoints is 5", 3),
    ({"init_keypoint_positions": [[0, 0]]}, "init_keypoint_positions must be", 2),
])
def test_bad_metadata_is_reported_at_its_key(tmp_path, change, message, line):
    d = copy_program(tmp_path, "stacking")
    meta = json.loads((d / "metadata.json").read_text())
    meta.update(change)
    keys = ["init_keypoint_positions", "num_keypoints", "num_stages", "grasp_keypoints",
            "release_keypoints"]
    (d / "metadata.json").write_text("{\n" + ",\n".join(
        f"  {json.dumps(k)}: {json.dumps(meta[k])}" for k in keys) + "\n}\n")
    err = _error(import_rekep, d)
    assert message in err.first.message
    assert err.first.span.file == str(d / "metadata.json")
    assert err.first.span.line == line


def test_metadata_json_syntax_error_has_its_position(tmp_path):
    d = copy_program(tmp_path, "stacking")
    (d / "metadata.json").write_text('{\n  "num_stages": 4,\n  oops\n}\n')
    err = _error(import_rekep, d)
    assert (err.first.span.line, err.first.span.column) == (3, 3)
    assert "JSON syntax error" in err.first.message


def test_missing_directory_and_stray_stage_file(tmp_path):
    assert "is not a directory" in _error(import_rekep, tmp_path / "nope").first.message
    d = copy_program(tmp_path, "stacking")
    (d / "stage9_subgoal_constraints.txt").write_text("")
    err = _error(import_rekep, d)
    assert "stage9_subgoal_constraints.txt" in err.first.message


def test_scene_file_errors_point_into_the_scene(tmp_path):
    d = copy_program(tmp_path, "pen_in_holder")
    scene = d / "scene.yaml"
    scene.write_text("objects:\n  pen:\n    shape: pointy\n")
    err = _error(import_rekep, d, scene=scene)
    assert err.first.span.file == str(scene) and err.first.span.line == 3
    scene.write_text("objects:\n  a: {keypoints: {kp1: [0, 0, 0]}}\n"
                     "  b: {keypoints: {kp1: [0, 0, 0]}}\n")
    err = _error(import_rekep, d, scene=scene)
    assert "keypoint 1 is in both 'a' and 'b'" in err.first.message
    assert err.first.span.line == 3
    scene.write_text("agents: {}\n")
    assert "one key, 'objects'" in _error(import_rekep, d, scene=scene).first.message


def test_imported_sorting_runs_to_success_with_two_arms_in_the_kinematic_world():
    goc = compile_spec(imported("sorting", agents=2).spec)
    result = run_episode(goc, KinematicWorld(), seed=0, time_limit=20.0)
    assert result.success, result.reason
    done = {e.node: e.agent for e in result.events if e.kind == "complete"}
    assert set(done) == set(goc.nodes)
    # the two independent chains are done by different arms
    assert done["move_kp0.stage2"] != done["move_kp1.stage4"]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["sorting", "stacking"])
def test_imported_program_runs_to_success_with_one_arm_in_the_kinematic_world(name):
    # one arm does every stage in program order (the squared ball costs let the waypoint
    # NLP converge; written literally, IPOPT stalled near the balls' centres)
    goc = compile_spec(imported(name, agents=1).spec)
    result = run_episode(goc, KinematicWorld(), seed=0, time_limit=20.0)
    assert result.success, result.reason
    done = [e.node for e in result.events if e.kind == "complete"]
    assert done == goc.nodes  # each stage once, in order: no re-grasp
    assert not [e for e in result.events if e.kind == "solver_failure"]


def test_a_program_with_odd_literals_prints_no_python_warning(tmp_path):
    """`1if x else 0` and `'\\)'` are legal Python that CPython warns about ("invalid decimal
    literal", "invalid escape sequence"); the importer only reads the program, so no such
    warning reaches the user (the 100k fuzz run and the suite's fuzz test printed them)."""
    import shutil
    import warnings

    from gocmpc.errors import SpecError

    program = tmp_path / "odd"
    shutil.copytree(PROGRAMS / "pen_upright", program)
    stage = sorted(program.glob("stage*_subgoal_constraints.txt"))[0]
    stage.write_text(stage.read_text() + "\n\ndef stage1_subgoal_constraint9(end_effector, "
                     "keypoints):\n    s = '\\)'\n    return 1if True else 0\n")
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        try:
            import_rekep(program)
        except SpecError:
            pass  # refused or not, what matters is what was printed
    assert not [w for w in seen if issubclass(w.category, (SyntaxWarning, DeprecationWarning))]
