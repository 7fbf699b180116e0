"""The sweep's seams: the sign-step law shared by the updaters and the vectorised engine, typed
rows, capabilities instead of plugin names, a name that cannot leave its folder, and workers
that end with the sweep's process."""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import CONFIGS, ROOT, write
from chatmpc_core import Context, Environment, Obstacle, ParameterSpec
from chatmpc_core.api.errors import ConfigError
from chatmpc_core.api.interfaces import BatchRule, ThetaUser, VectorisableUser
from chatmpc_core.sweep import LoopRow, RunInputs, UpdaterRow, load_sweep, run_task, tasks_for
from chatmpc_core.language.updating import ADDITIVE_LAW, LOG_LAW
from chatmpc_plugins.updaters.additive import AdditiveUpdater
from chatmpc_plugins.updaters.multiplicative import MultiplicativeUpdater
from chatmpc_plugins.users.simulated import DistancePreferenceUser, GradientOracleUser, ToleranceUser

SWEEP_DIR = ROOT / "chatmpc_core" / "sweep"


@settings(max_examples=60, deadline=None)
@given(
    log=st.booleans(), previous=st.booleans(), seed=st.integers(0, 2**32 - 1),
    steps=st.integers(1, 40),
)
def test_the_vectorised_law_is_the_class_update_bit_for_bit(log, previous, seed, steps):
    rng = np.random.default_rng(seed)
    n, q = 5, 3
    names = ["a", "b", "c"]
    cls, law = (MultiplicativeUpdater, LOG_LAW) if log else (AdditiveUpdater, ADDITIVE_LAW)
    assert cls.law is law
    lower, upper = (0.01, 10.0) if log else (-5.0, 5.0)
    eta0 = rng.uniform(1.1, 4, (n, q)) if log else rng.uniform(0.1, 3, (n, q))
    gamma = rng.uniform(0.1, 0.9, (n, q))
    theta = rng.uniform(0.05, 5, (n, q)) if log else rng.uniform(-4, 4, (n, q))
    flip_rule = "previous" if previous else "last_nonzero"
    updaters, states = [], []
    for j in range(n):
        specs = [ParameterSpec(nm, float(theta[j, i]), lower, upper) for i, nm in enumerate(names)]
        up = cls(cls.Params(eta0=dict(zip(names, eta0[j])), gamma=dict(zip(names, gamma[j])), flip_rule=flip_rule), Context())
        updaters.append(up)
        states.append(up.initial(specs))
    eta, last = eta0.copy(), np.zeros((n, q), dtype=np.int64)
    lo, hi = np.full((n, q), lower), np.full((n, q), upper)
    for _ in range(steps):
        s = rng.integers(-1, 2, (n, q))
        theta, eta, last, _ = law.batch(theta, eta, last, s, gamma, lo, hi, previous)
        for j in range(n):
            states[j] = updaters[j].update(states[j], dict(zip(names, s[j].tolist())))
    for j in range(n):
        assert [states[j].theta[nm] for nm in names] == theta[j].tolist()
        assert [states[j].eta[nm] for nm in names] == eta[j].tolist()
        assert [states[j].last_sign[nm] for nm in names] == last[j].tolist()


def test_users_declare_their_capabilities():
    params = ToleranceUser.Params(theta_star=1.0, epsilon=0.1, choose="cycle", p_wrong=0.2)
    assert ToleranceUser.batch_rule(params) == BatchRule(2, "cycle", 0.0, 0.2)
    assert GradientOracleUser.batch_rule(GradientOracleUser.Params(theta_star=1.0)).assumption == 1
    context = Context(parameters=(ParameterSpec("vase", 0.4), ParameterSpec("toy", 0.4)))
    assert isinstance(ToleranceUser(params, context), VectorisableUser)
    assert issubclass(DistancePreferenceUser, ThetaUser)
    env = Context(environment=Environment(obstacles=(Obstacle("vase", (0.0, 0.0), 0.3),)),
                  parameters=(ParameterSpec("vase", 0.4),))
    watcher = DistancePreferenceUser(DistancePreferenceUser.Params(preferences={"vase": {"at_least": 1.0}}), env)
    assert not isinstance(watcher, VectorisableUser)


