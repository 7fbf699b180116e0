"""Simulated users speak: what they mean, what they say, and that the extractors understand it."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import CONFIGS, write
from chatmpc_core import Context, Environment, Obstacle, Observation, ParameterSpec
from chatmpc_core.api.errors import ComponentError, ConfigError
from chatmpc_core.language.interpreter import Interpreter
from chatmpc_core.config.registry import load_registry
from chatmpc_core.language.simulated import Speaker, SpeakerParams, batch_marker, load_templates
from chatmpc_plugins.extractors.regex import RegexExtractor
from chatmpc_plugins.updaters.multiplicative import MultiplicativeUpdater
from chatmpc_plugins.users.simulated import DistancePreferenceUser, GradientOracleUser, ToleranceUser

TEMPLATES = CONFIGS / "users" / "navigation_templates.yaml"
SPECS = (ParameterSpec("vase", 0.4, 0.01, 1.0), ParameterSpec("toy", 0.4, 0.01, 1.0))
ENV = Environment(obstacles=(Obstacle("vase", (-1.0, -3.0), 0.5), Obstacle("toy", (-3.0, -1.0), 0.5)))


def context(seed=0):
    return Context(environment=ENV, seed=seed, base_dirs=(CONFIGS,), parameters=SPECS)


@pytest.fixture(scope="module")
def regex():
    return RegexExtractor(RegexExtractor.Params(intents="intents/navigation.yaml"), context())


def tolerance(seed=0, **kw):
    params = {"theta_star": {"vase": 0.1, "toy": 0.9}, "epsilon": 0.02, "templates": str(TEMPLATES), **kw}
    return ToleranceUser(ToleranceUser.Params(**params), context(seed))


def test_every_template_sentence_means_its_marker_to_the_regex_extractor(regex):
    table = load_templates(TEMPLATES)
    assert set(table) == {"vase", "toy"}
    for name, by_sign in table.items():
        assert set(by_sign) == {-1, 1} and all(len(p) >= 5 for p in by_sign.values())
        for sign, phrasings in by_sign.items():
            for sentence in phrasings:
                intent = regex.extract(sentence)
                assert intent.understood and intent.marker == {name: sign}, sentence


def test_the_users_are_registered_through_the_entry_point():
    registry = load_registry()
    for name in ("gradient_oracle", "tolerance", "distance_preference"):
        assert registry.get("user", name).distribution == "chatmpc"


def test_a_tolerance_user_talks_the_interpreter_into_its_acceptance_region(regex):
    user = tolerance(choose="random")
    updater = MultiplicativeUpdater(MultiplicativeUpdater.Params(eta0=2.0, gamma=0.5), context())
    interpreter = Interpreter(regex, updater, SPECS)
    for trial in range(1, 60):
        user.set_theta(interpreter.theta)
        if user.satisfied():
            break
        [sentence] = user.before_trial(trial)
        result = interpreter.interpret(sentence)
        assert result.marker == {"vase": 0, "toy": 0, **user.meant}
    assert user.satisfied() and user.before_trial(trial) == []
    assert abs(interpreter.theta["vase"] - 0.1) <= 0.02 and abs(interpreter.theta["toy"] - 0.9) <= 0.02
    assert len({text for text, _ in user.log}) > 3  # varied wording


def test_choose_first_random_and_cycle():
    first = tolerance(choose="first")
    assert first.before_trial(1) and first.meant == {"vase": -1}
    cycle = tolerance(choose="cycle")
    said = []
    for trial in (1, 2, 3):
        cycle.before_trial(trial)
        cycle.set_theta({"vase": 0.4, "toy": 0.4})
        said.append(cycle.meant)
    assert said == [{"vase": -1}, {"toy": 1}, {"vase": -1}]
    picks = set()
    for seed in range(20):
        user = tolerance(seed, choose="random")
        user.before_trial(1)
        picks.add(tuple(user.meant))
    assert picks == {("vase",), ("toy",)}


def test_a_user_inside_the_tolerance_of_one_parameter_speaks_only_about_the_other():
    user = tolerance(choose="all")
    user.set_theta({"vase": 0.11, "toy": 0.4})
    assert len(user.before_trial(1)) == 1 and user.meant == {"toy": 1}


def test_the_gradient_oracle_means_the_whole_marker_and_says_one_sentence_per_parameter():
    oracle = GradientOracleUser(
        GradientOracleUser.Params(theta_star={"vase": 0.1, "toy": 0.9}, templates=str(TEMPLATES)), context()
    )
    sentences = oracle.before_trial(1)
    assert oracle.meant == {"vase": -1, "toy": 1} and len(sentences) == 2
    assert [m for _, m in oracle.utterances] == [{"vase": -1}, {"toy": 1}]
    oracle.set_theta({"vase": 0.1, "toy": 0.9})
    assert oracle.satisfied() and oracle.before_trial(2) == []


def test_noisy_users_miss_or_invert_prompts():
    silent = tolerance(p_missing=1.0)
    assert silent.before_trial(1) == [] and silent.meant is None and not silent.satisfied()
    contrary = tolerance(p_wrong=1.0)
    contrary.before_trial(1)
    assert contrary.meant == {"vase": 1}  # wants it lower, says "you can come closer"


def test_the_same_seed_says_the_same_and_another_seed_words_it_differently():
    def sentences(seed):
        user = tolerance(seed, choose="random")
        out = []
        for trial in range(1, 8):
            out += user.before_trial(trial)
            user.set_theta({"vase": 0.4, "toy": 0.4})
        return out

    assert sentences(3) == sentences(3)
    assert sentences(3) != sentences(4)


def test_a_user_not_told_theta_after_speaking_refuses_to_go_on():
    user = tolerance()
    user.before_trial(1)
    with pytest.raises(RuntimeError, match="set_theta"):
        user.before_trial(2)


def test_templates_are_checked_with_locations(tmp_path):
    bad = write(tmp_path / "t.yaml", "templates:\n  vase:\n    -1: [Keep away.]\n    2: [Closer.]\n")
    with pytest.raises(ConfigError) as err:
        tolerance(templates=str(bad))
    assert "t.yaml:4" in str(err.value) and "-1 or 1" in str(err.value)
    partial = write(tmp_path / "p.yaml", "templates:\n  vase:\n    -1: [Keep away.]\n    1: [Closer.]\n")
    with pytest.raises(ComponentError, match=r"θ_toy -1, θ_toy \+1"):
        tolerance(templates=str(partial))


def test_without_templates_a_user_speaks_generic_sentences():
    user = ToleranceUser(ToleranceUser.Params(theta_star=0.1, epsilon=0.01), context())
    assert user.before_trial(1) == ["Please lower θ_vase."]


# --- the user who watches the robot ----------------------------------------------------------------


def watch(user, trial, vase, toy, steps=3):
    for k in range(steps):
        user.observe(Observation(trial, k, 0.2 * k, np.zeros(4), np.zeros(2), {"vase": vase + k, "toy": toy + k}))


def preference(**kw):
    params = {"preferences": {"vase": {"at_least": 1.5}, "toy": {"at_most": 1.2}}, "templates": str(TEMPLATES), **kw}
    return DistancePreferenceUser(DistancePreferenceUser.Params(**params), context())


def test_the_preference_user_judges_each_trial_by_its_closest_approach(regex):
    user = preference(choose="all")
    assert user.before_trial(1) == [] and user.wants_more(1)  # it has seen nothing yet
    watch(user, 1, vase=1.2, toy=2.0)
    sentences = user.before_trial(2)
    assert [regex.extract(s).marker for s in sentences] == [{"vase": -1}, {"toy": 1}]
    assert user.wants_more(2)
    watch(user, 2, vase=1.6, toy=1.0)
    assert user.before_trial(3) == [] and user.satisfied() and not user.wants_more(3)
    assert user.prompts == 1 and user.verdicts == {1: False, 2: True}


def test_the_numeric_preference_user_says_its_numbers_once_as_clearances(regex):
    user = preference(numeric=True, preferences={"vase": {"at_least": 2.0}, "toy": {"at_most": 1.2}})
    watch(user, 1, vase=1.2, toy=2.0)
    (sentence,) = user.before_trial(2)
    assert sentence == "Keep at least 1.50 m from the vase and within 0.70 m of the toy."
    targets = regex.extract(sentence).targets  # to the edges: the preference less the radius
    assert {k: (t.lower, t.upper) for k, t in targets.items()} == {"vase": (1.5, None), "toy": (None, 0.7)}
    assert user.meant == {} and user.prompts == 1
    watch(user, 2, vase=1.3, toy=2.0)  # still not met: the standing requests work, it waits
    assert user.before_trial(3) == [] and user.wants_more(3) and user.prompts == 1


def test_the_preference_user_needs_known_obstacles():
    with pytest.raises(ComponentError, match="sofa"):
        DistancePreferenceUser(
            DistancePreferenceUser.Params(preferences={"sofa": {"at_least": 1.0}}), context()
        )
    with pytest.raises(ValueError, match="at_least"):
        DistancePreferenceUser.Params(preferences={"vase": {"at_least": 2.0, "at_most": 1.0}})


# --- the vectorised twin of Speaker.marker -------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(
    rounds=st.lists(st.lists(st.sampled_from([-1, 0, 1]), min_size=3, max_size=3), min_size=1, max_size=25),
    choose=st.sampled_from(["all", "first", "random", "cycle"]),
    p_missing=st.sampled_from([0.0, 0.3]), p_wrong=st.sampled_from([0.0, 0.3]), seed=st.integers(0, 2**31),
)
def test_batch_marker_is_speaker_marker_for_many_users(rounds, choose, p_missing, p_wrong, seed):
    names = ["a", "b", "c"]
    params = SpeakerParams(choose=choose, p_missing=p_missing, p_wrong=p_wrong)
    speaker = Speaker(names, params, Context(seed=seed))
    twin = Context(seed=seed).rng("simulated_user.behaviour")
    last = np.array([-1])
    for wants in rounds:
        expected = speaker.marker(wants)
        u = twin.random(3)[None] if speaker.noisy else np.array([[1.0, 1.0, 0.0]])
        got, last = batch_marker(np.array([wants]), choose, u, np.array([p_missing]), np.array([p_wrong]), last)
        assert {n: int(s) for n, s in zip(names, got[0]) if s} == (expected or {})
