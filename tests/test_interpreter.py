"""The interpreter answers in plain words, keeps θ's history, and supports undo and reset."""

from pathlib import Path

import pytest

from chatmpc_core import Intent, IntentExtractor
from chatmpc_core.experiment import load_experiment
from chatmpc_core.interpreter import Interpreter

DATA = Path(__file__).parent / "data"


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
