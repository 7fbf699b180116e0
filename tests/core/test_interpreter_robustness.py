"""The interpreter trusts no component: bad markers, stuck extractors, long prompts and updaters
that leave θ's bounds are answered 'not understood' with the reason, and θ never changes."""

import json
import math
import threading
import time

import pytest

from conftest import CONFIGS
from chatmpc_core import Clarification, Intent, IntentExtractor, Option, ParameterSpec
from chatmpc_core.api.interfaces import UpdaterState
from chatmpc_core.language.interpreter import Interpreter
from chatmpc_plugins.updaters.additive import AdditiveUpdater

SPECS = [ParameterSpec("vase", 0.4, 0.01, 1.0), ParameterSpec("toy", 0.4, 0.01, 1.0)]


def updater(eta0=0.2):
    return AdditiveUpdater(AdditiveUpdater.Params.model_construct(eta0=eta0, gamma=0.5), None)


class Returns(IntentExtractor):
    def __init__(self, answer, delay=0.0):
        super().__init__(None, None)
        self.answer, self.delay, self.finished = answer, delay, threading.Event()

    def extract(self, prompt):
        time.sleep(self.delay)
        self.finished.set()
        return self.answer(prompt) if callable(self.answer) else self.answer


def interpreter(answer, **kwargs):
    return Interpreter(Returns(answer), updater(), SPECS, **kwargs)


@pytest.mark.parametrize("answer, reason", [
    (Intent("p", "x", {"lamp": 1}, 1.0, True), "unknown parameter(s) lamp (known: vase, toy)"),
    (Intent("p", "x", {"vase": 2}, 1.0, True), "values other than -1, 0, +1: {'vase': 2}"),
    (Intent("p", "x", {"vase": 0.5}, 1.0, True), "values other than -1, 0, +1"),
    (Intent("p", "x", {"vase": True}, 1.0, True), "values other than -1, 0, +1"),
    (Intent("p", "x", ["vase"], 1.0, True), "not a mapping"),
    ({"vase": 1}, "returned dict, not an Intent"),
    (None, "returned NoneType, not an Intent"),
    (Intent.asking("p", Clarification("Which?", (Option("a", {"lamp": 1}), Option("b", {"vase": 1})))),
     "option 'a' names unknown parameter(s) lamp"),
    (Intent.asking("p", Clarification("Which?", (Option("a", {"vase": 1}),))), "without two options"),
])
def test_a_bad_answer_from_the_extractor_is_refused_with_the_reason(answer, reason):
    result = interpreter(answer).interpret("go")
    assert not result.understood and not result.changed and result.question is None
    assert reason in result.error and reason in result.reply and "nothing changed" in result.reply
    json.dumps(result.as_dict(), allow_nan=False)


def test_a_stuck_extractor_is_abandoned_and_its_late_answer_never_changes_theta():
    slow = Returns(Intent("p", "x", {"vase": 1}, 1.0, True, "Closer"), delay=0.6)
    interp = Interpreter(slow, updater(), SPECS, time_budget_s=0.1)
    start = time.perf_counter()
    result = interp.interpret("go")
    assert time.perf_counter() - start < 0.5
    assert "took too long (more than 0.1 s)" in result.error and not result.changed
    assert slow.finished.wait(2.0)  # the abandoned call does end, later ...
    time.sleep(0.05)
    assert interp.theta == {"vase": 0.4, "toy": 0.4}  # ... and its answer changed nothing
    slow.delay = 0.0
    assert interp.interpret("go again").theta_after["vase"] == pytest.approx(0.6)  # the next prompt is served


def test_the_time_budget_defaults_to_5_s_or_the_extractors_own():
    assert interpreter(None).time_budget_s == 5.0
    own = Returns(None)
    own.time_budget_s = 12.0
    assert Interpreter(own, updater(), SPECS).time_budget_s == 12.0


def test_a_long_prompt_gets_a_clear_reply_and_changes_nothing():
    calls = []
    interp = interpreter(lambda p: calls.append(p) or Intent(p, "x", {"vase": 1}, 1.0, True))
    result = interp.interpret("closer " * 100)
    assert "too long (700 characters; please keep it under 500)" in result.reply
    assert "prompt too long" in result.error and not result.changed and calls == []
    assert interpreter(None, max_prompt_chars=10).interpret("x" * 11).error.startswith("prompt too long")


