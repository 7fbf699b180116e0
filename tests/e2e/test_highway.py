"""Experiment B on highway-env end to end (``chatmpc run configs/highway_case1.yaml``): without a
report the car crashes into the missed car (highway-env's own crash flag), with "there is an
obstacle on the right front!" during the drive it passes and reaches the goal. One seed here;
docs/simulators.md reports three seeds of both cases."""

import json

import numpy as np

from conftest import CONFIGS


def test_highway_case1_crash_without_report_safe_with_it(chatmpc, tmp_path):
    out = tmp_path / "run"
    result = chatmpc("run", CONFIGS / "highway_case1.yaml", "--out", out, "--set", "output.video=true",
                     "--set", "output.figures=false")
    assert result.returncode == 0, result.stderr
    silent, reported = json.loads((out / "summary.json").read_text())["trials"]
    # Trial 1: highway-env says the car hit the missed one; the core's disc check alone would not
    # (the car's centre stays 4.9 m from it: the cars' rectangles touch first).
    assert silent["prompts_during"] == [] and silent["collided_with"] == ["unrecognized"]
    assert not silent["reached_goal"] and silent["min_distance"]["unrecognized"] > 2.5
    assert silent["objects"]["unrecognized"]["contact"] and not silent["objects"]["recognized"]["contact"]
    assert silent["objects"]["unrecognized"]["displacement_m"] > 0  # the crash pushed it
    # Trial 2: the report during the drive places the right-front disc; the car passes safely.
    assert reported["prompts_during"] == ["there is an obstacle on the right front!"]
    assert reported["theta_final"]["right_front"] == 1.0
    assert reported["reached_goal"] and not reported["collided"] and reported["ended_by"] == "goal"
    assert not any(o["contact"] for o in reported["objects"].values())
    # The console line shows what the simulator said.
    assert "COLLIDED with unrecognized" in result.stderr
    assert "unrecognized touched (moved" in result.stderr and "recognized untouched" in result.stderr
    # The video of each trial, written inside the record's folder.
    import imageio.v3 as iio

    for trial in (silent, reported):
        assert trial["video"] == f"videos/trial_{trial['index']:02d}.gif"
        frames = iio.imread(out / trial["video"], index=None)
        assert frames.shape[0] > 50 and frames.shape[2] == 360  # 720 px halved to fit video_width 480 and frames.shape[3] in (3, 4)
        assert np.ptp(frames[..., :3]) > 100  # the road, its lines and the cars
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    assert [e["path"] for e in events if e["event"] == "video"] == ["videos/trial_01.gif", "videos/trial_02.gif"]
