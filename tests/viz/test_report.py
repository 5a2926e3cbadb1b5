"""Run outputs: plots from a JSON-lines log, the Gantt bars, and saving frames."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gocmpc.viz.report import ReportError, read_log, save_frames, timeline, write_report


def _log(path, torn: bool = False):
    records = []
    for k in range(40):
        t = 0.05 * k
        events = []
        if k == 10:
            events.append({"kind": "complete", "node": "s.approach", "agent": "left",
                           "detail": ""})
        if k == 20:
            events += [{"kind": "complete", "node": "s.grasp", "agent": "left", "detail": ""},
                       {"kind": "grasp", "node": "s.grasp", "agent": "left", "detail": "red"}]
        if k == 25:
            events.append({"kind": "reopen", "node": "s.grasp", "agent": None, "detail": ""})
        if k == 30:
            events.append({"kind": "complete", "node": "j.lift", "agent": "left,right",
                           "detail": ""})
        records.append({
            "t": t, "times": {"total": 0.01 + 0.001 * (k % 5)}, "events": events,
            "measured": {"left": [0.3 + 0.01 * k, -0.3, 0.2], "right": [0.3, 0.3, 0.2 - 0.001 * k]},
            "commanded": {}, "remaining": [], "assignment": {}})
    text = "".join(json.dumps(r) + "\n" for r in records)
    path.write_text(text + ('{"t": 2.0, "ti' if torn else ""))
    return records


def test_timeline_bars_span_from_the_previous_completion(tmp_path):
    records = _log(tmp_path / "log.jsonl")
    bars, reopened = timeline(records)
    left = [b for b in bars if b.agent == "left"]
    assert [(b.node, round(b.start, 2), round(b.end, 2)) for b in left] == [
        ("s.approach", 0.0, 0.5), ("s.grasp", 0.5, 1.0), ("j.lift", 1.0, 1.5)]
    assert [b.node for b in bars if b.agent == "right"] == ["j.lift"]  # joint node: both rows
    assert reopened == [(1.25, "s.grasp")]


def test_write_report_draws_three_pngs_and_survives_a_torn_last_line(tmp_path):
    _log(tmp_path / "log.jsonl", torn=True)
    assert len(read_log(tmp_path / "log.jsonl")) == 40
    files = write_report(tmp_path / "log.jsonl")
    assert [f.name for f in files] == ["paths.png", "timeline.png", "cycle_times.png"]
    for f in files:
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f.stat().st_size > 5000


def test_empty_or_corrupt_logs_are_errors(tmp_path):
    (tmp_path / "log.jsonl").write_text("")
    with pytest.raises(ReportError):
        write_report(tmp_path / "log.jsonl")
    (tmp_path / "bad.jsonl").write_text("not json\n{}\n")
    with pytest.raises(ReportError):
        read_log(tmp_path / "bad.jsonl")


def test_save_frames_writes_a_gif(tmp_path):
    frames = [np.full((24, 32, 3), 40 * k, dtype=np.uint8) for k in range(5)]
    out = save_frames(frames, tmp_path / "run.gif", fps=5)
    assert out.exists() and out.read_bytes()[:3] == b"GIF"
    with pytest.raises(ReportError):
        save_frames([], tmp_path / "none.gif")
