"""Two time scales, the run record, and interruptions."""

import json
import threading
import time
from pathlib import Path

import pytest

from chatmpc_core.runtime.experiment import load_experiment
from chatmpc_core.records.writer import RunRecord
from chatmpc_core.runtime.runner import InterpreterWorker, Runner

DATA = Path(__file__).parents[1] / "data"


def run(tmp_path, registry, overrides=()):
    exp = load_experiment(DATA / "fake_env.yaml", list(overrides), registry=registry)
    return exp, Runner(exp, RunRecord(tmp_path, exp.raw.data, {})).run()


def events(tmp_path):
    return [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]


def test_trials_record_and_summary(tmp_path, registry):
    exp, summary = run(tmp_path, registry)
    assert summary["complete"] and len(summary["trials"]) == 3
    t1, t2, t3 = summary["trials"]
    assert t1["theta"] == {"gain": 0.5} and t2["theta"] == t3["theta"] == pytest.approx({"gain": 0.7})
    assert t2["prompts"] == ["faster please"] and t3["prompts"] == []
    for t in summary["trials"]:
        assert t["reached_goal"] and not t["collided"]
        assert set(t["min_distance"]) == {"vase"} and t["steps"] > 0
        assert set(t["solve_time_ms"]) == {"median", "p90", "max"}
    assert t2["steps"] < t1["steps"]  # a higher gain arrives sooner
    assert json.loads((tmp_path / "summary.json").read_text()) == json.loads(json.dumps(summary))
    kinds = [e["event"] for e in events(tmp_path)]
    assert kinds.count("trial_start") == 3 and "interpretation" in kinds
    [interp] = [e for e in events(tmp_path) if e["event"] == "interpretation"]
    assert interp["marker"] == {"gain": 1} and interp["theta_before"] == {"gain": 0.5}
    assert interp["reply"].startswith("Pushing harder")
    rows = (tmp_path / "trajectories" / "trial_01.csv").read_text().splitlines()
    assert rows[0].startswith("step,time,x0,x1,x2,x3,px,py,u0,u1,theta_gain")
    assert len(rows) == t1["steps"] + 1
    assert (tmp_path / "config.yaml").exists()
    versions = json.loads((tmp_path / "versions.json").read_text())
    assert versions["packages"]["numpy"] and versions["python"]


def test_a_prompt_during_a_trial_applies_from_the_next_step(tmp_path, registry):
    exp, summary = run(
        tmp_path, registry, ["user.prompts=[{trial: 1, step: 10, text: faster}]", "runtime.trials=1"]
    )
    gains = exp.controller.calls
    assert gains[:11] == [0.5] * 11 and gains[11] == pytest.approx(0.7)
    [interp] = [e for e in events(tmp_path) if e["event"] == "interpretation"]
    assert interp["step"] == 11  # applied at the step after the prompt (said at step 10)


def test_the_control_loop_does_not_wait_for_a_slow_interpreter(tmp_path, registry):
    exp = load_experiment(
        DATA / "fake_env.yaml",
        ["user.prompts=[{trial: 1, step: 2, text: faster}]", "runtime.trials=1", "runtime.realtime=true",
         "plant.dt=0.01", "runtime.max_steps=40", "runtime.stop_at_goal=false"],
        registry=registry,
    )
    original = exp.interpreter.interpret

    def slow(prompt):
        time.sleep(0.1)  # ten control steps
        return original(prompt)

    runner = Runner(exp, RunRecord(tmp_path, exp.raw.data, {}))
    runner.worker.close()
    runner.worker = InterpreterWorker(slow)
    start = time.perf_counter()
    runner.run()
    elapsed = time.perf_counter() - start
    gains = exp.controller.calls
    assert len(gains) == 40 and elapsed < 1.0
    first = gains.index(pytest.approx(0.7))
    assert first >= 8  # the loop went on with the old θ while the interpreter thought
    [interp] = [e for e in events(tmp_path) if e["event"] == "interpretation"]
    assert interp["step"] == first


def test_realtime_pacing_takes_one_step_per_dt(tmp_path, registry):
    exp = load_experiment(
        DATA / "fake_env.yaml",
        ["runtime.trials=1", "runtime.realtime=true", "plant.dt=0.01", "runtime.max_steps=30",
         "runtime.stop_at_goal=false", "user.prompts=[]"],
        registry=registry,
    )
    start = time.perf_counter()
    Runner(exp, RunRecord(tmp_path, exp.raw.data, {})).run()
    assert time.perf_counter() - start >= 0.29


def test_an_interrupted_run_leaves_a_readable_record(tmp_path, registry):
    exp = load_experiment(
        DATA / "fake_env.yaml", ["user.type=interrupting", "user.at_step=5", "user.trial=2"], registry=registry
    )
    with pytest.raises(KeyboardInterrupt):
        Runner(exp, RunRecord(tmp_path, exp.raw.data, {})).run()
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["interrupted"] and not summary["complete"]
    assert summary["trials"][0]["complete"] and summary["trials"][0]["reached_goal"]
    assert not summary["trials"][1]["complete"]
    assert events(tmp_path)[-1]["event"] == "interrupted"
    assert len((tmp_path / "trajectories" / "trial_02.csv").read_text().splitlines()) == 6


def test_worker_keeps_submission_order():
    seen = []

    def interpret(prompt):
        time.sleep(0.01 if prompt == "a" else 0)
        seen.append(prompt)
        return prompt

    worker = InterpreterWorker(interpret)
    tickets = [worker.submit(p) for p in "abc"]
    assert worker.take(tickets) == ["a", "b", "c"]
    assert worker.take_ready() == []
    worker.close()
    assert threading.active_count() >= 1


def test_simulated_users_are_told_theta_before_each_trial(tmp_path, registry):
    """A tolerance user speaks about the θ the controller runs with, until it is satisfied."""
    exp = load_experiment(
        DATA / "fake_env.yaml",
        ["runtime.trials=12", "user.type=tolerance", "user.theta_star=1.3", "user.epsilon=0.05",
         "user.templates={gain: {'1': [faster please], '-1': [slower please]}}"],
        registry=registry,
    )
    summary = Runner(exp, RunRecord(tmp_path, exp.raw.data, {})).run()
    gains = [t["theta"]["gain"] for t in summary["trials"]]
    # It speaks before every trial while θ is outside its tolerance (0.5 → 0.7 before trial 1).
    assert gains == pytest.approx([0.7, 0.9, 1.1, 1.3])
    assert [t["prompts"] for t in summary["trials"]] == [["faster please"]] * 4
    assert abs(exp.interpreter.theta["gain"] - 1.3) <= 0.05
