"""rerun recordings (live run and replay) and MCAP export of a short kinematic run, read back
with each format's own reader."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from gocmpc_cli.main import app

SPECS = Path(__file__).resolve().parents[2] / "specs"
runner = CliRunner()
pytestmark = pytest.mark.slow  # closed-loop runs


def cli(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def kinematic_run(tmp_path_factory) -> tuple[Path, Path]:
    """Block stacking in the kinematic world, logged to an .rrd file as it runs: its first
    3 s (60 cycles: every kind of entity is drawn by then, and nodes complete), because
    recording does not change with the run's length and the whole run costs 4x as long."""
    base = tmp_path_factory.mktemp("run")
    run_dir, rrd = base / "run", base / "live.rrd"
    result = cli("run", SPECS / "block_stacking.yaml", "--world", "kinematic", "--out",
                 run_dir, "--rerun-save", rrd, "--time-limit", 3, "--quiet")
    assert result.exit_code == 3, result.output  # 3: the time limit ended it
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["reason"].startswith("time limit")
    return run_dir, rrd


def records(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "log.jsonl").read_text().splitlines()]


def read_rrd(path: Path) -> tuple[set[str], set[int], dict[str, int]]:
    """Entity paths, the values of the ``cycle`` timeline, and rows per entity."""
    from rerun.chunk import RrdReader

    entities: set[str] = set()
    cycles: set[int] = set()
    rows: dict[str, int] = {}
    for chunk in RrdReader(str(path)).store().stream():
        entities.add(chunk.entity_path)
        if "cycle" in chunk.timeline_names:
            cycles.update(chunk.to_record_batch().column("cycle").to_pylist())
            rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    return entities, cycles, rows


EXPECTED = {"/world/arms/left/ur5e", "/world/arms/right/joints/wrist_3", "/world/agents/left", "/world/agents/right/tcp", "/world/keypoints",
            "/world/objects/red", "/world/objects/blue", "/world/objects/green",
            "/world/plan/left/waypoints", "/world/plan/left/spline", "/world/plan/right/horizon",
            "/goc", "/events", "/timing/total", "/timing/waypoints", "/timing/timing",
            "/timing/horizon"}


def test_live_recording_has_every_entity_and_one_step_per_cycle(kinematic_run):
    run_dir, rrd = kinematic_run
    recs = records(run_dir)
    entities, cycles, rows = read_rrd(rrd)
    assert EXPECTED <= entities
    assert cycles == set(range(len(recs)))
    assert len(recs) == json.loads((run_dir / "summary.json").read_text())["cycles"]
    assert rows["/timing/total"] == len(recs)
    # one text-log row per logged event of the kinds the timeline shows
    shown = sum(1 for r in recs for e in r["events"] if e["kind"] in (
        "complete", "reopen", "assign", "grasp", "release", "disabled", "solver_failure",
        "done"))
    assert rows["/events"] == shown > 0
    assert not list(rrd.parent.glob(".*.tmp"))  # the temporary file was renamed


def test_log_records_carry_what_replay_needs(kinematic_run):
    recs = records(kinematic_run[0])
    first = recs[0]
    for key in ("measured", "angles", "gripper", "keypoints", "plan", "spline", "waypoints",
                "remaining", "events", "commanded"):
        assert key in first
    # the cycle's wall times live beside the log, one line per cycle
    walls = [json.loads(x) for x in (kinematic_run[0] / "timing.jsonl").read_text().splitlines()]
    assert len(walls) == len(recs) and all("total" in w["times"] for w in walls)
    assert set(first["keypoints"]) == {"red.center", "blue.center", "green.center"}
    horizon = np.array(first["plan"]["left"])
    assert horizon.shape == (10, 3)
    assert np.allclose(horizon[0], first["commanded"]["left"], atol=1e-6)
    # waypoints are the remaining nodes: a node never appears once it is done
    for r in recs:
        for seq in r["waypoints"].values():
            assert {n for n, _ in seq} <= set(r["remaining"])
    assert any(r["waypoints"]["left"] or r["waypoints"]["right"] for r in recs)


def test_replay_writes_the_same_recording_and_survives_a_cut_log(kinematic_run, tmp_path):
    run_dir, live = kinematic_run
    out = tmp_path / "replay.rrd"
    result = cli("replay", run_dir, "--rerun-save", out, "--quiet")
    assert result.exit_code == 0, result.output
    live_entities, live_cycles, _ = read_rrd(live)
    entities, cycles, _ = read_rrd(out)
    assert entities == live_entities and cycles == live_cycles
    # a run that died mid-line: the half-written last record is dropped
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / "spec.yaml").write_text((run_dir / "spec.yaml").read_text())
    lines = (run_dir / "log.jsonl").read_text().splitlines()
    (cut / "log.jsonl").write_text("\n".join(lines[:20]) + "\n" + lines[20][:50])
    result = cli("replay", cut, "--rerun-save", tmp_path / "cut.rrd", "--quiet")
    assert result.exit_code == 0, result.output
    assert read_rrd(tmp_path / "cut.rrd")[1] == set(range(20))


