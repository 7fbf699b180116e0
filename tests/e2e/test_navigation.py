"""Experiment A of the paper (§V-A) end to end: the three trials behave as the user asked."""

import json

import pytest

from conftest import CONFIGS


@pytest.fixture(scope="module", params=["navigation_env_a", "navigation_env_b"])
def summary(request, tmp_path_factory):
    from chatmpc_core.runtime.experiment import load_experiment
    from chatmpc_core.records.writer import RunRecord
    from chatmpc_core.runtime.runner import Runner

    out = tmp_path_factory.mktemp(request.param)
    exp = load_experiment(CONFIGS / f"{request.param}.yaml", ["output.figures=false"])
    return Runner(exp, RunRecord(out, exp.raw.data, {})).run()


def test_prompts_move_theta_as_the_paper_says(summary):
    t1, t2, t3 = summary["trials"]
    assert t1["theta"] == pytest.approx({"vase": 0.4, "toy": 0.4})
    assert t2["theta"] == pytest.approx({"vase": 0.2, "toy": 0.4})
    assert t3["theta"] == pytest.approx({"vase": 0.2, "toy": 0.8})


def test_trial_2_keeps_further_from_the_vase(summary):
    t1, t2, _ = summary["trials"]
    assert t2["min_distance"]["vase"] > t1["min_distance"]["vase"] + 0.1


def test_trial_3_comes_closer_to_the_toy_and_keeps_the_vase_distance(summary):
    _, t2, t3 = summary["trials"]
    assert t3["min_distance"]["toy"] < t2["min_distance"]["toy"] - 0.03
    assert t3["min_distance"]["vase"] >= t2["min_distance"]["vase"] - 1e-6


def test_every_trial_reaches_the_goal_without_entering_an_obstacle(summary):
    for t in summary["trials"]:
        assert t["reached_goal"] and t["complete"]
        assert not t["collided"], t["collided_with"]
        # The continuous path between samples, not only the samples, stays outside (R = 0.5).
        assert min(t["min_path_distance"].values()) > 0.5
        assert t["fallbacks"] == 0


def test_the_cli_runs_environment_a_and_writes_the_record(tmp_path, chatmpc):
    out = tmp_path / "run"
    result = chatmpc("run", CONFIGS / "navigation_env_a.yaml", "--out", out, "-q")
    assert result.returncode == 0, result.stderr
    assert f"record: {out}" in result.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] and len(summary["trials"]) == 3
    for name in ("trajectories.png", "theta.png"):
        assert (out / "figures" / name).stat().st_size > 10_000
    assert len(list((out / "trajectories").glob("trial_*.csv"))) == 3


GRAZING = [
    "plant.x0=[2.17,-5.59,0,0]",
    "environment.obstacles=[{name: vase, center: [0.69, -1.86], radius: 0.5},"
    " {name: toy, center: [0.36, -3.04], radius: 0.5}]",
    "output.figures=false",
]


@pytest.mark.parametrize("margin, path_clear", [(0.0, False), (0.05, True)])
def test_the_barrier_margin_keeps_the_path_between_samples_out(tmp_path, margin, path_clear):
    """With the paper's barrier the samples stay out but a step can cut the disc's edge."""
    from chatmpc_core.runtime.experiment import load_experiment
    from chatmpc_core.records.writer import RunRecord
    from chatmpc_core.runtime.runner import Runner

    exp = load_experiment(CONFIGS / "navigation_env_a.yaml", [*GRAZING, f"controller.margin={margin}"])
    summary = Runner(exp, RunRecord(tmp_path, exp.raw.data, {})).run()
    for t in summary["trials"]:
        assert t["reached_goal"] and min(t["min_distance"].values()) > 0.5
    clear = all(min(t["min_path_distance"].values()) > 0.5 for t in summary["trials"])
    assert clear == path_clear
    assert any(t["collided"] for t in summary["trials"]) == (not path_clear)
