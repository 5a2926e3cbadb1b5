"""A task that cannot be done ends with a located diagnosis, never at the time limit: a
constraint nothing can satisfy is found without a solve (and the run ends before its first
cycle); node-by-node solves find the rest (``gocmpc validate --feasibility``); a run whose
waypoint problem stays infeasible ends after ``settings.max_infeasible_cycles`` cycles."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from gocmpc.backends.kinematic import KinematicWorld
from gocmpc.importers.rekep import import_rekep
from gocmpc.ir.compile import compile_spec
from gocmpc.mpc.runner import run_episode
from gocmpc.problem.feasibility import check_feasibility, static_findings
from gocmpc.solvers.status import SolveStatus
from gocmpc.spec.format import to_yaml
from gocmpc.spec.loader import parse_spec_text
from gocmpc_cli.main import app

PROGRAMS = Path(__file__).resolve().parents[1] / "importers" / "programs"
runner = CliRunner()


def written(tmp_path: Path, name: str, objects=(), settings: str = "", **kw):
    """The imported program written as a spec file, compiled from that file (spans point
    into it)."""
    spec = import_rekep(PROGRAMS / name, objects=objects, **kw).spec
    text = to_yaml(spec) + settings
    path = tmp_path / f"{name}.yaml"
    path.write_text(text)
    return path, compile_spec(parse_spec_text(text, str(path), "yaml"))


def test_feasible_programs_have_no_findings(tmp_path):
    for name in ("pen_upright", "screwdriver_in_box", "two_on_one", "bin_small_arm"):
        _, goc = written(tmp_path, name)
        assert check_feasibility(goc) == [], name


@pytest.mark.parametrize("name", ["block_stacking", "pick_and_pour", "cloth_folding"])
def test_the_paper_tasks_have_no_findings(name):
    # cloth folding grasps two corners in one synchronised node: each arm's own offset
    path = Path(__file__).resolve().parents[2] / "specs" / f"{name}.yaml"
    goc = compile_spec(parse_spec_text(path.read_text(), str(path), "yaml"))
    assert check_feasibility(goc) == []


def test_a_constraint_on_keypoints_nothing_moves_is_found_without_a_solve(tmp_path):
    # the marker's cap end (0) and tip (2) declared as objects of their own: nothing moves
    # them, and standing the marker up relates only those two
    path, goc = written(tmp_path, "pen_upright", objects=("marker=1", "cap=0", "tip=2"))
    found = static_findings(goc)
    assert found and all(f.static for f in found)
    first = found[0]
    assert first.node == "move_marker.stage2"
    assert first.span is not None and first.span.file == str(path)
    lines = path.read_text().splitlines()
    assert "(tip - cap)" in lines[first.span.line - 1]
    assert {d.key: d.mover for d in first.depends} == {"cap.center": None, "tip.center": None}
    assert "nothing can move it" in first.render()
    assert first.render().startswith(f"{path}:{first.span.line}:{first.span.column}: error:")
    # the run never starts its first cycle, and says why
    episode = run_episode(goc, KinematicWorld(), seed=0, time_limit=30.0)
    assert not episode.success
    assert episode.cycles == 0
    assert f"{path}:{first.span.line}:" in episode.reason
    assert episode.findings[0] == first


@pytest.mark.slow
def test_validate_feasibility_reports_located_findings_and_exits_1(tmp_path):
    path, _ = written(tmp_path, "pen_upright", objects=("marker=0,1", "tip=2"))
    r = runner.invoke(app, ["validate", "--feasibility", str(path)])
    assert r.exit_code == 1
    # the cap end (held) must come below the fixed tip to point at it, and 5 cm above the
    # rim: node by node, stage 2 cannot hold
    assert f"{path}:" in r.stderr and "move_marker.stage2 (waypoint)" in r.stderr
    assert "tip.center (nothing can move it: no stage grasps it)" in r.stderr
    assert "marker.kp0 (carried by <?a> since move_marker.stage1)" in r.stderr
    ok, _ = written(tmp_path, "two_on_one")
    r = runner.invoke(app, ["validate", "--feasibility", str(ok)])
    assert r.exit_code == 0, r.output
    assert "every node's constraints can hold" in r.stdout


FAR = """task: far
agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
objects:
  red: {shape: box, size: [0.05, 0.05, 0.05], position: [[0.3, 0.9], -0.25, 0.025]}
