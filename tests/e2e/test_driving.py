"""The two driving cases of §V-B end to end: a missed obstacle, the driver's report, the result."""

import csv
import json
import math

import pytest

from chatmpc_core.runtime.experiment import load_experiment
from chatmpc_core.records.writer import RunRecord
from chatmpc_core.runtime.runner import Runner

from conftest import CONFIGS

CASES = ["driving_case1", "driving_case2"]
SEEDS = [0, 1, 2]


def run(tmp_path, name, overrides=()):
    exp = load_experiment(CONFIGS / f"{name}.yaml", list(overrides))
    summary = Runner(exp, RunRecord(tmp_path, exp.raw.data, {})).run()
    return exp, summary


def clearance(exp, trial):
    """Closest approach of the continuous path to each obstacle's edge (m)."""
    radius = {o.name: o.radius for o in exp.environment.obstacles}
    return {name: d - radius[name] for name, d in trial["min_path_distance"].items()}


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("case", CASES)
def test_without_a_report_the_car_hits_the_missed_obstacle_with_it_drives_safely(
    tmp_path, case, seed
):
    exp, summary = run(tmp_path, case, [f"seed={seed}"])
    silent, reported = summary["trials"]
    assert silent["prompts_during"] == [] and silent["collided_with"] == ["unrecognized"]
    assert clearance(exp, silent)["recognized"] >= 1.0  # the sensors' obstacle is avoided anyway
    assert len(reported["prompts_during"]) == 1
    assert not reported["collided"] and reported["reached_goal"]
    assert min(clearance(exp, reported).values()) >= 1.0


@pytest.mark.parametrize(
    "case, theta", [("driving_case1", "front"), ("driving_case2", "right_front")]
)
def test_the_case_prompts_raise_the_papers_parameter(case, theta):
    exp = load_experiment(CONFIGS / f"{case}.yaml")
    prompt = exp.config.user.params()["prompts"][0]["text"]
    result = exp.interpreter.interpret(prompt)
    assert result.theta_after == {**{n: 0.0 for n in result.theta_before}, theta: 1.0}


def test_the_papers_numbers_do_not_divert_the_car_in_case_1(tmp_path):
    # Documented in docs/driving.md: with w_obs = 1000, ρ = 0.95 and the squared goal term
    # the report places the disc, but the goal term outweighs it and the car drives through.
    exp, summary = run(tmp_path, "driving_case1_paper")
    silent, reported = summary["trials"]
    assert "unrecognized" in silent["collided_with"]
    assert "unrecognized" in reported["collided_with"]
    assert "virtual_front" in [o.name for o in exp.controller.obstacles()]


def read_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_a_report_during_the_drive_changes_the_controller_from_the_next_step(tmp_path):
    quiet = ["runtime.trials=1", "user.prompts=[]", "runtime.max_steps=260"]
    said = ["runtime.trials=1", "user.prompts.0.trial=1", "runtime.max_steps=260"]
    run(tmp_path / "quiet", "driving_case1", quiet)
    exp, summary = run(tmp_path / "said", "driving_case1", said)
    events = [json.loads(l) for l in (tmp_path / "said" / "events.jsonl").read_text().splitlines()]
    (prompt,) = [e for e in events if e["event"] == "prompt"]
    (answer,) = [e for e in events if e["event"] == "interpretation" and e["step"] is not None]
    k = prompt["step"]
    assert answer["step"] == k + 1
    a = read_rows(tmp_path / "quiet" / "trajectories" / "trial_01.csv")
    b = read_rows(tmp_path / "said" / "trajectories" / "trial_01.csv")
    # Up to and including step k the runs are identical: same seed, same θ.
    assert [r["u0"] for r in a[: k + 1]] == [r["u0"] for r in b[: k + 1]]
    assert all(float(r["theta_front"]) == 0.0 for r in b[: k + 1])
    assert all(float(r["theta_front"]) == 1.0 for r in b[k + 1 :])
    assert a[k + 1]["u0"] != b[k + 1]["u0"]
    # The disc is placed 20 m ahead of the pose at step k + 1, when the update arrives.
    pose = [float(b[k + 1][f"x{i}"]) for i in range(3)]
    (disc,) = [o for o in exp.controller.obstacles() if o.name == "virtual_front"]
    expected = (pose[0] + 20 * math.cos(pose[2]), pose[1] + 20 * math.sin(pose[2]))
    assert disc.center == pytest.approx(expected, abs=1e-9)
    assert disc.radius == 4.0


@pytest.mark.parametrize(
    "name", ["driving_case1", "driving_case2", "driving_case1_paper", "driving_case2_paper"]
)
def test_configs_build(name):
    exp = load_experiment(CONFIGS / f"{name}.yaml")
    assert exp.config.runtime.trials == 2 and exp.config.runtime.reset_theta_each_trial
    assert [o.name for o in exp.environment.obstacles] == ["recognized", "unrecognized"]
    assert [o.name for o in exp.environment.recognized] == ["recognized"]
    paper = name.endswith("_paper")
    c = exp.controller.params
    assert (c.samples, c.horizon, c.sigma, c.temperature, c.w_obs) == (500, 50, 0.5, 1.0, 1000.0)
    assert (c.goal_cost == "squared" and c.obstacle_margin == 0.0) is paper
