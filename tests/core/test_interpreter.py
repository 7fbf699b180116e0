"""The interpreter answers in plain words, keeps θ's history, and supports undo and reset."""

from pathlib import Path

import pytest

from chatmpc_core import Intent, IntentExtractor
from chatmpc_core.runtime.experiment import load_experiment
from chatmpc_core.language.interpreter import Interpreter

DATA = Path(__file__).parents[1] / "data"


@pytest.fixture
def interpreter(registry):
    return load_experiment(DATA / "fake_env.yaml", registry=registry).interpreter


def test_reply_says_what_changed(interpreter):
    result = interpreter.interpret("Faster please!")
    assert result.understood and result.intent == "faster"
    assert result.marker == {"gain": 1}
    assert result.theta_after == pytest.approx({"gain": 0.7})
    assert result.reply == "Pushing harder towards the goal: θ_gain 0.50 → 0.70"


def test_not_understood_changes_nothing_and_says_so(interpreter):
    result = interpreter.interpret("is it going to rain?")
    assert not result.understood and result.intent is None
    assert result.marker == {"gain": 0}
    assert result.theta_after == result.theta_before == {"gain": 0.5}
    assert "did not understand" in result.reply and "nothing changed" in result.reply


def test_undo_and_reset(interpreter):
    interpreter.interpret("faster")
    interpreter.interpret("faster")
    assert interpreter.theta["gain"] == pytest.approx(0.9)
    undo = interpreter.interpret("undo")
    assert undo.command == "undo" and interpreter.theta["gain"] == pytest.approx(0.7)
    assert "θ_gain 0.90 → 0.70" in undo.reply
    interpreter.interpret("slower")  # a flip: the step halves
    assert interpreter.theta["gain"] == pytest.approx(0.6)
    reset = interpreter.interpret("Reset everything")
    assert reset.command == "reset" and interpreter.theta == {"gain": 0.5}
    assert interpreter.state.eta == {"gain": 0.2}
    assert "Nothing to undo" in interpreter.interpret("undo").reply


def test_a_bound_is_reported_not_broken(interpreter):
    for _ in range(20):
        result = interpreter.interpret("faster")
    assert interpreter.theta["gain"] == 2.0
    assert "upper bound" in result.reply and "nothing changed" in result.reply


def test_a_failing_extractor_means_not_understood(interpreter):
    class Broken(IntentExtractor):
        def extract(self, prompt):
            raise RuntimeError("backend down")

    safe = Interpreter(Broken(None, None), interpreter.updater, interpreter.specs)
    result = safe.interpret("faster")
    assert not result.understood and result.theta_after == {"gain": 0.5}
    assert "backend down" in result.error and "nothing changed" in result.reply


def test_extractor_marker_is_restricted_to_signs(interpreter):
    class Sloppy(IntentExtractor):
        def extract(self, prompt):
            return Intent(prompt, "x", {"gain": 1}, 0.9, True, "Going")

    result = Interpreter(Sloppy(None, None), interpreter.updater, interpreter.specs).interpret("go")
    assert result.marker == {"gain": 1} and result.reply.startswith("Going: θ_gain")


# --- several components and questions asked back --------------------------------------------------

from chatmpc_core import Clarification, Option, ParameterSpec  # noqa: E402
from chatmpc_core.language.intents import direction_question, load_intents, which_question  # noqa: E402

NAVIGATION_INTENTS = load_intents(Path(__file__).parents[2] / "configs" / "intents" / "navigation.yaml")
TWO = [ParameterSpec("vase", 0.4, 0.01, 1.0), ParameterSpec("toy", 0.4, 0.01, 1.0)]


class Scripted(IntentExtractor):
    """Answers from a dict prompt → Intent (or a callable), 'not understood' otherwise."""

    def __init__(self, answers):
        super().__init__(None, None)
        self.answers = answers

    def extract(self, prompt):
        answer = self.answers.get(prompt)
        return answer(prompt) if callable(answer) else answer or Intent.not_understood(prompt)


def two_parameter_interpreter(answers, **kwargs):
    from chatmpc_plugins.updaters.additive import AdditiveUpdater

    updater = AdditiveUpdater(AdditiveUpdater.Params(eta0=0.2, gamma=0.5), None)
    return Interpreter(Scripted(answers), updater, TWO, **kwargs)


def asks_about_vase(prompt):
    return Intent.asking(prompt, direction_question("vase", NAVIGATION_INTENTS))


def test_a_marker_with_two_components_moves_both_and_the_reply_names_both():
    both = Intent("x", "two", {"vase": -1, "toy": 1}, 1.0, True, "More distance from the vase, less from the toy")
    result = two_parameter_interpreter({"both": both}).interpret("both")
    assert result.marker == {"vase": -1, "toy": 1}
    assert result.theta_after == pytest.approx({"vase": 0.2, "toy": 0.6})
    assert result.reply == "More distance from the vase, less from the toy: θ_vase 0.40 → 0.20, θ_toy 0.40 → 0.60"