plan:
  - {id: move, action: pick_place, args: [left, red, [0.35, -0.1, 0.025]]}
"""


def test_validate_feasibility_checks_the_scenes_of_the_seeds_asked_for(tmp_path):
    """Red is drawn anywhere from 0.3 to 0.9 m along x: in reach at seed 0 (0.68 m), not at
    seed 4 (0.87 m). Seed 0 alone passes; --seeds 0-4 finds the grasp that cannot hold and
    says in which seed's scene (a new user's sort task failed at seed 1 this way)."""
    path = tmp_path / "far.yaml"
    path.write_text(FAR)
    r = runner.invoke(app, ["validate", "--feasibility", str(path)])
    assert r.exit_code == 0, r.output
    assert "can hold from the start scene (seed 0)" in r.stdout
    r = runner.invoke(app, ["validate", "--feasibility", "--seeds", "0-4", str(path)])
    assert r.exit_code == 1
    assert "move.grasp (waypoint)" in r.stderr and "start scene of seed 4" in r.stderr
    r = runner.invoke(app, ["validate", "--feasibility", "--seeds", "4-0", str(path)])
    assert r.exit_code == 2 and "reversed" in r.stderr


@pytest.mark.slow
def test_a_stalled_run_ends_after_max_infeasible_cycles_with_the_diagnosis(tmp_path):
    # the default (20) without a settings entry; the run itself with a spec's own limit (the
    # same count either way, and 20 failing solves cost 12 s of the suite)
    assert written(tmp_path, "pen_upright", objects=("marker=0,1", "tip=2"))[1] \
        .settings.run.max_infeasible_cycles == 20
    limit = 6
    path, goc = written(tmp_path, "pen_upright", objects=("marker=0,1", "tip=2"),
                        settings=f"settings:\n  max_infeasible_cycles: {limit}\n")
    assert goc.settings.run.max_infeasible_cycles == limit
    assert static_findings(goc) == []  # only a solve shows it
    episode = run_episode(goc, KinematicWorld(), seed=0, time_limit=60.0)
    assert not episode.success
    assert episode.cycles <= limit + 1  # the first cycles are the stall
    assert episode.completion_time < 5.0
    assert f"no feasible waypoint solution for {limit} consecutive cycles" in episode.reason
    assert any(f.node == "move_marker.stage2" and f.span.file == str(path)
               for f in episode.findings)
    assert f"{path}:" in episode.reason


@pytest.mark.slow
def test_with_planners_beside_the_tracker_failed_plans_are_counted_and_diagnosed(tmp_path):
    # the cycles between two plans say nothing about the waypoints: counted per cycle, the
    # count fell back to 0 and an infeasible spec ran to its limit (trial 14, F2); and each
    # cycle's waypoint status is that of the plan it follows, not of its last waypoints
    limit = 6
    path, goc = written(tmp_path, "pen_upright", objects=("marker=0,1", "tip=2"),
                        settings=f"settings:\n  max_infeasible_cycles: {limit}\n")
    statuses = []
    episode = run_episode(goc, KinematicWorld(), seed=0, time_limit=60.0, clock="honest",
                          planners="thread",
                          on_cycle=lambda o, c: statuses.append(c.waypoint_status))
    # after `limit` failed plans, or sooner when the arms stood still for the stall's 40
    # cycles meanwhile (then too the plans' failure is the reason, not the tracking)
    assert re.search(r"no feasible waypoint solution for \d+ consecutive plans|no agent moved "
                     r"and no node completed for \d+ cycles, and the last \d+ plans found no "
                     r"feasible waypoint solution", episode.reason)
    assert "the waypoint problem is solved" not in episode.reason
    assert any(f.node == "move_marker.stage2" for f in episode.findings)
    assert statuses and SolveStatus.SOLVED not in statuses


class _Stuck(KinematicWorld):
    """A world whose arm ignores every command (its tracking never gets anywhere)."""

    def command(self, commands) -> None:
        return None


def test_a_run_that_stops_moving_ends_with_the_unmet_constraints(tmp_path):
    path, goc = written(tmp_path, "two_on_one")
    episode = run_episode(goc, _Stuck(), seed=0, time_limit=60.0)
    assert not episode.success
    limit = 2 * goc.settings.run.max_infeasible_cycles
    assert episode.cycles == limit  # counted in cycles, not seconds
    assert episode.reason.startswith(f"no progress for {limit} cycles")
    # the first node it works towards, located in the spec
    assert f"{path}:" in episode.reason and "move_kp0.approach1 (waypoint)" in episode.reason


SIDE_BY_SIDE = """
task: side_by_side
agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}
objects:
  red:  {shape: box, size: [0.05, 0.05, 0.05], position: [0.37, -0.26, 0.025]}
  blue: {shape: box, size: [0.05, 0.05, 0.05], position: [0.37, 0.26, 0.025]}
