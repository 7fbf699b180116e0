"""Distances in prompts: units, words for numbers, ranges, relations, and which object they name."""

import pytest

from chatmpc_core import Clarification, Intent, Option, Target
from chatmpc_core.language.quantities import attach_targets, distances, targets

NAMES = ["vase", "toy"]


def limits(text):
    return [(q.lower, q.upper) for q in distances(text)]


@pytest.mark.parametrize("text, metres", [
    ("keep 1.5 m from the vase", 1.5),
    ("keep 1.5m from the vase", 1.5),
    ("keep 1,5 m from the vase", 1.5),
    ("keep 150 cm from the vase", 1.5),
    ("keep 80 centimetres from the vase", 0.8),
    ("keep 250 millimeters from the vase", 0.25),
    ("keep 500 mm from the vase", 0.5),
    ("keep 3 feet from the vase", 0.9144),
    ("keep 1 foot from the vase", 0.3048),
    ("keep 2 ft from the vase", 0.6096),
    ("keep 10 inches from the toy", 0.254),
    ("keep 30 in from the toy", 0.762),
    ("keep 2 metres from the vase", 2.0),
    ("keep 2 meters from the vase", 2.0),
])
def test_units(text, metres):
    (found,) = distances(text)
    assert found.lower == pytest.approx(metres) and found.upper is None


@pytest.mark.parametrize("text, metres", [
    ("keep one metre from the vase", 1.0),
    ("keep at least a metre from the vase", 1.0),
    ("keep one and a half metres from the vase", 1.5),
    ("keep a metre and a half from the vase", 1.5),
    ("keep one metre and a half from the vase", 1.5),
    ("keep half a metre from the vase", 0.5),
    ("keep a quarter of a metre from the toy", 0.25),
    ("keep three quarters of a metre from the toy", 0.75),
    ("keep two and a half metres from the vase", 2.5),
    ("keep twenty-five centimetres from the toy", 0.25),
    ("keep twenty five centimetres from the toy", 0.25),
    ("keep one hundred and fifty millimetres from the toy", 0.15),
    ("keep a couple of metres from the vase", 2.0),
    ("keep 1 ½ m from the vase", 1.5),
    ("keep 1 1/2 m from the vase", 1.5),
])
def test_words_for_numbers(text, metres):
    (found,) = distances(text)
    assert found.lower == pytest.approx(metres)


@pytest.mark.parametrize("text, expected", [
    ("Keep at least 1.5 m between you and the vase.", (1.5, None)),
    ("Stay no closer than 2 m to the vase.", (2.0, None)),
    ("Keep a minimum of 1 m from the vase.", (1.0, None)),
    ("Stay 1.2 m away from the vase.", (1.2, None)),
    ("You can pass within 30 cm of the toy.", (None, 0.3)),
    ("Stay no more than 50 cm from the toy.", (None, 0.5)),
    ("You can come as close as 20 cm to the toy.", (None, 0.2)),
    ("You can pass 30 cm from the toy.", (None, 0.3)),
    ("Keep between 1 and 2 m from the vase.", (1.0, 2.0)),
    ("Stay 1 to 2 metres from the vase.", (1.0, 2.0)),
    ("Stay 1-2 m from the vase.", (1.0, 2.0)),
    ("Keep from 100 to 150 cm from the vase.", (1.0, 1.5)),
    ("Keep about 1 m from the vase.", (0.9, 1.1)),
    ("Keep exactly 1 m from the vase.", (0.95, 1.05)),
])
def test_relations_and_ranges(text, expected):
    (found,) = limits(text)
    assert found == pytest.approx(expected)


@pytest.mark.parametrize("text", [
    "Keep 2 from the vase.",                        # no unit: no distance
    "No need to keep 2 m from the vase.",           # negated
    "Move half a metre further from the vase.",     # a change, not a target
    "Go 30 cm closer to the toy.",
])
def test_not_targets(text):
    assert distances(text) == []


def test_descriptions_and_questions_are_not_requests():
    assert [q.explicit for q in distances("The vase is tall, almost one meter.")] == [False]
    assert [q.explicit for q in distances("Half a foot from the vase? No.")] == [False]
    assert [q.explicit for q in distances("Keep 1 m from the vase.")] == [True]
    assert targets("You left like two meters from the vase, that's too much.", NAMES, explicit=True) == {}


def test_each_number_goes_to_the_object_it_names():
    found = targets("Please keep at least 2 m from the vase and at least 1 m from the toy.", NAMES)
    assert {k: (t.lower, t.upper) for k, t in found.items()} == {"vase": (2.0, None), "toy": (1.0, None)}
    assert found["vase"].object == "vase" and found["vase"].text == "2 m"
    # The object before the number, when none follows it in the sentence.
    assert targets("The toy: stay 40 cm away.", NAMES)["toy"].lower == pytest.approx(0.4)
    # Two limits about one object make a range.
    both = targets("Keep at least 1 m and at most 2 m from the vase.", NAMES)["vase"]
    assert (both.lower, both.upper) == (1.0, 2.0)
    assert targets("Keep 1 m from the sofa.", NAMES) == {}


def test_attach_adds_targets_to_an_understood_intent():
    intent = Intent("Keep at least 1.5 m from the vase.", "away_from_vase", {"vase": -1}, 0.9, True)
    out = attach_targets(intent, NAMES)
    assert out.marker == {"vase": -1} and out.name == "away_from_vase"
    assert out.targets == {"vase": Target(lower=1.5, object="vase", text="1.5 m")}
    # What the extractor gave itself stays.
    own = Intent("Keep at least 1.5 m from the vase.", "x", {"vase": -1}, 0.9, True, targets={"vase": Target(upper=9.0)})
    assert attach_targets(own, NAMES).targets == {"vase": Target(upper=9.0)}


def test_attach_makes_a_standing_request_of_what_the_extractor_missed():
    out = attach_targets(Intent.not_understood("Keep at least 1.5 m between you and the vase."), NAMES)
    assert out.understood and out.marker == {} and out.name == "standing_request"
    assert out.targets["vase"].lower == 1.5
    # Nothing numeric: the extractor's answer as it was.
    missed = Intent.not_understood("is it going to rain?")
    assert attach_targets(missed, NAMES) is missed


def test_a_direction_question_is_answered_by_the_limit_other_questions_stay():
    which_way = Clarification("More distance from the vase, or less?",
                              (Option("more", {"vase": -1}), Option("less", {"vase": 1})))
    asked = Intent.asking("Keep at least 1.5 m between you and the vase.", which_way)
    assert attach_targets(asked, NAMES).targets["vase"].lower == 1.5
    which_object = Clarification("The vase or the toy?", (Option("vase", {"vase": -1}), Option("toy", {"toy": -1})))
    other = Intent.asking("Keep 1 m from the vase.", which_object)
    assert attach_targets(other, NAMES) is other


def test_a_target_refuses_nonsense():
    with pytest.raises(ValueError, match="lower limit 2.0 is above"):
        Target(lower=2.0, upper=1.0)
    with pytest.raises(ValueError, match="needs a lower limit"):
        Target()
    with pytest.raises(ValueError, match="finite"):
        Target(lower=float("nan"))
    assert Target(lower=1.5).holds(1.5) and not Target(lower=1.5).holds(1.49)
    assert Target(lower=1.0, upper=2.0).describe() == "1.00–2.00 m"
