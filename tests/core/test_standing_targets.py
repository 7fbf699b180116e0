"""Standing requests: numbers kept across trials, replaced, undone, reset, and out of reach."""

import math

import pytest

from chatmpc_core import Context, Intent, IntentExtractor, ParameterSpec, ParameterUpdater, Target, UpdaterState
from chatmpc_core.language.interpreter import Interpreter
from chatmpc_core.language.quantities import attach_targets
from chatmpc_core.serve.hub import Hub
from chatmpc_plugins.updaters.multiplicative import MultiplicativeUpdater

SPECS = (ParameterSpec("vase", 0.4, 0.01, 1.0), ParameterSpec("toy", 0.4, 0.01, 1.0))


def clearance(theta):
    """A plant whose clearance to each object falls as log θ grows (and the other θ matters not)."""
    return {name: 0.5 + 0.3 * math.log(1.0 / theta[name]) for name in ("vase", "toy")}


class Words(IntentExtractor):
    """Signs from a few words, numbers through the shared parser (as the bundled extractors)."""

    def __init__(self):
        super().__init__(None, Context(parameters=SPECS))

    def extract(self, prompt):
        p = prompt.lower()
        marker = {}
        for name in ("vase", "toy"):
            if name in p:
                marker[name] = -1 if ("away" in p or "least" in p or "keep" in p) else 1
        if "closer" in p or "within" in p:
            marker = {k: 1 for k in marker}
        intent = Intent(prompt, "words", marker, 1.0, True) if marker else Intent.not_understood(prompt)
        return attach_targets(intent, ["vase", "toy"])


def interpreter(**options):
    params = dict(eta0=2.0, gamma=0.5, law="robust", standing_targets=True, away=-1) | options
    updater = MultiplicativeUpdater(MultiplicativeUpdater.Params(**params), Context())
    return Interpreter(Words(), updater, SPECS)


def trial(interp, index, clear=clearance, **extra):
    """One trial at the interpreter's θ: its outcome goes to the updater; the report comes back."""
    theta = interp.theta
    return interp.after_trial({"index": index, "theta": theta, "min_clearance": clear(theta), **extra}), theta


def test_a_number_becomes_a_standing_request_met_without_repeating_it():
    interp = interpreter()
    assert trial(interp, 1)[0] is None  # no target yet: nothing to say (θ's outcome is kept)
    said = interp.interpret("Keep at least 1.5 m from the vase.")
    assert said.theta_after["vase"] == pytest.approx(0.2)  # one step of the law towards it
    assert "clearance to the vase ≥ 1.50 m as a standing request (0.77 m in the last trial, not met)" in said.reply
    assert said.targets["vase"]["lower"] == 1.5 and said.targets["vase"]["status"] == "moving"
    report, _ = trial(interp, 2)
    assert "After trial 2: clearance to the vase 0.98 m: ≥ 1.50 m not met yet" in report.reply
    assert report.command == "after_trial" and report.theta_after["vase"] < 0.2
    # The secant through (0.4, 0.77) and (0.2, 0.98) aims at 1.575 m: it meets it next trial.
    report, theta = trial(interp, 3)
    assert clearance(theta)["vase"] >= 1.5
    assert "meets ≥ 1.50 m" in report.reply and report.theta_after == report.theta_before
    for k in (4, 5):  # it keeps holding, θ stays
        report, again = trial(interp, k)
        assert again == theta and "meets" in report.reply


def test_a_target_already_met_moves_nothing_and_saying_it_again_adds_no_step():
    interp = interpreter()
    interp.interpret("Keep at least 1.5 m from the vase.")
    trial(interp, 1)
    before = interp.theta
    again = interp.interpret("Keep at least 1.5 m from the vase.")
    assert again.theta_after == before and "still keeping clearance to the vase ≥ 1.50 m" in again.reply
    met = interpreter()
    trial(met, 1)
    said = met.interpret("Keep at least 0.5 m from the vase.")
    assert said.theta_after == said.theta_before and "met" in said.reply


def test_a_later_prompt_about_the_parameter_replaces_its_target():
    interp = interpreter()
    trial(interp, 1)
    interp.interpret("Keep at least 1.5 m from the vase.")
    other = interp.interpret("You can come closer to the toy.")  # about the toy: the vase's stays
    assert "vase" in interp.state.targets and other.targets["vase"]["lower"] == 1.5
    replaced = interp.interpret("Keep at least 1.2 m from the vase.")
    assert interp.state.targets["vase"].lower == 1.2 and "≥ 1.20 m" in replaced.reply
    dropped = interp.interpret("You can come closer to the vase.")  # signs only: the number goes
    assert "vase" not in interp.state.targets and "is dropped" in dropped.reply
    assert trial(interp, 2)[0] is None


def test_undo_restores_and_reset_clears_targets():
    interp = interpreter()
    trial(interp, 1)
    interp.interpret("Keep at least 1.2 m from the vase.")
    interp.interpret("Keep at least 1.8 m from the vase.")
    undo = interp.interpret("undo")
    assert interp.state.targets["vase"].lower == 1.2
    assert "≥ 1.20 m" in undo.reply and undo.targets["vase"]["lower"] == 1.2
    undo = interp.interpret("undo")
    assert not interp.state.targets and "is dropped" in undo.reply
    interp.interpret("Keep at least 1.5 m from the vase.")
    trial(interp, 2)
    reset = interp.interpret("reset")
    assert not interp.state.targets and interp.theta == {"vase": 0.4, "toy": 0.4}
    assert "is dropped" in reset.reply and reset.targets == {}