plan:
  - {id: red_down, action: pick_place, args: [left, red, [0.42, -0.07, 0.025]]}
  - {id: blue_down, action: pick_place, args: [right, blue, [0.42, 0.07, 0.025]]}
order:
  - red_down.put = blue_down.put
"""


@pytest.mark.slow
def test_a_run_out_of_time_names_its_give_way_livelock_and_the_unmet_relations():
    """Two puts reached together 14 cm apart: the open grippers (15 cm across) cannot be
    there at once, so one arm keeps giving way to the other until the time limit. The
    reason says so, and names the relation not reached at its spec line - not just "time
    limit reached" (a user written task, session 8)."""
    goc = compile_spec(parse_spec_text(SIDE_BY_SIDE, "side.yaml", "yaml"))
    r = run_episode(goc, KinematicWorld(), seed=0, time_limit=10)
    assert not r.success
    head, *lines = r.reason.splitlines()
    assert head == "time limit reached:"
    assert any(line.startswith("right gave way to left") and "at red_down.put" in line
               for line in lines), r.reason
    assert any("blue_down.put (waypoint): `at(o.center, target)` not reached" in line
               for line in lines), r.reason


@pytest.mark.slow
def test_arms_whose_bodies_would_collide_at_a_meeting_are_named_as_the_conflict():
    """std's hand-over mirrored (right gives, holding the bar's far end; left takes the near
    end): every node can hold alone, but left's wrist would come down over right's forearm
    (with collision avoidance off the run has them 3 cm inside each other). The report says
    the arms' bodies are the conflict, and where - not only "they conflict between nodes"."""
    spec = (Path(__file__).resolve().parents[2] / "specs" / "std" / "handover.yaml").read_text()
    for a, b in (("[[0.38, 0.42], [-0.27, -0.23], 0.02]", "[[0.38, 0.42], [0.23, 0.27], 0.02]"),
                 ("[left, right, bar,", "[right, left, bar,"),
                 ("[right, bar, [0.40, 0.25, 0.02]]", "[left, bar, [0.40, -0.25, 0.02]]"),
                 ("[0.40, 0.25, 0.02], 0.02)", "[0.40, -0.25, 0.02], 0.02)")):
        assert a in spec
        spec = spec.replace(a, b)
    goc = compile_spec(parse_spec_text(spec, "mirror.yaml", "yaml"))
    r = run_episode(goc, KinematicWorld(), seed=0, time_limit=10)
    assert not r.success and "conflict between nodes" in r.reason
    assert "arms cannot both be where give.exchange, give.meet put them" in r.reason, r.reason


