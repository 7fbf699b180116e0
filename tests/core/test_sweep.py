"""Sweeps: validation, engines, executors, resume, results and summary."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from conftest import CONFIGS, ROOT, write
from chatmpc_core.api.errors import ConfigError
from chatmpc_core.sweep import load_sweep, read_results, run_sweep

INTENTS = CONFIGS / "intents" / "navigation.yaml"
TEMPLATES = CONFIGS / "users" / "navigation_templates.yaml"
EXPERIMENT_A = CONFIGS / "navigation_env_a.yaml"

THEORY = f"""
name: small
seed: 11
parameters: [vase, toy]
user: {{type: tolerance, templates: {TEMPLATES}}}
theta0: {{uniform: [-5, 5]}}
theta_star: {{uniform: [-5, 5]}}
epsilon: {{loguniform: [0.01, 0.5]}}
eta0: {{loguniform: [0.1, 5]}}
gamma: {{uniform: [0.1, 0.9]}}
max_rounds: 400
draws: 12
blocks:
  - name: tolerance
    grid:
      user.choose: [all, first, random, cycle]
      updater.flip_rule: [last_nonzero, previous]
      user.p_wrong: [0.0, 0.2]
  - name: oracle
    user: {{type: gradient_oracle, p_missing: 0.1}}
    max_rounds: 120
    record_errors: 3
  - name: navigation
    parameters:
      - {{name: vase, initial: 0.4, lower: 0.01, upper: 1.0}}
      - {{name: toy, initial: 0.4, lower: 0.01, upper: 1.0}}
    updater: {{type: multiplicative}}
    theta0: 0.4
    theta_star: {{loguniform: [0.02, 1.0]}}
    epsilon: {{loguniform: [0.005, 0.05]}}
    eta0: {{uniform: [1.5, 3]}}
    grid:
      user.choose: [all, cycle]
      user.p_missing: [0.0, 0.2]
"""

MIXED = THEORY.replace("draws: 12", "draws: 6") + f"""
  - name: language
    draws: 8
    extractor: {{type: regex, intents: {INTENTS}}}
  - name: loop
    kind: closed_loop
    experiment: {EXPERIMENT_A}
    user:
      type: distance_preference
      templates: {TEMPLATES}
      preferences: {{vase: {{at_least: 1.6}}, toy: {{at_most: 1.3}}}}
    theta0: {{loguniform: [0.05, 1.0]}}
    theta_star: null
    epsilon: null
    eta0: null
    gamma: null
    draws: 3
    max_trials: 4
  - name: loop_theta
    kind: closed_loop
    experiment: {EXPERIMENT_A}
    user: {{type: tolerance, templates: {TEMPLATES}, choose: first}}
    theta0: 0.4
    theta_star: {{vase: 0.1, toy: 0.8}}
    epsilon: 0.03
    eta0: null
    gamma: null
    draws: 1
    max_trials: 8
