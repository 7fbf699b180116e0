"""Environment A with the robust law and standing requests (configs/navigation_env_a_robust.yaml),
through its bundled SBERT extractor, the CBF-MPC and the runtime: the "Done when" of the robust
law and of numeric requests. (The coupled case is measured by configs/sweeps/noisy_users.yaml.)"""

import json

import pytest

from conftest import CONFIGS

SEQUENCE = ["Separate from the vase."] * 2 + ["You can approach the vase."] + ["Separate from the vase."] * 4


def vase_after(config, prompts):
    from chatmpc_core.runtime.experiment import load_experiment

    interpreter = load_experiment(CONFIGS / config).interpreter
    seen = []
    for p in prompts:
        result = interpreter.interpret(p)
        seen.append((result.marker["vase"], result.theta_after["vase"]))
    return seen


def test_a_prompt_read_the_wrong_way_is_taken_back():
    robust = vase_after("navigation_env_a_robust.yaml", SEQUENCE)
    paper = vase_after("navigation_env_a.yaml", SEQUENCE)
    assert [m for m, _ in robust] == [-1, -1, +1, -1, -1, -1, -1]  # the extractor's signs
    after_two = robust[1][1]
    assert after_two == pytest.approx(0.1)
    assert robust[-1][1] <= after_two / 2  # the robust law: 0.0125
    assert paper[-1][1] == pytest.approx(0.0707, abs=1e-4)  # the paper's law: 0.071


@pytest.fixture(scope="module")
def standing_run(tmp_path_factory):
    from chatmpc_core.records.writer import RunRecord
    from chatmpc_core.runtime.experiment import load_experiment
    from chatmpc_core.runtime.runner import Runner

    out = tmp_path_factory.mktemp("robust")
    exp = load_experiment(CONFIGS / "navigation_env_a_robust.yaml", ["output.figures=false"])
    summary = Runner(exp, RunRecord(out, exp.raw.data, {})).run()
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    return summary, events


def test_keep_at_least_1_5_m_holds_from_trial_3_on_without_repeating_it(standing_run):
    summary, events = standing_run
    trials = summary["trials"]
    assert len(trials) == 5 and [t["prompts"] for t in trials] == [[], ["Keep at least 1.5 m between you and the vase."], [], [], []]
    clearance = [t["min_clearance"]["vase"] for t in trials]
    assert clearance[1] < 1.5  # one sign step alone: 1.26 m
    assert all(c >= 1.5 for c in clearance[2:])
    assert not any(t["collided"] for t in trials) and all(t["reached_goal"] for t in trials)


def test_the_replies_say_the_target_and_whether_each_trial_met_it(standing_run):
    _, events = standing_run
    said = next(e for e in events if e["event"] == "interpretation")
    assert "clearance to the vase ≥ 1.50 m as a standing request" in said["reply"]
    assert said["targets"]["vase"]["lower"] == 1.5
    reports = [e for e in events if e["event"] == "standing_targets"]
    assert [r["trial"] for r in reports] == [2, 3, 4, 5]
    assert "not met yet" in reports[0]["reply"] and reports[0]["theta_after"]["vase"] < 0.2
    assert all("meets ≥ 1.50 m" in r["reply"] for r in reports[1:])
