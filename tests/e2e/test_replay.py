"""Records as data: the loader, chatmpc replay and chatmpc compare.

"Exact" replay (same config, same seed): summary.json is equal field for field except each
trial's ``solve_time_ms`` (wall-clock timings) and the added ``replayed_from``; every trajectory
row is equal except its ``solve_time_ms`` cell; every prompt and interpretation event is equal
except ``t``, ``latency_ms`` and the added ``source``/``replayed_from``.
"""

import csv
import json
import shutil
from pathlib import Path

import pytest

from conftest import CONFIGS, ROOT

DATA = ROOT / "tests" / "data"
SESSION = DATA / "replay_session.yaml"
RECORDS = DATA / "records"
REGEX_A = CONFIGS / "navigation_env_a_regex.yaml"
NO_FIGS = ("--set", "output.figures=false")
# For sessions run without the CLI (whose records do not name their config files): an absolute
# intents path makes the record's config.yaml replayable wherever it is.
INTENTS = ("--set", f"extractor.intents={CONFIGS / 'intents' / 'navigation.yaml'}")


def _summary(path: Path) -> dict:
    return json.loads((path / "summary.json").read_text())


def _events(path: Path, *kinds) -> list[dict]:
    rows = [json.loads(line) for line in (path / "events.jsonl").read_text().splitlines() if line]
    return [e for e in rows if not kinds or e["event"] in kinds]


def _rows(path: Path, trial: int) -> list[dict]:
    with open(path / "trajectories" / f"trial_{trial:02d}.csv", newline="") as f:
        return [{k: v for k, v in r.items() if k != "solve_time_ms"} for r in csv.DictReader(f)]


