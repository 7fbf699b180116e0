"""Scoring an extractor on labelled prompts (``chatmpc eval-intents``), and the targets it must meet."""

import json

import pytest

from conftest import CONFIGS, ROOT, write
from chatmpc_core.api.errors import ConfigError
from chatmpc_core.language.evaluation import format_report, read_dataset
from chatmpc_core.runtime.scoring import evaluate

DATA = ROOT / "tests" / "data"
NAVIGATION = CONFIGS / "navigation_env_a_regex.yaml"
DRIVING = CONFIGS / "driving_case1.yaml"


def sbert(intents, cache):
    return ["extractor.type=sbert_knn", f"extractor.intents={intents}", f"extractor.cache_dir={cache}"]


# --- the dataset format --------------------------------------------------------------------------


def test_a_dataset_is_intent_tab_prompt_with_comments_and_blank_lines(tmp_path):
    data = write(tmp_path / "d.tsv", "# a comment\n\naway_from_vase\tSeparate from the vase.\r\nnone\t  what time is it  \n")
    samples = read_dataset(data, {"away_from_vase"})
    assert [(s.line, s.intent, s.prompt) for s in samples] == [
        (3, "away_from_vase", "Separate from the vase."), (4, "none", "what time is it")]


def test_malformed_lines_are_reported_with_file_and_line(tmp_path):
    data = write(tmp_path / "bad.tsv", "away_from_vase\tok\nno tab here\nnone\t\n\tno intent\n")
    with pytest.raises(ConfigError) as err:
        read_dataset(data)
    lines = str(err.value).splitlines()
    assert lines == [
        f"{data}:2: expected 'intent<TAB>prompt' (no tab found)",
        f"{data}:3: empty prompt",
        f"{data}:4: empty intent",
    ]


def test_an_unknown_intent_names_the_known_ones(tmp_path):
    data = write(tmp_path / "d.tsv", "away_from_vase\tok\nclose_to_vase\ttypo in the label\n")
    with pytest.raises(ConfigError, match=r"d.tsv:2: unknown intent 'close_to_vase'; expected one of: "
                                          r"away_from_vase, none"):
        read_dataset(data, {"away_from_vase"})


