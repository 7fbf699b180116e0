"""Plugins written against earlier releases install, build and run environment A unchanged
(frozen copies under tests/compat/frozen; see its README)."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

from conftest import ROOT, write

import chatmpc_core

FROZEN = Path(__file__).resolve().parent / "frozen"


def install(name: str, tmp_path: Path) -> dict:
    """pip-install a frozen distribution into its own folder; the environment that finds it."""
    src = tmp_path / "src" / name
    shutil.copytree(FROZEN / name, src, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info", "build"))
    site = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
         "--target", str(site), str(src)],
        check=True,
    )
    return {"PYTHONPATH": str(site)}


def test_the_plugin_api_has_a_semantic_version():
    major, minor, patch = (int(p) for p in chatmpc_core.PLUGIN_API.split("."))
    assert (major, minor) >= (1, 1)


def test_a_plant_without_input_dim_runs_env_a_with_a_warning_naming_it(tmp_path, chatmpc):
    env = install("plant-0.1.0a", tmp_path)
    config = write(tmp_path / "elsewhere" / "drag.yaml", """\
extends: chatmpc:navigation_env_a_regex.yaml
name: drag_integrator_env_a
plant: {type: drag_integrator, drag: 0.3, x0: [-5.0, -5.0, 0.0, 0.0]}
runtime: {trials: 2}
output: {figures: false}
""")
    out = tmp_path / "run"
    result = chatmpc("run", config, "--out", out, env=env, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    warning = [line for line in result.stderr.splitlines() if line.startswith("warning:")]
    assert len(warning) == 1, result.stderr
    assert "'drag_integrator'" in warning[0] and "chatmpc-example-plant" in warning[0]
    assert "input_dim = 2" in warning[0] and "plugin API 2.0" in warning[0]
    summary = json.loads((out / "summary.json").read_text())
    trials = summary["trials"]
    assert [t["reached_goal"] for t in trials] == [True, True]
    assert not any(t["collided"] for t in trials)
    # Its trajectories have the two input columns the plant's linear model says.
    header = (out / "trajectories" / "trial_01.csv").read_text().splitlines()[0].split(",")
    assert [c for c in header if c.startswith("u")] == ["u0", "u1"]


def test_a_suite_of_every_kind_runs_env_a_and_its_own_tests_pass(tmp_path, chatmpc):
    env = install("suite-0.1.0", tmp_path)
    out = tmp_path / "run"
    result = chatmpc("run", FROZEN / "suite-0.1.0" / "example.yaml", "--out", out, env=env, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "warning:" not in result.stderr
    trials = json.loads((out / "summary.json").read_text())["trials"]
    assert len(trials) == 3 and all(t["complete"] for t in trials)
    assert trials[1]["prompts"] == ["Separate from the vase."]
    # The plugin's own tests, against this release's core and its testing fixtures.
    tests = tmp_path / "src" / "suite-0.1.0" / "tests"
    own = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--rootdir", str(tests),
         str(tests)],
        capture_output=True, text=True, env={**__import__("os").environ, **env}, cwd=tests, timeout=600,
    )
    assert own.returncode == 0, own.stdout[-3000:] + own.stderr[-2000:]
    # Its fixture module (``pytest_plugins = ["chatmpc_core.testing"]``) is where 0.1 had it.
    assert "moved to" not in own.stdout + own.stderr


def test_old_import_paths_are_the_new_modules_and_say_where_they_went():
    code = (
        "import warnings; warnings.simplefilter('error');"
        "import chatmpc_core.interfaces"
    )
    moved = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert moved.returncode != 0
    assert "chatmpc_core.interfaces moved to chatmpc_core.api.interfaces" in moved.stderr
    same = subprocess.run(
        [sys.executable, "-W", "ignore::DeprecationWarning", "-c",
         "import chatmpc_core.record as old; from chatmpc_core.records import writer;"
         "print(old is writer, old.__name__, old.__spec__.name)"],
        capture_output=True, text=True, cwd=ROOT,
    )
    assert same.stdout.split() == ["True", "chatmpc_core.records.writer", "chatmpc_core.records.writer"]
