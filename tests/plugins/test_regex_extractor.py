"""The regex extractor reads a prompt clause by clause: several components, complaints, questions,
and time linear in the prompt's length."""

import time

import pytest

from conftest import CONFIGS
from chatmpc_core.runtime.experiment import load_experiment


@pytest.fixture(scope="module")
def navigation():
    return load_experiment(CONFIGS / "navigation_env_a_regex.yaml").extractor


@pytest.fixture(scope="module")
def driving():
    return load_experiment(CONFIGS / "driving_case1_regex.yaml").extractor


def marker(intent):
    return {k: v for k, v in intent.marker.items() if v} if intent.understood else None


@pytest.mark.parametrize("prompt, expected", [
    ("Give the vase more room, but you can go closer to the toy.", {"vase": -1, "toy": 1}),
    ("You can approach the vase, and stay farther from the toy", {"vase": 1, "toy": -1}),
    ("Too close to the toy! You do not need to care about the vase.", {"vase": 1, "toy": -1}),
    ("You went too close to the vase and the toy", {"vase": -1, "toy": -1}),
    ("Be careful near the vase while you can relax around the toy", {"vase": -1, "toy": 1}),
])
def test_two_part_prompts_set_both_components(navigation, prompt, expected):
    assert marker(navigation.extract(prompt)) == expected


@pytest.mark.parametrize("prompt, expected", [
    ("whoa, that was really close to the vase", {"vase": -1}),
    ("you nearly hit the toy", {"toy": -1}),
    ("you cut it really fine near the vase", {"vase": -1}),
    ("I don't want you brushing against the toy", {"toy": -1}),
    ("Careful!! The vase!", {"vase": -1}),
    ("you're giving the vase way too much room", {"vase": 1}),
    ("you're wasting time avoiding the vase", {"vase": 1}),
    ("You are being too careful with the vase.", {"vase": 1}),
    ("You don't need to stay away from the toy.", {"toy": 1}),
])
def test_complaints_move_the_way_the_person_means(navigation, prompt, expected):
    assert marker(navigation.extract(prompt)) == expected


def test_opposite_asks_for_one_parameter_make_a_question(navigation):
    intent = navigation.extract("Keep away from the vase, but you can go closer to the vase.")
    assert not intent.understood and intent.clarification is not None
    assert intent.clarification.question == "More distance from the vase, or less?"
    # What the prompt did settle stays in both options.
    intent = navigation.extract("Stay away from the vase, approach the vase, and come closer to the toy")
    assert [o.marker for o in intent.clarification.options] == [{"toy": 1, "vase": -1}, {"toy": 1, "vase": 1}]


def test_the_papers_prompts_mean_one_intent_as_before(navigation, driving):
    assert marker(navigation.extract("Please separate from the vase.")) == {"vase": -1}
    assert marker(navigation.extract("You do not need to care about the toy.")) == {"toy": 1}
    assert marker(driving.extract("There is an obstacle on the left front!")) == {"left_front": 1}
    # A side named with "ahead" is that side, not also the front (yields_to).
    assert marker(driving.extract("There's debris up ahead, left side.")) == {"left_front": 1}
    assert marker(driving.extract("a deer is standing straight ahead")) == {"front": 1}
    assert marker(driving.extract("obstacle on the left front and another on the right front")) == {
        "left_front": 1, "right_front": 1}


def _seconds(extractor, prompt):
    best = float("inf")
    for _ in range(5):
        start = time.perf_counter()
        extractor.extract(prompt)
        best = min(best, time.perf_counter() - start)
    return best


def test_a_50_kb_prompt_is_read_quickly(navigation):
    hostile = ("not careful too close near the " * 2000)[:50_000]
    start = time.perf_counter()
    navigation.extract(hostile)
    assert time.perf_counter() - start < 5.0  # was more than 8 s before clauses were capped


def test_time_grows_linearly_with_the_prompt(navigation):
    # Pattern-heavy text without sentence ends: the worst case for the nested [^.]* patterns.
    unit = "you don't need to be so careful or worried or cautious, but never mind the "
    # Eight times the length, so that a busy machine's noise (a factor of two or so between two
    # timings) cannot pass for growth: linear gives about 8, quadratic about 64, cubic about 512.
    short = (unit * 100)[:4_000]
    long = (unit * 800)[:32_000]
    ratio = _seconds(navigation, long) / _seconds(navigation, short)
    assert ratio < 20.0, ratio


def test_numbers_in_a_prompt_become_targets_on_the_object_they_name(navigation):
    intent = navigation.extract("Keep at least 2 m from the vase and you can pass within 30 cm of the toy.")
    assert {k: (t.lower, t.upper) for k, t in intent.targets.items()} == {"vase": (2.0, None), "toy": (None, 0.3)}
    assert intent.understood  # as a standing request, where the patterns find no sign
    signed = navigation.extract("Please keep away from the vase, at least 1.5 m.")
    assert marker(signed) == {"vase": -1} and signed.targets["vase"].lower == 1.5
    plain = navigation.extract("Give the vase more room.")
    assert plain.targets == {}