"""


def rows_by_key(outcome):
    return {r["key"]: r for r in outcome.rows}


def lines(path):
    return (path / "results.jsonl").read_text().splitlines()


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    """The mixed sweep run once in-process with one worker: the reference rows."""
    tmp = tmp_path_factory.mktemp("mixed")
    sweep = write(tmp / "mixed.yaml", MIXED)
    return sweep, run_sweep(sweep, tmp / "w1", workers=1)


def test_rows_hold_inputs_results_and_bounds(mixed):
    _, outcome = mixed
    assert outcome.total == len(outcome.rows) == 6 * 16 + 6 + 6 * 4 + 8 + 3 + 1
    for row in outcome.rows:
        inputs = row["inputs"]
        for name in ("theta0", "theta_star", "epsilon", "eta0", "gamma"):
            assert isinstance(inputs[name], dict)
        assert {"user", "extractor", "updater", "seed"} <= set(inputs)
        assert {"prompts", "converged", "theta_final", "bound_paper", "bound_corrected"} <= set(row)
    tolerance = [r for r in outcome.rows if r["inputs"]["user"]["type"] == "tolerance"]
    assert all(isinstance(r["bound_corrected"], int) for r in tolerance)
    clean = [r for r in tolerance if not r["inputs"]["user"].get("p_wrong") and r["inputs"]["updater"].get("flip_rule") != "previous"
             and not r["inputs"]["user"].get("p_missing")]
    assert clean and all(r["converged"] and r["prompts"] <= r["bound_corrected"] for r in clean)
    language = [r for r in outcome.rows if r["inputs"]["block"] == "language"]
    assert language and sum(r["misunderstood"] for r in language) == 0 and all(r["converged"] for r in language)
    loop = [r for r in outcome.rows if r["inputs"]["block"] == "loop"]
    assert len(loop) == 3 and all(1 <= r["trials"] <= 4 and not r["collided"] for r in loop)
    assert all(r["misunderstood"] == 0 for r in loop)
    # A θ user in the closed loop is told θ before each trial and talks it into its region.
    [theta_user] = [r for r in outcome.rows if r["inputs"]["block"] == "loop_theta"]
    assert theta_user["converged"] and theta_user["misunderstood"] == 0
    assert theta_user["theta_final"] == pytest.approx({"vase": 0.1, "toy": 0.8}, abs=0.03)
    assert theta_user["prompts"] == theta_user["trials"] == 3  # 0.4 → 0.2 → 0.1, then 0.4 → 0.8
    assert theta_user["prompts"] <= theta_user["bound_corrected"]
    oracle = [r for r in outcome.rows if r["inputs"]["block"] == "oracle"]
    assert sum("errors" in r for r in oracle) == 3 and all(r["envelope"] for r in oracle)


def test_summary_and_figures(mixed):
    _, outcome = mixed
    summary = json.loads((outcome.out / "summary.json").read_text())
    assert summary["rows"] == summary["runs"] == outcome.total and summary["missing"] == 0
    groups = {(g["block"], g["cell"]): g for g in summary["groups"]}
    clean = groups[("tolerance", "user.choose=first, updater.flip_rule=last_nonzero, user.p_wrong=0.0")]
    assert clean["exceeded_corrected"]["fraction"] == 0.0 and clean["converged"] == 1.0
    assert "theorem1" in groups[("oracle", "")]
    for png in ("prompts_vs_bounds.png", "theorem1_envelope.png", "closed_loop.png"):
        assert (outcome.out / png).stat().st_size > 1000
    assert set(summary["figures"]) == {"prompts_vs_bounds.png", "theorem1_envelope.png", "closed_loop.png"}


def test_the_vectorised_engine_gives_the_plugins_rows_exactly(tmp_path):
    fast = run_sweep(write(tmp_path / "fast.yaml", THEORY), tmp_path / "fast", plots=False)
    slow = run_sweep(write(tmp_path / "slow.yaml", THEORY + "engine: plugins\n"), tmp_path / "slow", plots=False)
    assert len(fast.rows) == 12 * 16 + 12 + 12 * 4
    assert rows_by_key(fast) == rows_by_key(slow)


def test_two_local_workers_give_the_same_rows(mixed, tmp_path):
    sweep, reference = mixed
    two = run_sweep(sweep, tmp_path / "w2", workers=2, plots=False)
    assert rows_by_key(two) == rows_by_key(reference)


def test_ray_on_a_local_cluster_gives_the_same_rows(mixed, tmp_path):
    try:
        import ray
    except ImportError as exc:
        pytest.skip(f"Ray is not installed ({exc}); pip install ray")
    try:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    except Exception as exc:  # a sandbox without shared memory or sockets
        pytest.skip(f"Ray cannot start a local cluster here: {type(exc).__name__}: {exc}")
    try:
        sweep, reference = mixed
        on_ray = run_sweep(sweep, tmp_path / "ray", executor="ray", workers=2, plots=False)
    finally:
        ray.shutdown()
    assert rows_by_key(on_ray) == rows_by_key(reference)


def test_chunking_does_not_change_rows(tmp_path):
    sweep = write(tmp_path / "s.yaml", THEORY)
    whole = run_sweep(sweep, tmp_path / "a", plots=False)
    pieces = run_sweep(sweep, tmp_path / "b", plots=False, chunk=7)
    assert rows_by_key(whole) == rows_by_key(pieces)


def test_an_interrupted_sweep_resumes_without_duplicates(tmp_path):
    sweep = write(tmp_path / "s.yaml", THEORY)
    reference = run_sweep(sweep, tmp_path / "fresh", plots=False)
    first = run_sweep(sweep, tmp_path / "out", stop_after=37, plots=False)
    assert first.ran == 37 and len(lines(tmp_path / "out")) == 37 and first.summary["missing"] == first.total - 37
    second = run_sweep(sweep, tmp_path / "out", plots=False)
    assert second.done_before == 37 and second.ran == second.total - 37
    keys = [json.loads(line)["key"] for line in lines(tmp_path / "out")]
    assert len(keys) == len(set(keys)) == second.total
    assert rows_by_key(second) == rows_by_key(reference)
    assert run_sweep(sweep, tmp_path / "out", plots=False).ran == 0


def test_a_torn_last_line_is_cut_off(tmp_path):
    path = tmp_path / "results.jsonl"
    path.write_text('{"key": "a", "x": 1}\n{"key": "b", "x": 2}\n{"key": "c", "x"')
    assert set(read_results(path)) == {"a", "b"}
    assert path.read_text() == '{"key": "a", "x": 1}\n{"key": "b", "x": 2}\n'


def test_a_killed_sweep_resumes(tmp_path, chatmpc):
    # The plugins engine is slow enough to be killed half-way; engine is not an input, so its
    # rows must equal the vectorised engine's.
    slow = write(tmp_path / "slow.yaml", THEORY + "engine: plugins\n")
    fast = write(tmp_path / "fast.yaml", THEORY)
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "chatmpc_core.cli.app", "sweep", str(slow), "--out", str(out), "--workers", "1", "-q"],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 60
    while time.time() < deadline and proc.poll() is None:
        if (out / "results.jsonl").exists() and len(lines(out)) >= 50:
            break
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    done = len(lines(out))
    with open(out / "results.jsonl", "a") as f:
        f.write('{"key": "torn')  # as if killed in the middle of a write
    reference = run_sweep(fast, tmp_path / "fresh", plots=False)
    assert 50 <= done < reference.total
    result = chatmpc("sweep", slow, "--out", out, "--workers", "1", "-q")
    assert result.returncode == 0, result.stderr
    assert f"resumed: {done} of {reference.total}" in result.stderr
    keys = [json.loads(line)["key"] for line in lines(out)]
    assert len(keys) == len(set(keys)) == reference.total
    assert read_results(out / "results.jsonl") == rows_by_key(reference)


def test_mistakes_in_a_sweep_file_name_file_line_and_field(tmp_path, chatmpc):
    bad = write(tmp_path / "bad.yaml", (
        "name: bad\nparameters: [a]\nuser: {type: tolerance, choose: sideways}\n"
        "theta_star: 1\nepsilon: 0.1\n"
        "blocks:\n"
        "  - {name: x, draws: 0}\n"
        "  - {name: y, user: {choose: first}, grid: {user.chose: [1]}}\n"
        "  - {name: z, user: {type: nobody}}\n"
        "  - {name: w, user: {choose: first}, epsilon: {loguniform: [0, 1]}}\n"
        "  - {name: v}\n"
    ))
    with pytest.raises(ConfigError) as err:
        load_sweep(bad)
    text = str(err.value)
    assert "bad.yaml:7: blocks[0].draws: Input should be greater than or equal to 1" in text
    assert "bad.yaml:8: blocks[1].grid.user.chose: unknown field" in text
    assert "bad.yaml:9: blocks[2].user.type: unknown user 'nobody'" in text
    assert "bad.yaml:10: blocks[3].epsilon: bad draw" in text and "positive bounds" in text
    assert text.count("bad.yaml:3: user.choose: Input should be 'all', 'first', 'random' or 'cycle'") == 1
    result = chatmpc("sweep", bad, "--out", tmp_path / "out")
    assert result.returncode == 2 and "bad.yaml:7" in result.stderr and "Traceback" not in result.stderr
    assert chatmpc("sweep", bad, "--executor", "spark").returncode == 2


def test_required_inputs_are_asked_for(tmp_path):
    sweep = write(tmp_path / "s.yaml", "parameters: [a]\nuser: {type: tolerance}\ntheta_star: 1.0\n")
    with pytest.raises(ConfigError, match=r"s.yaml.*epsilon: required by user 'tolerance'"):
        load_sweep(sweep)


def test_the_cli_runs_a_sweep_and_summarises_it(tmp_path, chatmpc):
    sweep = write(tmp_path / "s.yaml", (
        "name: cli\nparameters: [a, b]\nuser: {type: tolerance}\ntheta_star: {uniform: [-3, 3]}\n"
        "epsilon: 0.05\ndraws: 20\ngrid: {user.choose: [all, first]}\n"
    ))
    result = chatmpc("sweep", sweep, "--out", tmp_path / "out", "--workers", "1")
    assert result.returncode == 0, result.stderr
    assert "user.choose=first: 20 runs, converged 100.0%" in result.stdout and "corrected 0.0" in result.stdout
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["rows"] == 40
    assert (tmp_path / "out" / "prompts_vs_bounds.png").exists()


def test_the_bundled_sweeps_expand():
    theory = load_sweep(CONFIGS / "sweeps" / "theory.yaml")
    blocks = {r.inputs.block for r in theory.runs}
    assert blocks == {"theorem1", "theorem2", "erratum6", "language", "navigation", "noisy"}
    assert len(theory.runs) == 131_000
    assert {theory.engines[r.key] for r in theory.runs if r.inputs.block != "language"} == {"vectorised"}
    loop = load_sweep(CONFIGS / "sweeps" / "closed_loop.yaml")
    assert {r.inputs.kind for r in loop.runs} == {"closed_loop"} and len(loop.runs) == 28
