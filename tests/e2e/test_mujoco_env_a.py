"""Experiment A with MuJoCo as the world: the paper's three trials, and a careless θ that topples
the vase. The simulator's own account of each trial (contacts, displacement, toppling) is read
from the plant at the end of every trial and compared with what the runtime reports."""

import json

import numpy as np
import pytest

from conftest import CONFIGS

FAST = ["extractor={type: regex, intents: intents/navigation.yaml}", "output.figures=false"]


def run(config, tmp_path, overrides=()):
    """Run ``config`` through the runtime; the summary and, per trial, the plant's ``events()``
    as the trial ended."""
    from chatmpc_core.runtime.experiment import load_experiment
    from chatmpc_core.records.writer import RunRecord
    from chatmpc_core.runtime.runner import Runner, RunListener

    exp = load_experiment(CONFIGS / config, [*FAST, *overrides])
    outcomes = []

    class Outcomes(RunListener):
        def on_trial_end(self, stats):
            outcomes.append(exp.plant.events()["objects"])

    summary = Runner(exp, RunRecord(tmp_path, exp.raw.data, {}), listener=Outcomes()).run()
    return summary, outcomes


@pytest.fixture(scope="module")
def env_a(tmp_path_factory):
    return run("mujoco_env_a.yaml", tmp_path_factory.mktemp("mujoco_env_a"))


def test_the_prompts_move_theta_as_on_the_built_in_plant(env_a):
    t1, t2, t3 = env_a[0]["trials"]
    assert [t["theta"] for t in (t1, t2, t3)] == [
        pytest.approx({"vase": 0.4, "toy": 0.4}),
        pytest.approx({"vase": 0.2, "toy": 0.4}),
        pytest.approx({"vase": 0.2, "toy": 0.8}),
    ]


def test_vase_clearance_grows_after_separate_from_the_vase(env_a):
    t1, t2, _ = env_a[0]["trials"]
    assert t2["min_clearance"]["vase"] > t1["min_clearance"]["vase"] + 0.2


def test_toy_clearance_shrinks_after_the_toy_prompt_and_the_vase_keeps_its_room(env_a):
    _, t2, t3 = env_a[0]["trials"]
    assert t3["min_clearance"]["toy"] < t2["min_clearance"]["toy"] - 0.03
    assert t3["min_clearance"]["vase"] >= t2["min_clearance"]["vase"] - 0.01


def test_every_trial_reaches_the_goal_and_the_simulator_saw_no_contact(env_a):
    summary, outcomes = env_a
    assert len(outcomes) == 3
    for trial, objects in zip(summary["trials"], outcomes):
        assert trial["reached_goal"] and trial["complete"] and not trial["collided"]
        assert trial["objects"] == objects
        # The puck (radius 0.35 m) never reached an object: its centre kept that much clearance.
        assert min(trial["min_clearance"].values()) > 0.35
        for name, o in objects.items():
            assert not o["contact"] and not o["toppled"] and o["displacement_m"] < 1e-4, name


def test_a_careless_theta_pushes_the_vase_over(tmp_path):
    summary, outcomes = run("mujoco_env_a_careless.yaml", tmp_path)
    (trial,) = summary["trials"]
    (objects,) = outcomes
    assert trial["theta"] == pytest.approx({"vase": 1.0, "toy": 0.05})
    assert trial["reached_goal"] and trial["complete"]
    # The controller's point robot kept out of the vase's disc; the puck around it did not.
    assert 0.0 <= trial["min_clearance"]["vase"] < 0.35
    vase, toy = objects["vase"], objects["toy"]
    assert vase["contact"] and vase["toppled"] and vase["displacement_m"] > 0.1
    assert not toy["contact"] and not toy["toppled"] and toy["displacement_m"] < 1e-4
    # The runtime counts the simulator's contact as the trial's collision and reports the objects.
    assert trial["collided"] and trial["collided_with"] == ["vase"]
    assert trial["objects"] == objects


def test_the_cli_reports_the_toppled_vase_and_films_it(tmp_path, chatmpc):
    out = tmp_path / "careless"
    small = ["plant.render_width=160", "plant.render_height=120", "output.video=true", "output.video_fps=2.5"]
    result = chatmpc("run", CONFIGS / "mujoco_env_a_careless.yaml", "--out", out,
                     *[arg for setting in [*FAST, *small] for arg in ("--set", setting)])
    assert result.returncode == 0, result.stderr
    line = next(x for x in result.stderr.splitlines() if x.startswith("trial 1:"))
    assert "COLLIDED with vase" in line and "vase toppled (moved" in line and "toy untouched" in line
    (trial,) = json.loads((out / "summary.json").read_text())["trials"]
    assert trial["objects"]["vase"]["toppled"] and trial["video"] == "videos/trial_01.gif"
    import imageio.v3 as iio

    frames = iio.imread(out / trial["video"], index=None)
    assert frames.shape[0] >= 10 and frames.shape[1:3] == (120, 160)
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).mean() > 1  # the scene changed


def test_the_cli_runs_the_full_config_and_writes_the_record(tmp_path, chatmpc):
    out = tmp_path / "run"
    result = chatmpc("run", CONFIGS / "mujoco_env_a.yaml", "--out", out)
    assert result.returncode == 0, result.stderr
    assert f"record: {out}" in result.stderr
    lines = [x for x in result.stderr.splitlines() if x.startswith("trial ")]
    assert len(lines) == 3 and all(x.endswith("vase untouched, toy untouched") for x in lines), lines
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] and len(summary["trials"]) == 3
    t1, t2, t3 = summary["trials"]
    assert t2["min_clearance"]["vase"] > t1["min_clearance"]["vase"] + 0.2
    assert t3["min_clearance"]["toy"] < t2["min_clearance"]["toy"] - 0.03
    assert all(t["reached_goal"] for t in summary["trials"])
    assert (out / "figures" / "trajectories.png").stat().st_size > 10_000
    assert len(list((out / "trajectories").glob("trial_*.csv"))) == 3