def test_replay_of_a_broken_run_directory_is_a_clear_error(tmp_path):
    result = cli("replay", tmp_path, "--rerun-save", tmp_path / "x.rrd")
    assert result.exit_code == 3
    assert "no log.jsonl" in result.output and "Traceback" not in result.output
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "spec.yaml").write_text((SPECS / "block_stacking.yaml").read_text())
    (bad / "log.jsonl").write_text('{"t": 0}\nnot json\n{"t": 1}\n')
    result = cli("replay", bad, "--rerun-save", tmp_path / "y.rrd")
    assert result.exit_code == 3 and "log.jsonl:2:1: not a JSON record" in result.output
    assert not (tmp_path / "y.rrd").exists()
    result = cli("replay", bad, "--rerun-save", tmp_path / "y.txt")
    assert result.exit_code == 2 and ".rrd" in result.output


def test_mcap_export_reads_back_with_the_mcap_readers(kinematic_run, tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    def decoded(topic: str) -> list:
        with target.open("rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            return [(m, msg) for _, _, m, msg in reader.iter_decoded_messages(topics=[topic])]

    run_dir, _ = kinematic_run
    recs = records(run_dir)
    target = tmp_path / "run.mcap"
    result = cli("export", run_dir, "--mcap", target, "--quiet")
    assert result.exit_code == 0, result.output
    with target.open("rb") as f:
        summary = make_reader(f).get_summary()
    types = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    assert types["/tf"] == "tf2_msgs/msg/TFMessage"
    assert types["/tf_static"] == "tf2_msgs/msg/TFMessage"
    assert types["/left/horizon"] == types["/right/waypoints"] == "nav_msgs/msg/Path"
    assert types["/left/command"] == "geometry_msgs/msg/PoseStamped"
    assert types["/events"] == "rcl_interfaces/msg/Log"
    assert types["/timing/total"] == "std_msgs/msg/Float64"
    counts = {c.topic: summary.statistics.channel_message_counts[i]
              for i, c in summary.channels.items()}
    assert counts["/tf"] == counts["/timing/total"] == len(recs)
    assert counts["/events"] == sum(len(r["events"]) for r in recs)
    # decoded without gocmpc: the tool frames and keypoints of the 31st cycle, and its time
    message, tf = decoded("/tf")[30]
    frames = {t.child_frame_id: t.transform.translation for t in tf.transforms}
    p = frames["left/tcp"]
    assert [p.x, p.y, p.z] == pytest.approx(recs[30]["measured"]["left"], abs=1e-9)
    q = frames["red/center"]
    assert [q.x, q.y, q.z] == pytest.approx(recs[30]["keypoints"]["red.center"], abs=1e-9)
    assert message.log_time == round(recs[30]["t"] * 1e9)
    kinds = [msg.name for _, msg in decoded("/events")]
    assert kinds == [e["kind"] for r in recs for e in r["events"]]


def test_mcap_export_to_an_unwritable_place_leaves_nothing(kinematic_run, tmp_path):
    result = cli("export", kinematic_run[0], "--mcap", tmp_path / "missing" / "x.mcap")
    assert result.exit_code == 3 and "cannot write" in result.output
    assert not (tmp_path / "missing").exists()


def test_rerun_without_a_display_fails_before_the_run(tmp_path, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    result = cli("run", SPECS / "cloth_folding.yaml", "--world", "kinematic", "--out",
                 tmp_path / "run", "--rerun")
    assert result.exit_code == 3 and "needs a display" in result.output
    assert "--rerun-save" in result.output and not (tmp_path / "run").exists()


def test_a_failing_viewer_stops_logging_not_the_run(kinematic_run, tmp_path):
    from gocmpc.viz.rerun_log import RerunLog
    from gocmpc.viz.rundir import load_run

    run = load_run(kinematic_run[0])
    log = RerunLog(run.goc, save=tmp_path / "x.rrd")
    log.log_record(run.records[0])

    def closed(*args, **kwargs):
        raise RuntimeError("gRPC connection severed")

    log.rec.log = closed  # what rerun raises once a spawned viewer has been closed
    log.log_record(run.records[1])
    log.log_record(run.records[2])
    assert log.failed == "RuntimeError: gRPC connection severed"
    assert log.close() == tmp_path / "x.rrd"
    assert read_rrd(tmp_path / "x.rrd")[1] == {0}


def test_pybullet_run_records_the_urdf_arms_headless(tmp_path):
    """PyBullet, no display: the arms are the URDF posed by the measured joint states, and
    the MCAP export carries them as joint states."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    run_dir, rrd = tmp_path / "run", tmp_path / "pb.rrd"
    result = cli("run", SPECS / "cloth_folding.yaml", "--world", "pybullet", "--out", run_dir,
                 "--rerun-save", rrd, "--time-limit", 1.5, "--quiet")
    assert result.exit_code == 3, result.output  # the first 30 cycles are enough here
    recs = records(run_dir)
    assert set(recs[0]["joints"]) == {"left", "right"} and len(recs[0]["joints"]["left"]) == 6
    entities, cycles, rows = read_rrd(rrd)
    assert cycles == set(range(len(recs)))
    for arm in ("left", "right"):
        assert f"/world/arms/{arm}/ur5e" in entities  # the URDF's geometry
        assert rows[f"/world/arms/{arm}/joints/shoulder_pan"] == len(recs)
    target = tmp_path / "pb.mcap"
    assert cli("export", run_dir, "--mcap", target, "--quiet").exit_code == 0
    with target.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        states = [m for _, _, _, m in reader.iter_decoded_messages(topics=["/joint_states"])]
    assert len(states) == len(recs)
    assert states[0].name[:2] == ["left/shoulder_pan", "left/shoulder_lift"]
    assert list(states[0].position[:6]) == pytest.approx(recs[0]["joints"]["left"], abs=1e-9)
