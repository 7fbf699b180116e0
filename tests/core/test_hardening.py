"""Reliability and security of configs, records, prompt files and LLM backends (issue items 3,
5–8, 11): each test starts from the reproduction that showed the fault."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from conftest import CONFIGS, ROOT, write

from chatmpc_core.cli.app import app
from chatmpc_core.api.fields import check_safe_name

sys.path.insert(0, str(ROOT / "benchmarks"))
import reliability  # noqa: E402

NAV = CONFIGS / "navigation_env_a_regex.yaml"
DRIVE = CONFIGS / "driving_case1_regex.yaml"


def cli(*args, env=None):
    """The CLI in-process: (exit code, everything it printed)."""
    # The variable --allow-path sets is put back after each call.
    env = {"CHATMPC_ALLOW_PATH": os.environ.get("CHATMPC_ALLOW_PATH", ""), **(env or {})}
    result = CliRunner().invoke(app, [str(a) for a in args], env=env)
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    assert "Traceback" not in result.output
    return result.exit_code, result.output


def problems(output: str) -> list[str]:
    return [l.strip() for l in output.splitlines() if l.startswith("  ")]


@pytest.fixture
def tree(tmp_path):
    """A copy of the bundled configs (their own folder tree) and a folder outside it."""
    import shutil

    shutil.copytree(CONFIGS, tmp_path / "configs")
    (tmp_path / "outside").mkdir()
    return tmp_path


# --- 3: numbers in configs are finite ---------------------------------------------------------------


@pytest.mark.parametrize(
    "config, setting, field",
    [
        (NAV, "plant.x0=[.nan,-5,0,0]", "plant.x0[0]"),
        (NAV, "plant.dt=.inf", "plant.dt"),
        (NAV, "environment.obstacles.0.center=[.nan,1]", "environment.obstacles[0].center[0]"),
        (NAV, "environment.obstacles.0.radius=.inf", "environment.obstacles[0].radius"),
        (NAV, "environment.goal=[0,-.inf]", "environment.goal[1]"),
        (NAV, "controller.stage_state_weight=.nan", "controller.stage_state_weight"),
        (NAV, "controller.theta0=.nan", "controller.theta0"),
        (NAV, "updater.eta0=.nan", "updater.eta0"),
        (DRIVE, "controller.w_obs=.inf", "controller.w_obs"),
        (DRIVE, "plant.heading_deg=.nan", "plant.heading_deg"),
        (NAV, "controller.solver_options={max_iter: -1}", "controller.solver_options.max_iter"),
        (NAV, "controller.solver_options={max_iter: 99999999999999}", "controller.solver_options.max_iter"),
        (NAV, "controller.solver_options={tol_gap_abs: .nan}", "controller.solver_options.tol_gap_abs"),
        (NAV, "seed=-1", "seed"),
        (NAV, "runtime.path_samples=100000000000", "runtime.path_samples"),
        (NAV, "controller.horizon=100000000", "controller.horizon"),
        (DRIVE, "controller.samples=1000000000", "controller.samples"),
    ],
)
def test_non_finite_and_out_of_range_numbers_are_exit_2_naming_the_field(config, setting, field):
    code, out = cli("validate", config, "--set", setting)
    assert code == 2
    assert any(f": {field}" in p for p in problems(out)), out


def test_every_params_model_refuses_non_finite_floats(registry):
    """Right depth: the Params base refuses NaN/inf for every component, third parties' too."""
    from chatmpc_core.api.interfaces import Params
    from chatmpc_core.api.fields import Bound
    from pydantic import ValidationError

    class Third(Params):
        gain: float = 1.0
        limits: tuple[float, float] = (0.0, 1.0)
        upper: Bound = float("inf")

    with pytest.raises(ValidationError):
        Third(gain=float("nan"))
    with pytest.raises(ValidationError):
        Third(limits=(0.0, float("inf")))
    assert Third(upper=float("inf")).upper == float("inf")  # a field that says otherwise
    with pytest.raises(ValidationError):
        Third(upper=float("nan"))
    for kind in registry.entries:
        for entry in registry.entries[kind].values():
            assert entry.cls.Params.model_config.get("allow_inf_nan") is False, entry.name


def test_solver_options_still_reach_clarabel():
    code, out = cli("validate", NAV, "--set", "controller.solver=clarabel",
                    "--set", "controller.solver_options={max_iter: 50, time_limit: .inf}")
    assert code == 0, out


# --- strict JSON records ------------------------------------------------------------------------------