class Wild(AdditiveUpdater):
    """An updater that returns whatever it is told to."""

    def __init__(self, theta):
        super().__init__(AdditiveUpdater.Params(eta0=0.2, gamma=0.5), None)
        self.theta = theta

    def update(self, state, marker):
        if isinstance(self.theta, Exception):
            raise self.theta
        return UpdaterState(dict(self.theta), dict(state.eta), dict(state.last_sign))


@pytest.mark.parametrize("theta, reason", [
    ({"vase": math.nan, "toy": 0.4}, "θ_vase = nan, not a finite number within [0.01, 1]"),
    ({"vase": math.inf, "toy": 0.4}, "θ_vase = inf"),
    ({"vase": 1.5, "toy": 0.4}, "θ_vase = 1.5"),
    ({"vase": 0.5}, "without the controller's parameters"),
    ({"vase": "0.5", "toy": 0.4}, "θ_vase = 0.5, not a finite number"),
    (ZeroDivisionError("boom"), "the updater failed: ZeroDivisionError: boom"),
])
def test_theta_stays_finite_and_within_bounds_whatever_the_updater_returns(theta, reason):
    interp = Interpreter(Returns(Intent("p", "x", {"vase": 1}, 1.0, True)), Wild(theta), SPECS)
    result = interp.interpret("go")
    assert reason in result.error and "nothing changed" in result.reply
    assert interp.theta == {"vase": 0.4, "toy": 0.4} and len(interp.history) == 1
    json.dumps(result.as_dict(), allow_nan=False)


def test_a_nan_confidence_is_not_passed_on():
    result = interpreter(Intent("p", "x", {"vase": 1}, math.nan, True)).interpret("go")
    assert result.confidence == 0.0 and result.changed


def test_nan_eta0_never_reaches_theta(chatmpc):
    # The config refuses it (numbers are finite unless a field says otherwise), naming the field;
    # an updater that produced a non-finite θ anyway is refused by the interpreter (see the
    # test of updaters returning NaN or out-of-bounds θ above).
    done = chatmpc("interpret", CONFIGS / "navigation_env_a_regex.yaml", "--set", "updater.eta0=.nan",
                   "Separate from the vase.", "--json")
    assert done.returncode == 2, done.stderr
    assert "updater.eta0" in done.stderr and "finite" in done.stderr
    assert "NaN" not in done.stdout and "Traceback" not in done.stderr


def test_a_marker_naming_an_unknown_parameter_ends_the_run_normally(chatmpc, tmp_path):
    done = chatmpc("run", CONFIGS / "navigation_env_a_regex.yaml", "--set", "environment.obstacles=[]",
                   "--set", "output.figures=false", "--set", "runtime.max_steps=30", "--out", tmp_path / "r")
    assert done.returncode == 0, done.stderr
    events = [json.loads(line) for line in (tmp_path / "r" / "events.jsonl").read_text().splitlines()]
    answered = [e for e in events if e["event"] == "interpretation"]
    assert answered and all("unknown parameter(s)" in e["error"] for e in answered)


def test_interpret_file_reads_exactly_one_prompt_per_newline_and_answers_every_line(chatmpc, tmp_path):
    prompts = tmp_path / "p.txt"
    prompts.write_bytes("Separate from the vase.\x0bgo closer to the vase\r\n\nhello\u2028there\x0cyou\n".encode())
    done = chatmpc("interpret", CONFIGS / "navigation_env_a_regex.yaml", "--file", prompts, "--json")
    assert done.returncode == 0, done.stderr
    rows = [json.loads(line) for line in done.stdout.split("\n") if line]
    assert [r["prompt"] for r in rows] == [
        "Separate from the vase.\x0bgo closer to the vase", "", "hello\u2028there\x0cyou"]
    assert all(r["reply"] for r in rows)
    bad = tmp_path / "bad.txt"
    bad.write_bytes(b"caf\xe9\n")
    done = chatmpc("interpret", CONFIGS / "navigation_env_a_regex.yaml", "--file", bad)
    assert done.returncode == 2 and "not UTF-8" in done.stderr and "Traceback" not in done.stderr
