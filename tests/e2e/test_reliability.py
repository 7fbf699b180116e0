"""The reliability suite: a reduced run of ``benchmarks/reliability.py``, and the reproductions of
the faults it was built against (the issue "nothing hangs, nothing leaves its bounds, nothing
escapes its folder", items 1-11).

Where another test file already covers an item, it is named here instead of repeated:

1. dead interpreter thread: tests/core/test_faults.py::test_the_cli_repro_with_no_parameters_ends,
   tests/core/test_interpreter_robustness.py (bad markers); here its repro line and the injected
   extractor faults.
2. θ leaving its bounds: tests/core/test_interpreter_robustness.py::test_nan_eta0_never_reaches_theta,
   ::test_theta_stays_finite_and_within_bounds_whatever_the_updater_returns; here hostile prompts.
3. NaN/inf in configs and controller outputs: tests/core/test_hardening.py (non-finite fields, strict
   records), tests/core/test_faults.py; here the x0 repro and NaN/wrong-shaped inputs in runs.
4. regex time: tests/plugins/test_regex_extractor.py; here 4 kB and 50 kB prompts and the prompt limit.
5. trickling LLM servers: tests/core/test_hardening.py (deadlines); here broken servers during runs.
6. links and escaping names, 7. echoed contents, 8. exit 1 without a field: tests/core/test_hardening.py
   (mutated configs, hostile files); here the ``max_iter: -1`` repro.
9. CBF fallback: tests/plugins/test_cbf_mpc.py::test_short_horizon_enters_the_toy_bare_and_stays_out_with_rescue;
   here the repro line.
10. controller exception, SIGTERM, kill during figures, orphan sweep workers: here (faults,
    interrupts).
11. ``interpret --file`` lines: tests/core/test_hardening.py, tests/core/test_interpreter_robustness.py; here
    every hostile prompt through ``--file``.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "configs"
sys.path.insert(0, str(ROOT / "benchmarks"))

import reliability  # noqa: E402  (benchmarks/reliability.py)


def cli(*args):
    from chatmpc_core.cli.app import app

    result = CliRunner().invoke(app, [str(a) for a in args])
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    return result


def summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text(), parse_constant=reliability._no_constant)


# --- the reduced campaign -------------------------------------------------------------------------


def test_hostile_prompts_through_the_regex_interpreter():
    part = reliability.hostile_prompts("regex", 400, seed=1)
    assert part["cases"] == 401 and part["clean"] == part["cases"], part["unclean"]
    assert part["p99_ms"] <= part["budget_ms"]
    assert part["refused_long"] > 0 and part["understood"] > 0  # both paths were taken


def test_hostile_prompts_through_the_sbert_interpreter():
    part = reliability.hostile_prompts("sbert_knn", 60, seed=2)
    assert part["clean"] == part["cases"] == 61, part["unclean"]
    assert part["p99_ms"] <= part["budget_ms"]


def test_the_prompt_generator_is_seeded_and_covers_every_kind():
    one, two = reliability.hostile_prompts_for(40, 3), reliability.hostile_prompts_for(40, 3)
    assert one == two and one != reliability.hostile_prompts_for(40, 4)
    texts = [t for _, t in one]
    assert any(len(t) == 50_000 for t in texts) and any("\x00" in t for t in texts)
    assert any(not t.strip() for t in texts) and any("\u202e" in t for t in texts)


FAULTS = ["controller raise", "controller nan", "controller wrong_shape", "controller nan_time",
          "solver fails on 10 % of steps (A)", "extractor", "LLM server closed", "LLM server 500",
          "LLM server garbage", "LLM server trickle_body"]


def test_injected_faults_leave_complete_records_and_events():
    part = reliability.injected_faults(seed=1, timeout_s=60, only=FAULTS)
    assert part["cases"] >= 15 and part["clean"] == part["cases"], part["unclean"]


def test_the_fault_check_sees_a_missing_event(tmp_path):
    # The campaign's check is not vacuous: a record without the fault's event is unclean.
    out = tmp_path / "run"
    assert cli("run", CONFIGS / "navigation_env_a_regex.yaml", "--out", out, "-q",
               *sum((["--set", s] for s in reliability.FAULT_RUN), [])).exit_code == 0
    assert reliability._record_ok(out) == ""
    assert reliability._fault_seen("controller raise", out, summary(out)) == "no controller_fault event"
    (out / "summary.json").write_text('{"complete": NaN}')
    assert "NaN is not JSON" in reliability._record_ok(out)


def test_interrupted_runs_leave_readable_records():
    part = reliability.interrupted_runs(3, seed=4)
    assert part["cases"] == 3 and part["clean"] == 3, part["unclean"]


def test_a_sweep_killed_and_resumed_loses_and_repeats_no_row_and_leaves_no_worker():
    part = reliability.interrupted_sweep(kills=1, draws=60, seed=5)
    assert part["kills"] == 1, "the sweep ended before it could be killed"
    assert part["clean"] == part["cases"] == 2 and part["orphans"] == 0, part["unclean"]
    assert part["rows"] == 9 * 60  # 4 × 2 grid cells and the oracle block, 60 draws each


def test_the_table_prints_every_part_and_what_is_not_clean():
    report = {"prompts:regex": {"cases": 3, "clean": 2, "p50_ms": 1, "p99_ms": 2, "max_ms": 3, "budget_ms": 5000,
                                "understood": 1, "questions": 0, "refused_long": 1, "seconds": 0.1,
                                "unclean": [{"case": 2, "problem": "no reply"}]}}
    text = reliability.table(report)
    assert "prompts:regex" in text and "NOT CLEAN prompts:regex" in text and "no reply" in text


# --- the reproductions ----------------------------------------------------------------------


def test_item1_a_config_without_parameters_runs_to_the_end(tmp_path):
    out = tmp_path / "r1"
    result = cli("run", CONFIGS / "navigation_env_a_regex.yaml", "--set", "environment.obstacles=[]",
                 "--out", out, "-q", "--set", "output.figures=false")
    assert result.exit_code == 0, result.output
    s = summary(out)
    assert s["complete"] and len(s["trials"]) == 3


def test_item3_a_nan_initial_state_is_exit_2_naming_the_field(tmp_path):
    result = cli("run", CONFIGS / "navigation_env_a_regex.yaml", "--set", "plant.x0=[.nan,-5,0,0]",
                 "--out", tmp_path / "r3")
    assert result.exit_code == 2 and "plant.x0[0]" in result.output and "finite" in result.output
    assert not (tmp_path / "r3").exists()


def test_item4_the_regex_extractor_is_fast_on_long_prompts_and_the_interpreter_limits_length():
    from chatmpc_core.runtime.experiment import load_experiment

    exp = load_experiment(CONFIGS / "navigation_env_a_regex.yaml")
    took = {}
    for size in (4_000, 50_000):
        prompt = ("Separate from the vase, but closer to the toy " * 2000)[:size]
        start = time.perf_counter()
        exp.extractor.extract(prompt)
        took[size] = time.perf_counter() - start
    assert took[50_000] < 2.0, took  # was more than 8 s
    result = exp.interpreter.interpret("Separate from the vase. " * 100)
    assert not result.understood and not result.changed and "500" in result.reply


def test_item8_a_negative_solver_iteration_limit_names_the_field():
    result = cli("validate", CONFIGS / "navigation_env_a_regex.yaml", "--set", "controller.solver_options={max_iter: -1}")
    assert result.exit_code == 2 and "controller.solver_options.max_iter" in result.output, result.output
    assert "Traceback" not in result.output


def test_item9_cbf_mpc_with_a_short_horizon_keeps_out_of_the_toy(tmp_path):
    out = tmp_path / "r9"
    result = cli("run", CONFIGS / "navigation_env_b_regex.yaml", "--set", "controller.horizon=6", "--out", out,
                 "-q", "--set", "output.figures=false")
    assert result.exit_code == 0, result.output
    trials = summary(out)["trials"]
    assert len(trials) == 3 and not any(t["collided"] for t in trials)
    assert all(d >= -1e-6 for t in trials for d in t["min_clearance"].values() if math.isfinite(d))


def test_item10_an_interrupt_while_the_record_is_set_up_still_leaves_a_summary(tmp_path, monkeypatch):
    # Found by the campaign: SIGINT 0.5 s into `chatmpc run` left a folder without summary.json.
    from chatmpc_core.runtime import session
    from chatmpc_core.runtime.experiment import load_experiment

    exp = load_experiment(CONFIGS / "navigation_env_a_regex.yaml", ["output.figures=false"])

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(session, "Runner", interrupted)
    with pytest.raises(KeyboardInterrupt):
        session.run_session(exp, tmp_path / "run")
    s = summary(tmp_path / "run")
    assert s["interrupted"] and not s["complete"] and s["trials"] == []
    assert reliability._run_record_ok(tmp_path / "run", "SIGINT", 130, figures=False) == ""