def _strict(text: str):
    def refuse(name):
        raise ValueError(f"not JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def test_records_are_strict_json_with_non_finite_values_marked(tmp_path):
    from chatmpc_core.records.writer import RunRecord, strict_json

    row = _strict(strict_json({"theta": {"vase": float("nan"), "toy": 0.4}, "x": [1.0, float("inf")]}))
    assert row["theta"]["vase"] is None and row["x"][1] is None
    assert row["non_finite"] == ["theta.vase", "x[1]"]
    rec = RunRecord(tmp_path / "r", {"a": float("nan")}, {})
    rec.event("interpretation", theta={"vase": float("-inf")})
    rec.summary({"min": float("nan"), "ok": 1})
    rec.close()
    event = _strict((tmp_path / "r" / "events.jsonl").read_text().splitlines()[0])
    assert event["theta"]["vase"] is None and event["non_finite"] == ["theta.vase"]
    assert _strict((tmp_path / "r" / "summary.json").read_text())["min"] is None
    _strict((tmp_path / "r" / "versions.json").read_text())


def test_interpret_json_is_strict():
    code, out = cli("interpret", NAV, "Separate from the vase.", "Get closer to the toy.", "--json")
    assert code == 0
    rows = [_strict(l) for l in out.splitlines() if l.startswith("{")]
    assert len(rows) == 2 and rows[0]["theta"]["vase"] == 0.2 and rows[1]["theta"]["toy"] == 0.8


# --- 6: the record writer never follows links; names cannot leave runs/ -------------------------


@pytest.mark.parametrize("planted", ["events.jsonl", "summary.json", "config.yaml", "versions.json",
                                     "trajectories/trial_01.csv"])
def test_a_planted_file_link_is_refused_and_its_target_untouched(tmp_path, planted):
    from chatmpc_core.records.writer import RunRecord, UnsafeRecordPath

    victim = tmp_path / "victim"
    victim.write_text("keep\n")
    out = tmp_path / "out"
    (out / "trajectories").mkdir(parents=True)
    (out / planted).symlink_to(victim)
    with pytest.raises(UnsafeRecordPath, match="symbolic link"):
        rec = RunRecord(out, {}, {})
        rec.start_trajectory(1, ["k"])
        rec.summary({})
    assert victim.read_text() == "keep\n"


def test_planted_folder_links_hard_links_and_escaping_names_are_refused(tmp_path):
    from chatmpc_core.records.writer import RunRecord, SafeFolder, UnsafeRecordPath

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    out = tmp_path / "out"
    out.mkdir()
    (out / "trajectories").symlink_to(elsewhere, target_is_directory=True)
    with pytest.raises(UnsafeRecordPath, match="symbolic link"):
        RunRecord(out, {}, {})
    assert list(elsewhere.iterdir()) == []
    link = tmp_path / "link"
    link.symlink_to(tmp_path / "fresh", target_is_directory=True)
    with pytest.raises(UnsafeRecordPath, match="output folder is a symbolic link"):
        RunRecord(link, {}, {})
    folder = SafeFolder(tmp_path / "f")
    victim = tmp_path / "victim"
    victim.write_text("keep\n")
    os.link(victim, tmp_path / "f" / "summary.json")
    with pytest.raises(UnsafeRecordPath, match="hard link"):
        folder.open("summary.json")
    for bad in ("../x", "/etc/x", "a/../../x", "a\\b", ""):
        with pytest.raises(UnsafeRecordPath):
            folder.open(bad)
    os.mkfifo(tmp_path / "f" / "pipe")
    with pytest.raises(UnsafeRecordPath):
        folder.open("pipe")  # never blocks on a planted pipe
    folder.close()
    assert victim.read_text() == "keep\n"


def test_a_run_refuses_a_planted_link_with_exit_2(tmp_path):
    victim = tmp_path / "victim"
    victim.write_text("keep\n")
    out = tmp_path / "out"
    out.mkdir()
    (out / "events.jsonl").symlink_to(victim)
    code, text = cli("run", NAV, "--out", out, "-q", "--set", "runtime.max_steps=2", "--set", "output.figures=false")
    assert code == 2 and "symbolic link" in text
    assert victim.read_text() == "keep\n"


def test_figures_are_not_written_through_links(tmp_path):
    from chatmpc_core.records.figures import _save

    pytest.importorskip("matplotlib")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from chatmpc_core.records.writer import UnsafeRecordPath

    victim = tmp_path / "victim"
    victim.write_text("keep\n")
    (tmp_path / "out" / "figures").mkdir(parents=True)
    (tmp_path / "out" / "figures" / "theta.png").symlink_to(victim)
    fig = plt.figure()
    with pytest.raises(UnsafeRecordPath):
        _save(fig, tmp_path / "out" / "figures" / "theta.png")
    plt.close(fig)
    assert victim.read_text() == "keep\n"


@pytest.mark.parametrize("name", ["../../../x", "/tmp/x", "a/b", "..", ".hidden", "", "a\\b", "-rf", "x" * 200])
def test_a_run_name_cannot_leave_runs(name):
    code, out = cli("validate", NAV, "--set", f"name={json.dumps(name)}")
    assert code == 2 and any(": name:" in p for p in problems(out)), out
    with pytest.raises(ValueError):
        check_safe_name(name)


def test_ordinary_names_pass():
    for name in ("navigation_env_a", "run-1.2", "exp+b=3,c@4"):
        assert check_safe_name(name) == name


# --- 7: config paths confined; errors never echo another file ------------------------------------


SECRET = "api_token: s3cr3t-value\npassword: hunter2\n"


def _leaks(text: str) -> bool:
    return any(s in text for s in ("s3cr3t", "hunter2", "api_token", "password"))


def test_intents_outside_the_tree_are_refused_without_echo(tree):
    secret = write(tree / "outside" / "secret.yaml", SECRET)
    cfg = write(tree / "configs" / "c.yaml", f"extends: navigation_env_a_regex.yaml\nextractor: {{type: regex, intents: {secret}}}\n")
    code, out = cli("validate", cfg)
    assert code == 2 and "extractor.intents" in out and "--allow-path" in out and not _leaks(out)
    code, out = cli("validate", cfg.parent / "navigation_env_a_regex.yaml", "--set", "extractor.intents=/etc/passwd")
    assert code == 2 and "extractor.intents" in out and "root:" not in out


def test_extends_outside_the_tree_is_refused_and_a_secret_inside_is_not_echoed(tree):
    secret = write(tree / "outside" / "secret.yaml", SECRET)
    code, out = cli("validate", write(tree / "configs" / "c.yaml", f"extends: {secret}\n"))
    assert code == 2 and "extends" in out and not _leaks(out)
    inside = write(tree / "configs" / "secret.yaml", SECRET)
    code, out = cli("validate", write(tree / "configs" / "d.yaml", "extends: secret.yaml\n"))
    assert code == 2 and "not an experiment config" in out and not _leaks(out)
    cfg = write(tree / "configs" / "e.yaml", f"extends: navigation_env_a_regex.yaml\nextractor: {{type: regex, intents: {inside.name}}}\n")
    code, out = cli("validate", cfg)
    assert code == 2 and "not an intents file" in out and not _leaks(out)


def test_a_link_inside_the_tree_that_points_out_is_refused(tree):
    secret = write(tree / "outside" / "secret.yaml", SECRET)
    (tree / "configs" / "intents" / "sneaky.yaml").symlink_to(secret)
    cfg = write(tree / "configs" / "c.yaml", "extends: navigation_env_a_regex.yaml\nextractor: {type: regex, intents: intents/sneaky.yaml}\n")
    code, out = cli("validate", cfg)
    assert code == 2 and "outside the folders" in out and not _leaks(out)


def test_allow_path_lets_a_chosen_folder_in(tree):
    import shutil

    shutil.copy(CONFIGS / "intents" / "navigation.yaml", tree / "outside" / "nav.yaml")
    cfg = write(tree / "configs" / "c.yaml",
                f"extends: navigation_env_a_regex.yaml\nextractor: {{type: regex, intents: {tree / 'outside' / 'nav.yaml'}}}\n")
    env = {"CHATMPC_ALLOW_PATH": ""}
    assert cli("validate", cfg, env=env)[0] == 2
    code, out = cli("--allow-path", tree / "outside", "validate", cfg, env=env)
    assert code == 0, out


def test_bundled_configs_are_allowed_from_any_folder(tree):
    cfg = write(tree / "outside" / "mine.yaml", "extends: chatmpc:navigation_env_a_regex.yaml\n"
                "extractor: {type: regex, intents: 'chatmpc:intents/navigation.yaml'}\n")
    code, out = cli("validate", cfg, env={"CHATMPC_ALLOW_PATH": ""})
    assert code == 0, out


def test_empty_and_folder_paths_name_the_field(tree):
    code, out = cli("validate", NAV, "--set", "extractor.intents=''")
    assert code == 2 and any("extractor.intents: must be a path" in p for p in problems(out)), out
    code, out = cli("validate", write(tree / "configs" / "c.yaml", "extends: ''\n"))
    assert code == 2 and "extends" in out


# --- 8: YAML tags, depth, aliases, size, devices, encodings ----------------------------------------


@pytest.mark.parametrize(
    "text, expected",
    [
        ("description: !!python/tuple [1, 2]\n", "not allowed"),
        ("description: !!python/object/apply:os.system {args: [echo hi]}\n", "not allowed"),
        ("description: !!python/name:os.system\n", "not allowed"),
        ("description: !custom [1]\n", "not allowed"),
        ("description: !!set {a, b}\n", "not allowed"),
        ("description: &a [*a]\n", "cycle"),
        ("description: " + "[" * 1000 + "]" * 1000 + "\n", "levels deep"),
        ("description: " + "{a: " * 300 + "1" + "}" * 300 + "\n", "levels deep"),
        ("seed: " + "9" * 5000 + "\n", "invalid value"),
        ("base: &b {horizon: 3}\ncontroller:\n  <<: *b\n", "merge keys"),
    ],
)
def test_hostile_yaml_is_exit_2_with_file_and_line(tree, text, expected):
    cfg = write(tree / "configs" / "y.yaml", "extends: navigation_env_a_regex.yaml\n" + text)
    code, out = cli("validate", cfg)
    assert code == 2 and expected in out, out
    assert any(p.startswith(f"{cfg}:") for p in problems(out)), out


def test_an_alias_bomb_is_refused_quickly(tree):
    rows = ['a0: &a0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    rows += [f"a{i}: &a{i} [{','.join(['*a' + str(i - 1)] * 9)}]" for i in range(1, 12)]
    cfg = write(tree / "configs" / "bomb.yaml", "description:\n" + "\n".join("  " + r for r in rows) + "\n")
    start = time.perf_counter()
    code, out = cli("validate", cfg)
    assert code == 2 and "aliases" in out and time.perf_counter() - start < 5


def test_devices_folders_and_huge_files_are_refused_before_reading(tree):
    code, out = cli("validate", "/dev/zero")
    assert code == 2 and "not a regular file" in out
    code, out = cli("validate", NAV, "--set", "extractor.intents=/dev/zero")
    assert code == 2 and "outside the folders" in out
    code, out = cli("--allow-path", "/dev", "validate", NAV, "--set", "extractor.intents=/dev/zero")
    assert code == 2 and "not a regular file" in out
    big = write(tree / "configs" / "big.yaml", "description: '" + "x" * (2 << 20) + "'\n")
    code, out = cli("validate", big)
    assert code == 2 and "larger than" in out


def test_non_utf8_files_name_the_file(tree):
    cfg = tree / "configs" / "bad.yaml"
    cfg.write_bytes(b"name: caf\xe9\n")
    code, out = cli("validate", cfg)
    assert code == 2 and f"{cfg}:1: is not UTF-8" in out
    intents = tree / "configs" / "intents" / "bad.yaml"
    intents.write_bytes(b"intents:\n  x: \xff\n")
    code, out = cli("--allow-path", tree, "validate", NAV, "--set", f"extractor.intents={intents}")
    assert code == 2 and str(intents) in out and "UTF-8" in out
    prompts = tree / "p.txt"
    prompts.write_bytes(b"Separate from the vase.\n\xff\xfe\n")
    code, out = cli("interpret", NAV, "--file", prompts)
    assert code == 2 and f"{prompts}:2: is not UTF-8" in out


def test_hostile_set_values_are_exit_2():
    for setting in ("description=!!python/tuple [1]", "description=" + "[" * 2000, "a." * 100 + "b=1",
                    "description=&a [*a]"):
        code, out = cli("validate", NAV, "--set", setting)
        assert code == 2, (setting, out)


# --- 11: interpret --file: one prompt per \n line, every line answered ----------------------------


def test_interpret_file_splits_only_at_newlines_and_answers_empty_lines(tmp_path):
    lines = ["Separate from the vase.\vGet closer to the vase.", "", "   ",
             "Get closer to the toy.\u2028more", "a\fb\x1cc\x1dd\x1ee\x85f", "Separate from the vase."]
    prompts = tmp_path / "p.txt"
    prompts.write_bytes(("\n".join(lines[:-1]) + "\r\n" + lines[-1] + "\n").encode())
    code, out = cli("interpret", NAV, "--file", prompts, "--json")
    assert code == 0
    rows = [_strict(l) for l in out.splitlines() if l.startswith("{")]
    assert [r["prompt"] for r in rows] == lines
    assert rows[1]["reply"] == rows[2]["reply"] == "empty prompt; nothing changed"
    assert rows[1]["theta"] == rows[0]["theta"]


# --- 5: LLM backends: a total deadline per request; nothing stuck blocks the worker or the exit ---


def _backend(url, **params):
    from chatmpc_core.api.interfaces import Context
    from chatmpc_plugins.llm_backends.openai_compatible import OpenAICompatibleBackend as B

    return B(B.Params(base_url=url, model="m", **params), Context())


@pytest.mark.parametrize("how", ["trickle_body", "trickle_headers", "slow"])
def test_a_trickling_or_slow_server_is_cut_off_at_the_deadline(how):
    from chatmpc_core.api.llm import LLMTimeout

    with reliability.broken_server(how) as url:
        b = _backend(url, mode="choice", timeout_s=0.8, retries=0)
        start = time.perf_counter()
        with pytest.raises(LLMTimeout):
            b.choose("Say yes", ["yes", "no"], timeout_s=5)
        assert time.perf_counter() - start < 1.6


@pytest.mark.parametrize("how, match", [("closed", "cannot reach"), ("500", "HTTP 500"), ("garbage", "not JSON")])
def test_broken_servers_are_errors(how, match):
    from chatmpc_core.api.llm import LLMError

    with reliability.broken_server(how) as url:
        with pytest.raises(LLMError, match=match):
            _backend(url, mode="choice", timeout_s=2, retries=1, retry_backoff_s=0.01).choose("x", ["yes", "no"])


def test_every_broken_server_gives_a_not_understood_answer_in_time():
    report = reliability.broken_llm_servers(timeout_s=0.6)
    assert report["cases"] == len(reliability.LLM_BEHAVIOURS) and report["clean"] == report["cases"], report


def test_a_stuck_call_neither_holds_the_next_one_nor_the_exit():
    from chatmpc_core.api.llm import LLMTimeout, call_with_deadline

    release = threading.Event()
    start = time.perf_counter()
    with pytest.raises(LLMTimeout):
        call_with_deadline(release.wait, 0.2, 60)
    assert call_with_deadline(lambda: 7, 1.0) == 7
    assert time.perf_counter() - start < 1.0
    release.set()
    script = textwrap.dedent(
        """
        import sys, time
        sys.path.insert(0, sys.argv[1])
        import reliability
        from chatmpc_core.api.interfaces import Context, ParameterSpec
        from chatmpc_plugins.extractors.fewshot_llm import FewShotLLMExtractor as X
        theta = (ParameterSpec("vase", 0.4, 0.01, 1.0), ParameterSpec("toy", 0.4, 0.01, 1.0))
        ctx = Context(base_dirs=(reliability.CONFIGS,), parameters=theta)
        with reliability.broken_server("trickle_body") as url:
            block = {"type": "openai_compatible", "base_url": url, "model": "m", "mode": "choice",
                     "timeout_s": 30, "retries": 0}
            x = X(X.Params.model_validate({"intents": "intents/navigation.yaml", "backend": block,
                  "retrieval": "none", "demonstrations": 0, "timeout_s": 0.5}, context={"context": ctx}), ctx)
            for _ in range(3):
                try:
                    x.extract("Separate from the vase.")
                except Exception as exc:
                    print(type(exc).__name__)
        """
    )
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", script, str(ROOT / "benchmarks")], capture_output=True,
                          text=True, timeout=60)
    # Three prompts each cut off at 0.5 s, then the process exits with the requests still stuck.
    assert done.stdout.split() == ["LLMTimeout"] * 3, done.stderr
    assert time.perf_counter() - start < 20


# --- the campaign: ≥ 300 mutated configs, every one clean -----------------------------------------


def test_three_hundred_mutated_configs_end_cleanly(tmp_path):
    report = reliability.fuzz_configs(300, seed=11, workdir=tmp_path)
    assert report["cases"] == 300
    assert report["clean"] == 300, report["examples"]
    assert report["exit_0"] > 0 and report["exit_2_located"] > 200


def test_hostile_files_end_cleanly(tmp_path):
    report = reliability.hostile_files(tmp_path)
    assert report["clean"] == report["cases"] and report["leaked"] == 0, report["unclean"]


def test_a_summary_written_after_close_stays_in_the_record_folder(tmp_path, monkeypatch):
    # The session completes the summary after the runner closed the record; a closed folder
    # must never fall back to paths relative to the working directory.
    from chatmpc_core.records.writer import RunRecord

    elsewhere = tmp_path / "cwd"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    record = RunRecord(tmp_path / "run", {"name": "x"}, {})
    record.summary({"complete": False})
    record.close()
    record.summary({"complete": True})
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["complete"] is True
    assert list(elsewhere.iterdir()) == []
    assert record.folder.fd is None