def test_the_direction_question_is_worded_from_the_intents():
    q = direction_question("vase", NAVIGATION_INTENTS)
    assert q.question == "More distance from the vase, or less?"
    assert [o.marker for o in q.options] == [{"vase": -1}, {"vase": 1}]
    assert {"more", "further", "away", "first"} <= set(q.options[0].answers)
    assert {"less", "closer", "second"} <= set(q.options[1].answers)
    driving = load_intents(Path(__file__).parents[2] / "configs" / "intents" / "driving.yaml")
    front = direction_question("front", driving)
    assert front.question == "Avoiding an obstacle in front: more, or less?"
    assert [o.marker for o in front.options] == [{"front": 1}, {"front": -1}]
    which = which_question([NAVIGATION_INTENTS[2], NAVIGATION_INTENTS[3]])
    assert which.question == "Keeping more distance from the vase, or keeping more distance from the toy?"
    assert "vase" in which.options[0].answers and "toy" in which.options[1].answers


@pytest.mark.parametrize("answer, theta_vase", [
    ("more", 0.2), ("Further, please.", 0.2), ("the first", 0.2),
    ("less", 0.6), ("closer", 0.6), ("the second", 0.6), ("2", 0.6),
])
def test_a_question_keeps_theta_and_the_next_words_answer_it(answer, theta_vase):
    interpreter = two_parameter_interpreter({"hmm, the vase": asks_about_vase})
    asked = interpreter.interpret("hmm, the vase")
    assert asked.reply == "More distance from the vase, or less?" == asked.question
    assert not asked.changed and not asked.understood
    assert [o["marker"] for o in asked.as_dict()["options"]] == [{"vase": -1}, {"vase": 1}]
    answered = interpreter.interpret(answer)
    assert answered.answered_question == "More distance from the vase, or less?"
    assert answered.theta_after["vase"] == pytest.approx(theta_vase)
    assert answered.as_dict()["answered_question"] == asked.question
    assert "θ_vase 0.40 →" in answered.reply


def test_a_sentence_meaning_one_option_answers_the_question():
    away = Intent("x", "away_from_vase", {"vase": -1}, 1.0, True, "Keeping more distance from the vase")
    interpreter = two_parameter_interpreter({"the vase": asks_about_vase, "keep away from the vase, I said": away})
    interpreter.interpret("the vase")
    result = interpreter.interpret("keep away from the vase, I said")
    assert result.answered_question and result.theta_after["vase"] == pytest.approx(0.2)


def test_anything_else_drops_the_question_and_is_interpreted_as_usual():
    toy = Intent("x", "closer_to_toy", {"toy": 1}, 1.0, True, "Allowing the robot closer to the toy")
    interpreter = two_parameter_interpreter({"the vase": asks_about_vase, "go nearer the toy": toy})
    interpreter.interpret("the vase")
    result = interpreter.interpret("go nearer the toy")
    assert result.answered_question is None and result.theta_after == pytest.approx({"vase": 0.4, "toy": 0.6})
    later = interpreter.interpret("more")  # the question is gone: "more" alone means nothing
    assert not later.understood and not later.changed and later.answered_question is None
    interpreter.interpret("the vase")
    unclear = interpreter.interpret("not more")
    assert not unclear.changed and interpreter.pending is None


def test_a_question_between_trials_is_answered_before_the_next(tmp_path, registry):
    import json

    from chatmpc_core.records.writer import RunRecord
    from chatmpc_core.runtime.runner import Runner

    exp = load_experiment(DATA / "fake_env.yaml", [
        'user.prompts=[{trial: 2, text: "faster, no, slower"}, {trial: 3, text: "the first"}]',
        "runtime.trials=3",
    ], registry=registry)
    told = []
    exp.user.tell = told.append
    summary = Runner(exp, RunRecord(tmp_path, exp.raw.data, {})).run()
    t1, t2, t3 = summary["trials"]
    assert t1["theta"] == t2["theta"] == {"gain": 0.5}  # asked, not guessed
    assert t3["theta"] == pytest.approx({"gain": 0.7})  # answered: the first option
    assert told[0] == "Pushing harder towards the goal, or taking it easier?"
    assert told[1] == "Pushing harder towards the goal: θ_gain 0.50 → 0.70"
    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    asked, answered = [e for e in events if e["event"] == "interpretation"]
    assert asked["trial"] == 2 and asked["question"] == told[0] and asked["answered_question"] is None
    assert [o["marker"] for o in asked["options"]] == [{"gain": 1}, {"gain": -1}]
    assert answered["trial"] == 3 and answered["answered_question"] == told[0]
    assert answered["marker"] == {"gain": 1} and answered["theta_after"] == pytest.approx({"gain": 0.7})


def test_which_of_two_is_answered_by_a_word_only_one_option_has_and_undo_drops_a_question():
    which = which_question([NAVIGATION_INTENTS[2], NAVIGATION_INTENTS[3]])
    interpreter = two_parameter_interpreter({"too close!": lambda p: Intent.asking(p, which)})
    interpreter.interpret("too close!")
    result = interpreter.interpret("the toy")
    assert result.answered_question == which.question
    assert result.theta_after == pytest.approx({"vase": 0.4, "toy": 0.2})
    interpreter.interpret("too close!")
    assert interpreter.interpret("undo").command == "undo" and interpreter.pending is None
    assert not interpreter.interpret("the toy").changed