def _without_timings(summary: dict) -> dict:
    out = {k: v for k, v in summary.items() if k != "replayed_from"}
    out["trials"] = [{k: v for k, v in t.items() if k != "solve_time_ms"} for t in summary["trials"]]
    return out


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """A real run of the replay session (regex extractor): before- and during-trial prompts."""
    import subprocess
    import sys

    out = tmp_path_factory.mktemp("rec") / "session"
    result = subprocess.run([sys.executable, "-m", "chatmpc_core.cli.app", "run", str(SESSION), "--out", str(out),
                             "-q", *NO_FIGS], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert result.returncode == 0, result.stderr
    return out


def test_replay_against_its_own_config_is_exact(chatmpc, session, tmp_path):
    out = tmp_path / "replayed"
    result = chatmpc("replay", session, "--out", out, "-q", *NO_FIGS)
    assert result.returncode == 0, result.stderr
    assert "replaying 5 prompt(s) over 3 trial(s)" in result.stderr
    original, replayed = _summary(session), _summary(out)
    assert original["record_format"] == replayed["record_format"] == 2
    assert _without_timings(replayed) == _without_timings(original)
    assert replayed["replayed_from"]["record"] == str(session)
    assert replayed["replayed_from"]["config"] == "recorded"
    versions = json.loads((out / "versions.json").read_text())
    assert versions["record_format"] == 2 and versions["replayed_from"]["record"] == str(session)
    # The run named its config files; the recorded config's relative intents path resolved there.
    assert json.loads((session / "versions.json").read_text())["config_files"][0] == str(SESSION)
    assert "intents: intents/navigation.yaml" in (session / "config.yaml").read_text()
    for trial in (1, 2, 3):
        assert _rows(out, trial) == _rows(session, trial)
    drop = ("t", "latency_ms", "source", "replayed_from")
    before = [{k: v for k, v in e.items() if k not in drop} for e in _events(session, "prompt", "interpretation")]
    after = _events(out, "prompt", "interpretation")
    assert [{k: v for k, v in e.items() if k not in drop} for e in after] == before
    # Each says where it came from: the trial and step of the recorded prompt.
    assert all(e["source"] == "replay" for e in after)
    origins = [(e["prompt"], e["replayed_from"]["trial"], e["replayed_from"]["step"]) for e in after
               if e["event"] == "interpretation"]
    assert origins == [
        ("Separate from the vase.", 1, 6),
        ("You don't have to be so careful about the toy.", 2, None),
        ("Keep away from the toy.", 2, 4),
        ("undo", 2, 9),
        ("is it going to rain?", 3, None),
    ]
    assert all(e["replayed_from"]["source"] == "scripted" and e["replayed_from"]["record"] == str(session)
               for e in after)
    # The replay's own config holds the script, so it can be run (or replayed) again.
    config = (out / "config.yaml").read_text()
    assert "type: replay" in config and "Keep away from the toy." in config


def test_relative_paths_resolve_next_to_the_config_files_a_record_names(chatmpc, tmp_path):
    """A replay's record names its config files: its config.yaml's relative intents path
    (intents/navigation.yaml) resolves there, so it replays without --config."""
    first = tmp_path / "first"
    result = chatmpc("replay", RECORDS / "format1", "--config", DATA / "format1_session.yaml",
                     "--out", first, "-q", *NO_FIGS)
    assert result.returncode == 0, result.stderr
    versions = json.loads((first / "versions.json").read_text())
    assert versions["config_files"][0] == str(DATA / "format1_session.yaml")
    assert "intents: intents/navigation.yaml" in (first / "config.yaml").read_text()
    again = tmp_path / "again"
    result = chatmpc("replay", first, "--out", again, "-q", *NO_FIGS)
    assert result.returncode == 0, result.stderr
    assert _without_timings(_summary(again)) == _without_timings(_summary(first))
    origins = {e["replayed_from"]["record"] for e in _events(again, "interpretation")}
    assert origins == {str(first)}


def test_prompts_during_trials_keep_their_step_against_another_setup(chatmpc, session, tmp_path):
    out = tmp_path / "env_b"
    result = chatmpc("replay", session, "--config", CONFIGS / "navigation_env_b_regex.yaml",
                     "--set", "runtime.max_steps=60", "--out", out, "-q", *NO_FIGS)
    assert result.returncode == 0, result.stderr
    steps = [(e["trial"], e["step"], e["prompt"]) for e in _events(out, "prompt")]
    assert steps == [(t, s, p) for t, s, p in
                     [(e["trial"], e["step"], e["prompt"]) for e in _events(session, "prompt")]]
    assert steps == [(1, 6, "Separate from the vase."), (2, 4, "Keep away from the toy."), (2, 9, "undo")]
    summary = _summary(out)
    assert summary["name"] == "navigation_env_b_regex"
    assert summary["replayed_from"]["config"].endswith("navigation_env_b_regex.yaml")
    assert summary["trials"][0]["min_distance"] != _summary(session)["trials"][0]["min_distance"]


def test_a_chat_session_replays_with_the_person_stopping_where_they_stopped(chatmpc, tmp_path):
    chat = tmp_path / "chat"
    said = "\nSeparate from the vase.\nwhat's the weather?\n\nthe vase makes me nervous\nquit\n"
    result = chatmpc("chat", REGEX_A, "--out", chat, *NO_FIGS, input=said)
    assert result.returncode == 0, result.stderr
    out = tmp_path / "replayed"
    result = chatmpc("replay", chat, "--set", "updater.eta0=4", "--out", out, "-q", *NO_FIGS)
    assert result.returncode == 0, result.stderr
    summary = _summary(out)
    assert len(summary["trials"]) == len(_summary(chat)["trials"]) == 2 and summary["complete"]
    assert summary["trials"][1]["theta"]["vase"] == pytest.approx(0.1)  # θ_vase 0.4 / 4: the other η applied
    said_again = [(e["trial"], e["prompt"], e["replayed_from"]["source"]) for e in _events(out, "interpretation")]
    assert said_again == [(2, "Separate from the vase.", "console"), (2, "what's the weather?", "console"),
                          (3, "the vase makes me nervous", "console")]


def test_a_prompt_a_shorter_trial_never_reaches_moves_before_the_next(chatmpc, session, tmp_path):
    out = tmp_path / "short"
    result = chatmpc("replay", session, "--set", "runtime.max_steps=5", "--out", out, "-q", *NO_FIGS)
    assert result.returncode == 0, result.stderr
    moved = _events(out, "replay_moved")
    assert [(m["prompt"], m["trial"], m["step"], m["ended_at_step"], m["moved_to"]) for m in moved] == [
        ("Separate from the vase.", 1, 6, 4, "before trial 2"), ("undo", 2, 9, 4, "before trial 3")]
    said = [(e["trial"], e["step"], e["prompt"]) for e in _events(out, "interpretation")]
    assert said == [
        (2, None, "Separate from the vase."), (2, None, "You don't have to be so careful about the toy."),
        (2, 5, "Keep away from the toy."), (3, None, "undo"), (3, None, "is it going to rain?")]


def test_replay_with_another_extractor_shows_where_understanding_differed(chatmpc, tmp_path):
    """A session recorded with sbert_knn, replayed with the regex extractor."""
    recorded = RECORDS / "sbert_session"
    out = tmp_path / "regex"
    result = chatmpc("replay", recorded, "--config", REGEX_A, "--set", "runtime.max_steps=60",
                     "--out", out, "-q", *NO_FIGS)
    assert result.returncode == 0, result.stderr
    cmp_out = tmp_path / "cmp"
    result = chatmpc("compare", recorded, out, "--json", "--out", cmp_out)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert [r["components"]["extractor"] for r in report["records"]] == ["sbert_knn", "regex"]
    assert report["records"][1]["replayed_from"]["record"] == str(recorded)
    by_trial = {row["trial"]: row for row in report["trials"]}
    assert by_trial[1]["differs"] == []
    two = by_trial[2]
    assert {"prompts", "theta_final", "min_clearance"} <= set(two["differs"])
    sbert, regex = (e["prompts"] for e in two["records"])
    assert [p["text"] for p in sbert] == [p["text"] for p in regex] == [
        "I'm worried you'll knock the vase over.", "Don't be so timid around the toy."]
    # Both understand the worry about the vase; only sbert_knn understands "timid" about the toy.
    assert sbert[0]["intent"] == regex[0]["intent"] == "away_from_vase"
    assert sbert[0]["marker"] == regex[0]["marker"] == {"vase": -1, "toy": 0}
    assert sbert[0]["same"] is True and regex[0]["same"] is True
    assert sbert[1]["intent"] == "closer_to_toy" and sbert[1]["marker"] == {"vase": 0, "toy": 1}
    assert regex[1]["intent"] is None and not regex[1]["understood"] and "did not understand" in regex[1]["reply"]
    assert sbert[1]["same"] is False and regex[1]["same"] is False
    assert sbert[1]["step"] == regex[1]["step"] == 8
    assert regex[1]["source"] == "replay"
    # The text report marks the prompts understood differently.
    text = chatmpc("compare", recorded, out, "--no-figures")
    assert text.returncode == 0, text.stderr
    assert "≠ “Don't be so timid around the toy.”" in text.stdout
    assert "not understood: Sorry, I did not understand that" in text.stdout
    # The figures and the JSON are written in the chosen folder only.
    assert sorted(p.name for p in cmp_out.iterdir()) == ["compare.json", "theta.png", "trajectories.png"]
    assert json.loads((cmp_out / "compare.json").read_text())["trials"] == report["trials"]
    assert all(Path(p).parent == cmp_out for p in report["figures"])


def test_compare_json_of_identical_runs(chatmpc, session, tmp_path):
    out = tmp_path / "again"
    assert chatmpc("replay", session, "--out", out, "-q", *NO_FIGS).returncode == 0
    result = chatmpc("compare", session, out, "--json", "--no-figures")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert [row["trial"] for row in report["trials"]] == [1, 2, 3]
    assert all(row["differs"] == [] for row in report["trials"])
    first = report["trials"][1]["records"][0]
    assert set(first) >= {"theta", "theta_final", "reached_goal", "collided", "min_distance",
                          "min_clearance", "steps", "prompts"}
    assert [(p["text"], p["step"], p["intent"], p["same"]) for p in first["prompts"]] == [
        ("You don't have to be so careful about the toy.", None, "closer_to_toy", True),
        ("Keep away from the toy.", 4, "away_from_toy", True),
        ("undo", 9, None, True),
    ]
    assert first["prompts"][2]["command"] == "undo"
    assert not (tmp_path / "runs").exists()


def test_compare_shows_understanding_fields_other_versions_add(chatmpc, session, tmp_path):
    """An interpretation with a clarification question (fields a newer interpreter adds) is
    shown, and differs from a record without them."""
    asked = shutil.copytree(session, tmp_path / "asked")
    lines = (asked / "events.jsonl").read_text().splitlines()
    for i, line in enumerate(lines):
        e = json.loads(line)
        if e["event"] == "interpretation" and e["prompt"] == "Keep away from the toy.":
            e.update(intent=None, understood=False, question="More room for the toy, or for the vase?",
                     options=[{"label": "toy", "marker": {"toy": -1}}, {"label": "vase", "marker": {"vase": -1}}])
            lines[i] = json.dumps(e)
    (asked / "events.jsonl").write_text("\n".join(lines) + "\n")
    result = chatmpc("compare", session, asked, "--json", "--no-figures")
    assert result.returncode == 0, result.stderr
    trial2 = json.loads(result.stdout)["trials"][1]
    plain, question = (e["prompts"][1] for e in trial2["records"])
    assert "question" not in plain and question["question"] == "More room for the toy, or for the vase?"
    assert question["options"][0]["label"] == "toy" and question["same"] is False
    assert trial2["records"][0]["prompts"][0]["same"] is True
    text = chatmpc("compare", session, asked, "--no-figures").stdout
    assert "question: More room for the toy, or for the vase?" in text
    assert text.count("question:") == 1


def test_a_format_1_record_loads_and_replays(chatmpc, tmp_path):
    from chatmpc_core.records.loader import load_record, to_frames

    old = RECORDS / "format1"
    rec = load_record(old)
    assert rec.format == 1 and rec.complete and "record_format" not in rec.summary
    assert [(p.text, p.trial, p.step, p.source) for p in rec.prompts()] == [
        ("Separate from the vase.", 1, 5, "scripted"),
        ("You don't have to be so careful about the toy.", 2, None, "scripted"),
    ]
    assert rec.prompts()[0].interpretation["step"] == 6  # applied at the next step
    frames = to_frames([old])
    assert list(frames["trials"]["trial"]) == [1, 2]
    assert frames["trials"]["theta.vase"].tolist() == [0.4, 0.2]
    assert set(frames["steps"]["trial"]) == {1, 2} and "px" in frames["steps"]
    # Its config's relative paths pointed next to configs it does not name: a clear message.
    result = chatmpc("replay", old, "--out", tmp_path / "x", "-q")
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "intents file not found" in result.stderr and "give --config" in result.stderr
    out = tmp_path / "replayed"
    result = chatmpc("replay", old, "--config", DATA / "format1_session.yaml", "--out", out, "-q", *NO_FIGS)
    assert result.returncode == 0, result.stderr
    # Every field the old record has is reproduced (newer versions add fields, e.g. ended_by).
    new, old_summary = _without_timings(_summary(out)), _without_timings(rec.summary)
    assert new["record_format"] == 2
    assert {k: new[k] for k in old_summary if k != "trials"} == {k: v for k, v in old_summary.items() if k != "trials"}
    # Distances agree within the QP solver's tolerance: the record may come from another solver
    # build or machine (floats are never compared to the last bit).
    replayed = [{k: t[k] for k in o} for t, o in zip(new["trials"], old_summary["trials"])]
    assert _close(replayed, old_summary["trials"]), (replayed, old_summary["trials"])


def _close(got, want, rel=1e-5, abs_=1e-6) -> bool:
    """Equal, floats within ``rel`` / ``abs_`` (nested dicts and lists)."""
    if isinstance(want, dict):
        return isinstance(got, dict) and got.keys() == want.keys() and all(_close(got[k], want[k]) for k in want)
    if isinstance(want, list):
        return isinstance(got, list) and len(got) == len(want) and all(map(_close, got, want))
    if isinstance(want, float):
        return got == pytest.approx(want, rel=rel, abs=abs_)
    return got == want


def _truncate(src: Path, dst: Path) -> Path:
    """What an interrupted run leaves: trial 3 started, events cut mid-line, summary of 2 trials."""
    shutil.copytree(src, dst)
    lines = (dst / "events.jsonl").read_text().splitlines(keepends=True)
    starts = [i for i, line in enumerate(lines) if '"event": "trial_start", "trial": 3' in line]
    kept = lines[: starts[0] + 1]
    (dst / "events.jsonl").write_text("".join(kept) + lines[starts[0] + 1][:40])
    summary = _summary(dst)
    summary["complete"] = False
    summary["trials"] = summary["trials"][:2]
    (dst / "summary.json").write_text(json.dumps(summary))
    (dst / "trajectories" / "trial_03.csv").write_text(
        (src / "trajectories" / "trial_03.csv").read_text()[:300])
    return dst


def test_a_truncated_record_is_replayed_as_far_as_it_goes(chatmpc, session, tmp_path):
    from chatmpc_core.records.loader import load_record

    cut = _truncate(session, tmp_path / "cut")
    rec = load_record(cut)
    assert rec.truncated and rec.started_trials == [1, 2, 3]
    assert any("cut off" in n for n in rec.notes)
    assert rec.trials[2]["complete"] is False
    # The prompt before trial 3 was interpreted before trial 3 started; it is kept.
    assert [p.text for p in rec.prompts()][-1] == "is it going to rain?"
    out = tmp_path / "replayed"
    result = chatmpc("replay", cut, "--out", out, "-q", *NO_FIGS)
    assert result.returncode == 0, result.stderr
    assert "did not finish" in result.stderr and "as far as it goes" in result.stderr
    assert "3 trial(s) and the 5 prompt(s) recorded" in result.stderr
    replayed = _summary(out)
    assert replayed["complete"] and len(replayed["trials"]) == 3
    assert replayed["replayed_from"]["complete"] is False
    assert _without_timings(replayed)["trials"][:2] == _without_timings(_summary(session))["trials"][:2]
    text = chatmpc("compare", cut, out, "--no-figures")
    assert text.returncode == 0 and "INCOMPLETE" in text.stdout


def test_bad_records_get_a_clear_message(chatmpc, session, tmp_path):
    future = shutil.copytree(session, tmp_path / "future")
    summary = _summary(future)
    summary["record_format"] = 99
    (future / "summary.json").write_text(json.dumps(summary))
    for command in (("compare", future), ("replay", future)):
        result = chatmpc(*command)
        assert result.returncode == 2 and "Traceback" not in result.stderr
        assert f"{future}/summary.json" in result.stderr and "format 99 is newer" in result.stderr
    broken = shutil.copytree(session, tmp_path / "broken")
    lines = (broken / "events.jsonl").read_text().splitlines()
    lines[2] = lines[2][:20]
    (broken / "events.jsonl").write_text("\n".join(lines) + "\n")
    result = chatmpc("compare", broken, "--no-figures")
    assert result.returncode == 2 and f"{broken}/events.jsonl:3" in result.stderr
    result = chatmpc("compare", tmp_path)
    assert result.returncode == 2 and "not a record folder" in result.stderr


def test_to_frames_of_many_records(session):
    from chatmpc_core.records.loader import to_frames

    frames = to_frames([session, RECORDS / "sbert_session"])
    trials, steps, prompts, events = (frames[k] for k in ("trials", "steps", "prompts", "events"))
    assert set(trials["record"]) == {str(session), str(RECORDS / "sbert_session")}
    assert len(trials) == 6 and {"theta.vase", "min_clearance.toy", "reached_goal"} <= set(trials.columns)
    assert {"record", "trial", "step", "px", "py", "theta_vase"} <= set(steps.columns)
    assert len(steps) == sum(t for t in trials["steps"])
    mine = prompts[prompts["record"] == str(session)]
    assert mine["text"].tolist()[:3] == [
        "Separate from the vase.", "You don't have to be so careful about the toy.", "Keep away from the toy."]
    assert mine["step"].isna().tolist() == [False, True, False, False, True]
    assert {"record", "event", "t"} <= set(events.columns)
    assert (events["event"] == "trial_start").sum() == 6


def test_a_served_session_replays_with_its_restarts_and_early_ends(tmp_path):
    """Prompts said to the run's control (as a served page does), a restarted trial and a trial
    the person ended early are replayed at the same steps, and the summary is the same."""
    from chatmpc_core.runtime.experiment import load_experiment
    from chatmpc_core.records.loader import load_record
    from chatmpc_core.runtime.replay import prepare
    from chatmpc_core.runtime.control import RunControl, RunListener
    from chatmpc_core.runtime.session import run_session

    sets = [s for s in (*NO_FIGS, *INTENTS) if s != "--set"] + ["runtime.trials=3", "user.prompts=[]"]
    exp = load_experiment(SESSION, sets)
    control = RunControl()
    restarted = []

    class Person(RunListener):
        def on_step(self, frame):
            if (frame.trial, frame.step) == (1, 3):
                control.say("Separate from the vase.", source="browser")
            elif (frame.trial, frame.step) == (1, 10):
                control.next_trial()
            elif (frame.trial, frame.step) == (2, 5) and not restarted:
                restarted.append(True)
                control.say("Keep away from the toy.", source="browser")
                control.restart_trial()
            elif (frame.trial, frame.step) == (2, 7) and restarted:
                control.say("undo", source="browser")

    served = tmp_path / "served"
    original = run_session(exp, served, control=control, listener=Person(), figures=False)
    rec = load_record(served)
    assert [(p.text, p.trial, p.step, p.attempt, p.source) for p in rec.prompts()] == [
        ("Separate from the vase.", 1, 4, 0, "browser"),
        ("Keep away from the toy.", 2, 6, 0, "browser"),
        ("undo", 2, 8, 1, "browser"),
    ]
    assert rec.restarts == [{"trial": 2, "attempt": 0, "step": 6}]
    assert rec.endings == [{"trial": 1, "step": 11, "by": "user"}]

    plan = prepare(served)
    out = tmp_path / "replayed"
    replayed = plan.run(out, figures=False)
    assert _without_timings(replayed) == _without_timings(original)
    assert _without_timings(_summary(out)) == _without_timings(_summary(served))
    assert [(e["trial"], e["step"]) for e in _events(out, "trial_restart")] == [(2, 6)]
    assert [e["replayed_from"]["source"] for e in _events(out, "interpretation")] == ["browser"] * 3


def test_an_experiment_b_record_replays_exactly(chatmpc, tmp_path):
    """Bicycle + MPPI (seeded sampling), a prompt during trial 2."""
    config = CONFIGS / "driving_case1_regex.yaml"
    recorded, out = tmp_path / "drive", tmp_path / "replayed"
    assert chatmpc("run", config, "--out", recorded, "-q", *NO_FIGS).returncode == 0
    result = chatmpc("replay", recorded, "--config", config, "--out", out, "-q", *NO_FIGS)
    assert result.returncode == 0, result.stderr
    assert _without_timings(_summary(out)) == _without_timings(_summary(recorded))
    assert [(e["trial"], e["step"]) for e in _events(out, "prompt")] == [
        (e["trial"], e["step"]) for e in _events(recorded, "prompt")] != []
    assert _rows(out, 2) == _rows(recorded, 2)


def test_a_simulated_users_prompts_are_replayed_as_recorded(chatmpc, tmp_path):
    recorded, out = tmp_path / "sim", tmp_path / "replayed"
    user = "user={type: gradient_oracle, theta_star: {vase: 0.1, toy: 0.8}}"
    result = chatmpc("run", REGEX_A, "--out", recorded, "-q", *NO_FIGS, "--set", user,
                     "--set", "runtime.trials=3")
    assert result.returncode == 0, result.stderr
    assert chatmpc("replay", recorded, "--out", out, "-q", *NO_FIGS).returncode == 0
    assert _without_timings(_summary(out)) == _without_timings(_summary(recorded))
    said = [(e["trial"], e["prompt"], e["replayed_from"]["source"]) for e in _events(out, "interpretation")]
    assert said == [(e["trial"], e["prompt"], "gradient_oracle") for e in _events(recorded, "interpretation")]
    assert len(said) == 6  # two sentences before each trial
