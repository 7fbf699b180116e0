"""Faults never hang or corrupt a run: controllers that raise or return bad inputs, plant states
that are not finite, interpreters that raise, SIGTERM, and the summary as the run goes."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import typer

from chatmpc_core.runtime.experiment import load_experiment
from chatmpc_core.records.writer import RunRecord
from chatmpc_core.runtime.runner import MAX_CONTROLLER_FAULTS, Runner, RunListener

from conftest import CONFIGS, ROOT

DATA = Path(__file__).parents[1] / "data"


def run(tmp_path, registry, overrides=()):
    exp = load_experiment(DATA / "fake_env.yaml", ["user.prompts=[]", *overrides], registry=registry)
    return exp, Runner(exp, RunRecord(tmp_path, exp.raw.data, {})).run()


def events(out, kind=None):
    rows = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    return [r for r in rows if kind is None or r["event"] == kind]


def trajectory(out, trial):
    with open(out / "trajectories" / f"trial_{trial:02d}.csv", newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize("fault, reason", [
    ("raise", "RuntimeError: controller broke at step 3"),
    ("nan", "u is not finite"),
    ("shape", "u has shape (3,), the plant takes (2,)"),
])
def test_a_controller_fault_applies_the_safe_input_and_the_trial_goes_on(tmp_path, registry, fault, reason):
    exp, summary = run(tmp_path, registry, ["controller.type=faulty", f"controller.fault={fault}",
                                            "controller.at_steps=[3]", "runtime.trials=1"])
    [t] = summary["trials"]
    assert t["reached_goal"] and t["ended_by"] == "goal" and t["fallbacks"] == 1 and t["error"] is None
    [ev] = events(tmp_path, "controller_fault")
    assert ev["step"] == 3 and reason in ev["error"] and ev["fallback"] == "safe_input"
    rows = trajectory(tmp_path, 1)
    assert rows[3]["fallback"] == "controller_fault" and (rows[3]["u0"], rows[3]["u1"]) == ("0.0", "0.0")
    assert rows[2]["fallback"] == rows[4]["fallback"] == ""
    assert all(np.isfinite(float(v)) for r in rows for k, v in r.items() if k != "fallback")
    assert summary["complete"] and summary["errors"] == []


def test_a_controller_that_keeps_raising_ends_each_trial_with_an_error(tmp_path, registry):
    steps = list(range(5, 5 + MAX_CONTROLLER_FAULTS))
    exp, summary = run(tmp_path, registry, ["controller.type=faulty", f"controller.at_steps={steps}"])
    assert summary["complete"] and len(summary["trials"]) == 3
    for t in summary["trials"]:
        assert t["ended_by"] == "error" and not t["complete"] and t["steps"] == steps[-1] + 1
        assert f"faulted {MAX_CONTROLLER_FAULTS} steps in a row" in t["error"]
        assert t["fallbacks"] == MAX_CONTROLLER_FAULTS
    assert [e["trial"] for e in summary["errors"]] == [1, 2, 3]
    assert len(events(tmp_path, "error")) == 3
    assert json.loads((tmp_path / "summary.json").read_text())["errors"] == summary["errors"]


@pytest.mark.filterwarnings("ignore:overflow encountered")
def test_a_plant_state_that_is_not_finite_ends_the_trial(tmp_path, registry):
    exp, summary = run(tmp_path, registry, ["controller.type=faulty", "controller.fault=huge",
                                            f"controller.at_steps={list(range(80))}", "runtime.trials=1"])
    [t] = summary["trials"]
    assert t["ended_by"] == "error" and "not finite" in t["error"]
    [err] = events(tmp_path, "error")
    assert err["step"] == t["steps"]
    rows = trajectory(tmp_path, 1)
    assert len(rows) == t["steps"]  # the rows hold the finite states only
    assert all(np.isfinite(float(r["x0"])) and np.isfinite(float(r["x2"])) for r in rows)
    assert json.loads(json.dumps(summary, allow_nan=False))  # strict JSON


def test_an_initial_state_that_is_not_finite_ends_the_trial_before_the_controller_sees_it(tmp_path, registry):
    exp = load_experiment(DATA / "fake_env.yaml", ["user.prompts=[]", "runtime.trials=2"], registry=registry)
    exp.plant.reset = lambda: np.array([np.nan, -5.0, 0.0, 0.0])
    summary = Runner(exp, RunRecord(tmp_path, exp.raw.data, {})).run()
    assert [t["ended_by"] for t in summary["trials"]] == ["error", "error"]
    assert all(t["steps"] == 0 and "initial state is not finite" in t["error"] for t in summary["trials"])
    assert exp.controller.calls == [] and summary["complete"]
    assert "NaN" not in (tmp_path / "summary.json").read_text()


def test_run_exits_1_with_the_record_written_when_a_trial_failed(tmp_path, registry):
    from chatmpc_core.cli.app import _execute

    exp = load_experiment(DATA / "fake_env.yaml", ["controller.type=faulty", "controller.at_steps=[0, 1, 2]",
                                                   "runtime.trials=1"], registry=registry)
    with pytest.raises(typer.Exit) as exit_info:
        _execute(exp, tmp_path, quiet=True)
    assert exit_info.value.exit_code == 1
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["complete"] and summary["errors"][0]["trial"] == 1


def test_the_worker_survives_an_interpreter_that_raises(tmp_path, registry):
    exp = load_experiment(DATA / "fake_env.yaml", registry=registry)

    def broken(prompt):
        raise RuntimeError("interpreter broke")

    exp.interpreter.interpret = broken
    summary = Runner(exp, RunRecord(tmp_path, exp.raw.data, {})).run()
    assert summary["complete"] and len(summary["trials"]) == 3
    [interp] = events(tmp_path, "interpretation")
    assert not interp["understood"] and interp["error"] == "RuntimeError: interpreter broke"
    assert "could not interpret" in interp["reply"] and interp["theta_after"] == {"gain": 0.5}
    assert [t["theta"] for t in summary["trials"]] == [{"gain": 0.5}] * 3


def test_an_extractor_naming_an_unknown_parameter_changes_nothing_and_the_run_ends(tmp_path, registry):
    exp, summary = run(tmp_path, registry, ["extractor.type=bad_marker",
                                            "user.prompts=[{trial: 1, step: 3, text: hello}, {trial: 2, text: hi}]"])
    assert summary["complete"] and all(t["theta"] == {"gain": 0.5} for t in summary["trials"])
    for interp in events(tmp_path, "interpretation"):
        assert interp["theta_after"] == {"gain": 0.5}


def test_a_failing_user_leaves_an_error_event_and_a_summary(tmp_path, registry):
    exp = load_experiment(DATA / "fake_env.yaml", registry=registry)

    def observe(obs):
        if obs.trial == 2 and obs.step == 3:
            raise RuntimeError("user broke")
        return []

    exp.user.observe = observe
    with pytest.raises(RuntimeError):
        Runner(exp, RunRecord(tmp_path, exp.raw.data, {})).run()
    assert events(tmp_path)[-1]["event"] == "error" and "user broke" in events(tmp_path)[-1]["error"]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert not summary["complete"] and summary["trials"][0]["complete"] and len(summary["trials"]) == 2


def test_the_summary_is_rewritten_while_a_trial_runs(tmp_path, registry):
    seen = []

    class Peek(RunListener):
        def on_step(self, frame):
            if frame.step == 140 and frame.u is not None:
                seen.append(json.loads((tmp_path / "summary.json").read_text()))

    exp = load_experiment(
        DATA / "fake_env.yaml",
        ["user.prompts=[]", "runtime.trials=1", "runtime.realtime=true", "plant.dt=0.01",
         "runtime.max_steps=150", "runtime.stop_at_goal=false"],
        registry=registry,
    )
    Runner(exp, RunRecord(tmp_path, exp.raw.data, {}), listener=Peek()).run()
    [during] = seen
    assert not during["complete"] and not during["trials"][0]["complete"]
    assert during["trials"][0]["steps"] > 1  # written after the first step, and again after a second


def test_the_cli_repro_with_no_parameters_ends(chatmpc, tmp_path):
    out = tmp_path / "run"
    result = chatmpc("run", CONFIGS / "navigation_env_a_regex.yaml", "--out", out, "-q",
                     "--set", "environment.obstacles=[]", "--set", "runtime.max_steps=12",
                     "--set", "output.figures=false")
    assert result.returncode == 0, result.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] and len(summary["trials"]) == 3
    assert all(not e["understood"] for e in events(out, "interpretation"))


def test_sigterm_is_handled_like_ctrl_c(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "chatmpc_core.cli.app", "run", str(CONFIGS / "navigation_env_a_regex.yaml"),
         "--out", str(out), "-q", "--set", "runtime.realtime=true", "--set", "output.figures=false"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env={**os.environ},
    )
    try:
        csv_path = out / "trajectories" / "trial_01.csv"
        deadline = time.monotonic() + 120
        while not (csv_path.exists() and len(csv_path.read_text().splitlines()) >= 4):
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read() if proc.poll() else "slow"
            time.sleep(0.1)
        proc.send_signal(signal.SIGTERM)
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "interrupted" in stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] and not summary["complete"]
    assert events(out)[-1]["event"] == "interrupted"
    rows = trajectory(out, 1)
    assert len(rows) >= 3 and all(len(r) == len(rows[0]) and r["step"] for r in rows)
    assert [int(r["step"]) for r in rows] == list(range(len(rows)))
