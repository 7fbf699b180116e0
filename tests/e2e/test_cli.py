"""The CLI contract: interpret --json, validate, chat."""

import json

from conftest import CONFIGS


def test_interpret_json_one_object_per_prompt(chatmpc, tmp_path):
    more = tmp_path / "prompts.txt"
    more.write_text("Too close to the toy.\n\nundo\n")
    result = chatmpc(
        "interpret", CONFIGS / "navigation_env_a.yaml",
        "Separate from the vase.", "is it going to rain?", "--file", more, "--json",
    )
    assert result.returncode == 0, result.stderr
    rows = [json.loads(line) for line in result.stdout.splitlines()]
    assert [r["prompt"] for r in rows] == [
        "Separate from the vase.", "is it going to rain?", "Too close to the toy.", "", "undo"]
    vase, rain, toy, empty, undo = rows
    assert empty["reply"] == "empty prompt; nothing changed" and empty["theta"] == toy["theta"]
    assert empty["marker"] == {"vase": 0, "toy": 0} and not empty["understood"]
    assert vase["intent"] == "away_from_vase" and vase["marker"] == {"vase": -1, "toy": 0}
    assert vase["understood"] and 0 <= vase["confidence"] <= 1
    assert rain["intent"] is None and rain["marker"] == {"vase": 0, "toy": 0} and not rain["understood"]
    assert toy["marker"] == {"vase": 0, "toy": -1}
    assert undo["command"] == "undo" and undo["theta"] == {"vase": 0.2, "toy": 0.4}
    for r in rows:
        assert set(r) >= {"prompt", "intent", "marker", "confidence", "understood"}


def test_interpret_needs_a_prompt(chatmpc):
    result = chatmpc("interpret", CONFIGS / "navigation_env_a.yaml")
    assert result.returncode == 2 and "at least one prompt" in result.stderr


def test_validate(chatmpc):
    result = chatmpc("validate", CONFIGS / "navigation_env_b.yaml")
    assert result.returncode == 0, result.stderr
    assert "valid" in result.stdout and "vase=0.4" in result.stdout


def test_chat_with_a_person_at_the_terminal(chatmpc, tmp_path):
    out = tmp_path / "chat"
    said = "\nSeparate from the vase.\nwhat's the weather?\n\nquit\n"
    result = chatmpc("chat", CONFIGS / "navigation_env_a.yaml", "--out", out, "--set",
                     "output.figures=false", input=said)
    assert result.returncode == 0, result.stderr
    assert "Keeping more distance from the vase: θ_vase 0.40 → 0.20" in result.stdout
    assert "did not understand" in result.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert [t["theta"]["vase"] for t in summary["trials"]] == [0.4, 0.2]
    assert summary["complete"]


def test_prompts_piped_ahead_of_quit_are_answered_before_it_stops(chatmpc, tmp_path):
    out = tmp_path / "chat"
    # The factored classifier asks back about a bare "The vase." (the aspect model rejects it): the
    # question and its answer piped ahead of quit are what is tested here.
    result = chatmpc("chat", CONFIGS / "navigation_env_a.yaml", "--out", out, "--set",
                     "output.figures=false", "--set", "extractor.classifier=factored",
                     input="Separate from the vase.\nThe vase.\nmore\nquit\n")
    assert result.returncode == 0, result.stderr
    assert "Keeping more distance from the vase: θ_vase 0.40 → 0.20" in result.stdout
    assert "More distance from the vase, or less?" in result.stdout
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    said = [e for e in events if e.get("event") == "interpretation"]
    assert len(said) == 3 and said[-1].get("answered_question")