def test_a_target_the_bounds_cannot_reach_is_said_so():
    interp = interpreter()
    trial(interp, 1)
    interp.interpret("Keep at least 5 m from the vase.")  # at θ = 0.01 the clearance is 1.88 m
    for k in range(2, 12):
        report, theta = trial(interp, k)
        if "cannot be met" in report.reply:
            break
    assert theta["vase"] == 0.01
    assert "≥ 5.00 m cannot be met within θ_vase's bounds (θ_vase at its lower bound 0.01)" in report.reply
    assert report.targets["vase"]["status"] == "unreachable"


def test_an_upper_limit_moves_the_other_way():
    interp = interpreter()
    interp.history = [UpdaterState({"vase": 0.05, "toy": 0.4}, {"vase": 2.0, "toy": 2.0}, {"vase": 0, "toy": 0})]
    trial(interp, 1)  # 1.40 m from the vase
    said = interp.interpret("You can pass within 1 m of the vase.")
    assert said.theta_after["vase"] == pytest.approx(0.1)
    for k in range(2, 6):
        report, theta = trial(interp, k)
    assert clearance(theta)["vase"] <= 1.0 and "meets ≤ 1.00 m" in report.reply


def test_coupled_targets_step_harder_when_undone_again():
    # The vase's clearance here falls when θ_toy falls: meeting one undoes the other.
    def coupled(theta):
        return {"vase": 0.3 * math.log(theta["toy"] / theta["vase"]) + 0.9,
                "toy": 0.3 * math.log(theta["vase"] / theta["toy"]) + 0.9}

    interp = interpreter()
    trial(interp, 1, coupled)
    interp.interpret("Keep at least 1 m from the vase and at least 1 m from the toy.")
    steps = []
    for k in range(2, 8):
        before = interp.theta
        trial(interp, k, coupled)
        steps.append({n: round(math.log(before[n] / interp.theta[n]) / math.log(2), 3) for n in before})
    # Trials about one θ never move the other: its observations no longer count, and each law
    # step the same way doubles (1, 2, 4 halvings) until the bounds meet both.
    assert any(s["vase"] >= 2 for s in steps) and any(s["toy"] >= 2 for s in steps)
    assert min(interp.theta.values()) == 0.01


def test_numbers_reach_only_updaters_that_keep_them():
    class Old(ParameterUpdater):  # written for plugin API 1.1: knows nothing of targets
        def initial(self, specs):
            return UpdaterState({s.name: s.initial for s in specs}, {s.name: 1.0 for s in specs},
                                {s.name: 0 for s in specs})

        def update(self, state, marker):
            theta = {k: min(1.0, max(0.01, v * 2.0 ** marker.get(k, 0))) for k, v in state.theta.items()}
            return UpdaterState(theta, state.eta, state.last_sign)

    interp = Interpreter(Words(), Old(None, Context()), SPECS)
    said = interp.interpret("Keep at least 1.5 m from the vase.")
    assert said.theta_after["vase"] == pytest.approx(0.2) and said.targets == {}
    assert "standing" not in said.reply
    assert interp.after_trial({"index": 1, "theta": interp.theta, "min_clearance": clearance(interp.theta)}) is None
    off = interpreter(standing_targets=False)  # the bundled updaters, standing targets off
    assert off.interpret("Keep at least 1.5 m from the vase.").targets == {}

    class Deaf(IntentExtractor):  # understands nothing but the number
        def extract(self, prompt):
            return attach_targets(Intent.not_understood(prompt), ["vase", "toy"])

    missed = Interpreter(Deaf(None, Context()), off.updater, SPECS).interpret(
        "Keep at least 1.5 m between you and the vase.")
    assert missed.understood and missed.theta_after == missed.theta_before
    assert "this updater keeps no standing requests; nothing changed" in missed.reply


def test_targets_from_an_extractor_are_checked():
    class Bad(IntentExtractor):
        def extract(self, prompt):
            return Intent(prompt, "x", {"vase": -1}, 1.0, True, targets={"sofa": Target(lower=1.0)})

    updater = MultiplicativeUpdater(MultiplicativeUpdater.Params(standing_targets=True), Context())
    result = Interpreter(Bad(None, Context()), updater, SPECS).interpret("keep away from the sofa")
    assert not result.understood and "unknown parameter(s) sofa" in result.error


def test_a_failing_updater_after_a_trial_changes_nothing():
    interp = interpreter()
    trial(interp, 1)
    interp.interpret("Keep at least 1.5 m from the vase.")
    before = interp.theta

    def broken(state, outcome):
        raise RuntimeError("boom")

    interp.updater.after_trial = broken
    report, _ = trial(interp, 2)
    assert interp.theta == before and "the updater failed: RuntimeError: boom" in report.reply


def test_the_console_shows_standing_requests_beside_theta():
    interp, hub = interpreter(), Hub()
    hub.reset({"parameters": []}, "rec", interp.theta, [])
    trial(interp, 1)
    hub.on_interpretation(1, None, interp.interpret("Keep at least 1.5 m from the vase."))
    messages = [m for m in hub.outbox if m["type"] == "targets"]
    assert messages[-1]["targets"]["vase"]["describe"] == "≥ 1.50 m"
    assert hub.hello({}, [], "")["targets"]["vase"]["status"] == "moving"