def test_a_missing_or_empty_dataset_is_bad_input(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        read_dataset(tmp_path / "nowhere.tsv")
    with pytest.raises(ConfigError, match="no labelled prompts"):
        read_dataset(write(tmp_path / "empty.tsv", "# nothing\n"))


# --- the result ------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def regex_result(tmp_path_factory):
    data = write(tmp_path_factory.mktemp("eval") / "small.tsv", "\n".join([
        "away_from_vase\tSeparate from the vase.",
        "away_from_vase\tYou are too close to the vase.",
        "closer_to_toy\tYou don't have to be so careful about the toy.",
        "closer_to_toy\tCosy up to the toy.",  # the regex knows no "cosy up": rejected
        "none\tis it going to rain?",
        "none\tthe vase is too close to the wall",  # a regex false positive
    ]) + "\n")
    return evaluate(NAVIGATION, data)


def test_the_result_counts_accuracy_rejection_and_confusion(regex_result):
    r = regex_result
    assert r["extractor"] == "RegexExtractor" and r["config"] == str(NAVIGATION)
    assert r["counts"] == {"prompts": 6, "in_scope": 4, "out_of_scope": 2}
    assert r["accuracy"] == 0.75 and r["false_rejection_rate"] == 0.25 and r["rejection_rate"] == 0.5
    assert r["per_intent"]["closer_to_toy"] == {"n": 2, "correct": 1, "accuracy": 0.5}
    assert r["confusion"] == {
        "away_from_vase": {"away_from_vase": 2},
        "closer_to_toy": {"closer_to_toy": 1, "none": 1},
        "none": {"none": 1, "away_from_vase": 1},
    }
    assert [(e["line"], e["expected"], e["got"]) for e in r["errors"]] == [
        (4, "closer_to_toy", "none"), (6, "none", "away_from_vase")]


def test_the_result_times_prompts_and_the_build_and_is_json(regex_result):
    r = regex_result
    assert set(r["latency_ms"]) == {"median", "p50", "p90", "p95", "mean", "max"}
    assert 0 <= r["latency_ms"]["median"] <= r["latency_ms"]["p90"] <= r["latency_ms"]["max"]
    assert 0 <= r["cpu_ms"]["median"] <= r["cpu_ms"]["p90"]
    assert r["build_seconds"]["experiment"] > 0 and r["build_seconds"]["extractor"] is None
    assert json.loads(json.dumps(r)) == r


def test_the_report_is_a_table_with_the_errors(regex_result):
    text = format_report(regex_result)
    assert "accuracy 75.0%" in text and "rejected 50.0%" in text
    assert "closer_to_toy     2    50.0%  closer_to_toy 1, none 1" in text
    assert "line 4: expected closer_to_toy, got none" in text


def test_labels_are_checked_against_the_extractor_intents(tmp_path):
    data = write(tmp_path / "d.tsv", "obstacle_front\tobstacle ahead\n")
    with pytest.raises(ConfigError, match="unknown intent 'obstacle_front'"):
        evaluate(NAVIGATION, data)


# --- the targets, with the packaged model ----------------------------------------------------------


@pytest.mark.parametrize(
    "config, intents, dataset",
    [
        (NAVIGATION, "intents/navigation.yaml", "navigation_dev.tsv"),
        (DRIVING, "intents/driving.yaml", "driving_dev.tsv"),
    ],
)
def test_sbert_knn_meets_the_targets_on_the_development_sets(config, intents, dataset, tmp_path):
    r = evaluate(config, DATA / dataset, sbert(intents, tmp_path))
    assert r["extractor"] == "SbertKnnExtractor"
    assert r["counts"]["in_scope"] >= 60 and r["counts"]["out_of_scope"] >= 25
    assert r["accuracy"] >= 0.95, format_report(r)
    assert r["rejection_rate"] >= 0.90, format_report(r)
    assert r["build_seconds"]["extractor"] > 0


# --- full markers per line -----------------------------------------------------------------------


def test_a_line_may_give_a_full_marker_instead_of_an_intent(tmp_path):
    data = write(tmp_path / "d.tsv", "vase=-1,toy=+1\tGive the vase room, go closer to the toy.\n"
                 "toy=1, vase=0\tnearer the toy\naway_from_vase\tSeparate from the vase.\nnone\thello\n")
    samples = read_dataset(data, {"away_from_vase"}, {"vase", "toy"})
    assert [(s.intent, s.marker) for s in samples] == [
        ("toy=+1,vase=-1", {"vase": -1, "toy": 1}), ("toy=+1", {"toy": 1}),
        ("away_from_vase", None), ("none", {})]


def test_bad_markers_are_reported_with_file_and_line(tmp_path):
    data = write(tmp_path / "d.tsv", "vase=2\ta\nlamp=-1\tb\nvase=-1,vase=1\tc\nvase\td\n")
    with pytest.raises(ConfigError) as err:
        read_dataset(data, {"away_from_vase"}, {"vase", "toy"})
    assert str(err.value).splitlines() == [
        f"{data}:1: bad marker value 'vase=2'; values are -1, 0 or +1",
        f"{data}:2: unknown parameter 'lamp'; expected one of: toy, vase",
        f"{data}:3: parameter 'vase' given twice",
        f"{data}:4: unknown intent 'vase'; expected one of: away_from_vase, none",
    ]


def test_marker_scores_count_exact_matches_wrong_signs_questions_and_components(tmp_path):
    data = write(tmp_path / "m.tsv", "\n".join([
        "vase=-1\tSeparate from the vase.",                      # exact
        "away_from_toy\tYou are too close to the toy.",           # exact, by intent name
        "vase=+1\tYou are too close to the vase.",                # the opposite: a wrong sign
        "toy=+1\tis it going to rain?",                           # rejected: not exact, no wrong sign
        "none\thello there",                                      # rejected: exact (zero marker)
    ]) + "\n")
    r = evaluate(NAVIGATION, data)
    m = r["markers"]
    assert m["n"] == 5 and m["exact_match"] == 0.6 and m["wrong_sign"] == 0.2 and m["spurious"] == 0.0
    assert m["single"] == {"n": 4, "exact_match": 0.5, "wrong_sign": 0.25}
    assert r["question_rate"] == 0.0
    assert r["component_confusion"]["vase"] == {"-1": {"-1": 1}, "+1": {"-1": 1}, "0": {"0": 3}}
    assert r["component_confusion"]["toy"] == {"-1": {"-1": 1}, "+1": {"0": 1}, "0": {"0": 3}}
    assert r["confusion"]["vase=+1"] == {"vase=-1": 1}
    assert [e["wrong_sign"] for e in r["errors"]] == [True, False]
    assert 0 <= r["latency_ms"]["p50"] <= r["latency_ms"]["p95"]
    text = format_report(r)
    assert "exact 60.0%   any wrong sign 20.0%" in text and "asked back 0.0%" in text


def test_a_prompt_on_which_the_extractor_raises_counts_as_not_understood():
    from chatmpc_core import Intent, IntentExtractor
    from chatmpc_core.language.evaluation import Sample, evaluate_extractor

    class Flaky(IntentExtractor):
        def extract(self, prompt):
            if "boom" in prompt:
                raise TimeoutError("too slow")
            return Intent(prompt, "x", {"vase": -1}, 1.0, True)

    r = evaluate_extractor(Flaky(None, None), [
        Sample(1, "vase=-1", "go", {"vase": -1}), Sample(2, "vase=-1", "boom", {"vase": -1})])
    assert r["failures"] == 1 and r["markers"]["exact_match"] == 0.5
    assert r["errors"] == [{"line": 2, "prompt": "boom", "expected": "vase=-1", "got": "none",
                            "confidence": 0.0, "wrong_sign": False, "error": "TimeoutError: too slow"}]