# Trial 14's bucket brigade: three arms in a row on one side of the table pass a bar down
# the row. The first hand-over cannot be done by these arms' bodies (the taker's wrist comes
# down over the giver's); the second, on its own, can.
BRIGADE = """
task: brigade3
agents:
  a1: {kind: ur5e, base: [0.0, -0.6, 0.0], start: [0.30, -0.45, 0.30]}
  a2: {kind: ur5e, base: [0.0, 0.0, 0.0], start: [0.30, 0.0, 0.30]}
  a3: {kind: ur5e, base: [0.0, 0.6, 0.0], start: [0.30, 0.45, 0.30]}
objects:
  bar:
    shape: box
    size: [0.30, 0.04, 0.04]
    position: [0.42, -0.40, 0.02]
    keypoints: {center: [0, 0, 0], near_end: [-0.12, 0, 0], far_end: [0.12, 0, 0]}
actions:
  - name: hand_on
    params: ['?a: agent', '?b: agent', 'o: object', 'meet: vector', 'take: keypoint']
    stages:
      - name: meet
        agents: ['?a', '?b']
        path: ['holding(?a, o)']
        waypoint: ['at(o.center, meet)', 'offset(?b.ee, take, [0, 0, 0.08])']
      - name: exchange
        agents: ['?a', '?b']
        path: ['holding(?a, o)']
        waypoint: ['at(o.center, meet)', 'at(?b.ee, take)']
        release: ['?a: o']
        grasp: ['?b: o']
plan:
  - {id: h1, action: handover,
     args: [a1, a2, bar, [0.45, -0.30, 0.20], bar.near_end, bar.far_end]}
  - {id: h2, action: hand_on, args: [a2, a3, bar, [0.45, 0.30, 0.20], bar.near_end],
     after: [h1]}
  - {id: down, action: place, args: [a3, bar, [0.40, 0.45, 0.02]], after: [h2]}
settings:
  min_agent_distance: 0.09
"""


@pytest.mark.slow
def test_of_two_meetings_the_one_whose_bodies_conflict_is_named():
    goc = compile_spec(parse_spec_text(BRIGADE, "brigade.yaml", "yaml"))
    r = run_episode(goc, KinematicWorld(), seed=0, time_limit=10)
    assert not r.success
    named = re.search(r"arms cannot both be where (.*?) put them", r.reason)
    assert named, r.reason
    assert "h1." in named.group(1) and "h2." not in named.group(1), r.reason


def test_a_run_out_of_time_names_a_node_that_kept_reopening():
    """A grasp that keeps losing its object (a hand-over that drops the bar in PyBullet
    re-grasped 39 times until the time limit): the reason counts the re-openings and gives
    the last one's cause; fewer than three are not worth a line."""
    from gocmpc.mpc.controller import Controller
    from gocmpc.mpc.events import Event, EventKind
    from gocmpc.mpc.runner import _time_limit_reason

    goc = compile_spec(parse_spec_text(SIDE_BY_SIDE, "side.yaml", "yaml"))
    obs = KinematicWorld().start(goc.sample_scene(0))
    c = Controller(goc)
    c.step(obs)
    lost = [Event(t, EventKind.REOPEN, "red_down.grasp", "left", f"holding broken at {t}")
            for t in (1.0, 2.0, 3.0)]
    once = [Event(4.0, EventKind.REOPEN, "blue_down.grasp", "right", "knocked")]
    head, *lines = _time_limit_reason(c, goc, obs, lost + once).splitlines()
    assert head == "time limit reached:"
    assert "red_down.grasp re-opened 3 times (the last: holding broken at 3.0)" in lines
    assert not any("blue_down.grasp re-opened" in line for line in lines)


@pytest.mark.slow
def test_a_stall_names_the_object_in_the_way():
    """A row of three blocks 10 cm apart (a user-written task, session 9): the last block
    cannot come down between its placed neighbours, collision avoidance holding it 3 cm
    off them. The stall reason names which held object stands how close to which."""
    text = (Path(__file__).resolve().parents[2] / "specs" / "examples"
            / "three_arm_row.yaml").read_text()
    for old, new in (("[0.34, 0.0", "[0.36, 0.0"), ("[0.47, 0.0", "[0.46, 0.0"),
                     ("[0.60, 0.0", "[0.56, 0.0")):
        assert old in text
        text = text.replace(old, new)
    goc = compile_spec(parse_spec_text(text, "row.yaml", "yaml"))
    r = run_episode(goc, KinematicWorld(), seed=0, time_limit=30)
    assert not r.success and r.reason.startswith("no progress for")
    named = [line for line in r.reason.splitlines() if " (held) is " in line]
    assert named, r.reason
    assert any(f"from {o} " in named[0] for o in ("red", "blue", "green")), named