def test_the_core_sweep_names_no_plugin_and_probes_no_component():
    text = "\n".join(p.read_text(encoding="utf-8") for p in sorted(SWEEP_DIR.glob("*.py")))
    for name in ("gradient_oracle", "tolerance", "distance_preference", "multiplicative", "regex", "cbf_mpc"):
        assert not re.search(rf"""["']{name}["']""", text), name
    assert "getattr(" not in text and "hasattr(" not in text and "vars(" not in text
    assert "LogStepMixin" not in text and " is SignStepUpdater" not in text
    for path in SWEEP_DIR.glob("*.py"):
        assert len(path.read_text(encoding="utf-8").splitlines()) <= 500, path.name


THEORY = """
name: seams
seed: 3
parameters: [vase, toy]
user: {type: tolerance}
theta0: {uniform: [-5, 5]}
theta_star: {uniform: [-5, 5]}
epsilon: 0.1
eta0: 1.0
gamma: 0.5
max_rounds: 200
draws: 4
"""


def test_runs_and_rows_are_typed_and_their_json_is_the_results_format(tmp_path):
    sweep = load_sweep(write(tmp_path / "s.yaml", THEORY))
    run = sweep.runs[0]
    assert isinstance(run.inputs, RunInputs) and run.inputs.names == ["vase", "toy"]
    data = run.inputs.as_dict()
    assert list(data)[:6] == ["kind", "block", "cell", "user", "extractor", "updater"]
    assert data["bounds"] == {"vase": [None, None], "toy": [None, None]} and data["record_errors"] is True
    [task] = tasks_for(sweep, sweep.runs)
    rows = run_task(task)
    assert all(isinstance(r, UpdaterRow) for r in rows)
    row = rows[0].as_dict()
    assert row["key"] == run.key and row["inputs"] == data and isinstance(row["bound_corrected"], int)
    assert json.loads(json.dumps(row)) == row
    loop = LoopRow(run.key, run.inputs, 1, 1, 1, True, {}, 0, False)
    assert loop.as_dict()["bound_corrected"] is None


@pytest.mark.parametrize("name", ["../up", "a/b", "/abs", "..", "c:\\\\x"])
def test_a_sweep_name_cannot_leave_its_folder(tmp_path, chatmpc, name):
    bad = write(tmp_path / "bad.yaml", f"name: '{name}'\n" + THEORY.replace("name: seams\n", ""))
    with pytest.raises(ConfigError) as err:
        load_sweep(bad)
    assert "name" in str(err.value)
    if name == "../up":
        result = chatmpc("sweep", bad, "--workers", "1", "-q", cwd=tmp_path)
        assert result.returncode == 2 and "name" in result.stderr and "Traceback" not in result.stderr
        assert not (tmp_path / "runs").exists() and not (tmp_path / "up").exists()


def _reliability():
    """benchmarks/reliability.py: its /proc helpers list a sweep's worker processes."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("reliability", ROOT / "benchmarks" / "reliability.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.skipif(not Path("/proc").exists(), reason="needs /proc to list worker processes")
def test_workers_end_when_the_sweep_is_killed(tmp_path):
    slow = write(tmp_path / "slow.yaml", THEORY.replace("draws: 4", "draws: 400") + "engine: plugins\n")
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "chatmpc_core.cli.app", "sweep", str(slow), "--out", str(out), "--workers", "2", "-q"],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        if (out / "results.jsonl").exists() and (out / "results.jsonl").stat().st_size:
            break
        time.sleep(0.1)
    assert proc.poll() is None, "the sweep ended before it could be killed"
    helpers = _reliability()
    _children, _alive = helpers._children, helpers._alive
    workers = {c for c in _children(proc.pid)}
    assert workers, "no worker processes were started"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    deadline = time.time() + 10
    while time.time() < deadline and any(_alive(p) for p in workers):
        time.sleep(0.1)
    assert not [p for p in workers if _alive(p)]


def test_an_episode_of_cbf_mpc_does_not_depend_on_what_ran_before():
    from chatmpc_core.runtime.experiment import load_experiment

    def episode(exp, theta, steps=25):
        x = exp.plant.reset()
        exp.controller.reset(x)
        exp.controller.set_theta(theta, x)
        out = []
        for _ in range(steps):
            action = exp.controller.act(x)
            out.append(action.u.tolist())
            x = exp.plant.step(action.u)
        return out

    used = load_experiment(CONFIGS / "navigation_env_a.yaml")
    assert used.controller.backend == "daqp"
    names = list(used.interpreter.theta)
    episode(used, dict.fromkeys(names, 0.9))  # another θ first: the solver has seen other problems
    theta = dict(zip(names, (0.07, 0.3)))
    fresh = load_experiment(CONFIGS / "navigation_env_a.yaml")
    assert episode(used, theta) == episode(fresh, theta)