def test_a_keypoint_beyond_its_agents_reach_is_named_with_the_distances():
    text = """
task: far
agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
objects:
  green: {shape: box, size: [0.05, 0.05, 0.05], position: [0.40, 0.60, 0.025]}
plan:
  - {id: move, action: pick_place, args: [left, green, [0.32, -0.25, 0.025]]}
"""
    goc = compile_spec(parse_spec_text(text, "far.yaml", "yaml"))
    findings = check_feasibility(goc)
    grasp = [f for f in findings if f.node == "move.grasp"]
    assert grasp and "green.center is 1.17 m from left's base, beyond its reach (0.85 m)" \
        in grasp[0].message()
    # within reach, nothing is said about it
    near = compile_spec(parse_spec_text(text.replace("0.60, 0.025", "0.10, 0.025"),
                                        "near.yaml", "yaml"))
    assert not any("beyond its reach" in f.message() for f in check_feasibility(near))


FAR_BIN = """task: far_bin
agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
objects:
  red: {shape: box, size: [0.05, 0.05, 0.05], position: [0.35, -0.25, 0.025]}
  bin: {shape: box, size: [0.1, 0.1, 0.02], position: [0.35, 0.45, 0.01], fixed: true}
plan:
  - {id: move, action: pick_place, args: [left, red, 'bin.center + [0, 0, 0.035]']}
""" + "#\n" * 40  # as long as std's pick_place is deep: its line 32 exists here too


def test_a_carry_beyond_reach_says_so_and_shows_the_library_line(tmp_path):
    """Red is in reach, the bin is not: the carry and the put read no tool, only the held
    block, and said nothing of reach (a new user's sort task with a tray out of one arm's
    reach, session 11); the caret was drawn under the spec's own line 32 (a comment here).
    The finding is shown at the plan step that bound std's action, std's line named after
    the message."""
    path = tmp_path / "far_bin.yaml"
    path.write_text(FAR_BIN)
    r = runner.invoke(app, ["validate", "--feasibility", str(path)])
    assert r.exit_code == 1
    carry = next(line for line in r.stderr.splitlines() if "move.carry (waypoint)" in line)
    assert "bin.center is 1.01 m from left's base, beyond its reach (0.85 m)" in carry
    step = next(i for i, line in enumerate(FAR_BIN.splitlines(), 1) if "id: move" in line)
    assert carry.startswith(f"{path}:{step}:") and carry.endswith("(relation at <std>:32:14)")
    assert f"{step:>5} |   - {{id: move, action: pick_place" in r.stderr
    assert "   32 | #" not in r.stderr


FAR_TRAY = """task: far_tray
agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}
objects:
  tray:   {shape: box, size: [0.30, 0.12, 0.01], position: [0.42, 0.28, 0.005], fixed: true}
  yellow: {shape: box, size: [0.05, 0.05, 0.05], position: [0.45, -0.08, 0.025]}
plan:
  - {id: y, action: pick_place, args: ['?y', yellow, 'tray.center + [-0.07, 0, 0.03]']}
"""


def test_a_variable_is_one_agent_for_all_its_stages_and_every_eligible_one_is_tried():
    # left, the first eligible arm, reaches the block but not the tray; right does both.
    # Keeping left for the carry because it did the grasp reported a false error
    goc = compile_spec(parse_spec_text(FAR_TRAY, "far_tray.yaml", "yaml"))
    assert check_feasibility(goc) == []
    # with right pinned to the grasp by the run's assignment, the tray is out of no one's
    # reach either
    assert check_feasibility(goc, assignment={"?y": "right"}) == []


def test_a_step_no_eligible_agent_can_do_is_reported_at_the_plan_step(tmp_path):
    text = FAR_TRAY.replace("[0.42, 0.28, 0.005]", "[0.42, 1.50, 0.005]")
    path = tmp_path / "far_tray.yaml"
    path.write_text(text)
    goc = compile_spec(parse_spec_text(text, str(path), "yaml"))
    findings = check_feasibility(goc)
    assert findings and {f.node for f in findings} >= {"y.put"}
    step_line = next(i for i, line in enumerate(text.splitlines(), 1) if "id: y," in line)
    for f in findings:
        # the relation is std's; the step that bound it is the author's
        assert f.span is not None and f.span.file == "<std>"
        assert f.render().startswith(f"{path}:{step_line}:"), f.render()
        assert f"(relation at <std>:{f.span.line}:" in f.render()
        # the note names the agent it was solved with, and says the other was tried too
        assert "also tried with ?y = right: no better" in f.message(), f.message()
