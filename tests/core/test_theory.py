"""The paper's §III bounds, its errata, and what holds for the bundled users and updaters."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from chatmpc_core import Context, ParameterSpec
from chatmpc_core.language import theory
from chatmpc_plugins.updaters.additive import AdditiveUpdater
from chatmpc_plugins.updaters.multiplicative import MultiplicativeUpdater
from chatmpc_plugins.users.simulated import GradientOracleUser, ToleranceUser

NAMES = ["a", "b", "c"]


def simulate(user_cls, specs, updater, rounds, seed=0, **user):
    """Drive a simulated user and an updater without a plant: (prompts, converged, θ per prompt)."""
    context = Context(seed=seed, parameters=tuple(specs))
    u = user_cls(user_cls.Params(**user), context)
    state = updater.initial(specs)
    path = [dict(state.theta)]
    prompts = 0
    for r in range(rounds):
        u.set_theta(state.theta)
        if u.satisfied():
            return prompts, True, path
        u.before_trial(r + 1)
        if u.meant is not None:
            state = updater.update(state, u.meant)
            prompts += 1
            path.append(dict(state.theta))
    u.set_theta(state.theta)
    return prompts, u.satisfied(), path


def additive(eta0, gamma, flip_rule="last_nonzero"):
    return AdditiveUpdater(AdditiveUpdater.Params(eta0=eta0, gamma=gamma, flip_rule=flip_rule), Context())


# --- the formulas ---------------------------------------------------------------------------------


def test_the_pieces_of_the_bounds():
    assert theory.flip_interval([0.5, 0.3, 0.9]).tolist() == [2, 4, 2]
    assert theory.approach_steps([10.0, -2.5, 0.0], 1.0).tolist() == [10, 3, 0]
    assert theory.flips_to_fit(1.0, 2.0, 0.5) == 0  # η0 ≤ 2ε: the first step already fits
    assert theory.flips_to_fit(4.0, 2.5, 0.5) == 1
    # A step exactly as wide as the interval may land a rounding error outside: one more flip.
    assert theory.flips_to_fit(4.0, 2.0, 0.5) == 2


def test_erratum_1_the_printed_base_gamma_bound_is_negative():
    eta0, eps, gamma = np.array([[1.0, 4.0]]), np.array([[0.01, 0.1]]), np.array([[0.5, 0.5]])
    assert theory.paper_bound_base_gamma(eta0, 2 * eps, gamma)[0] < 0
    # in base 1/γ: ⌈log2(1/0.02)⌉·2 = 12 and ⌈log2(4/0.2)⌉·2 = 10, the max is 12
    assert theory.paper_bound(eta0, 2 * eps, gamma)[0] == 12


def test_erratum_2_the_approach_before_the_first_flip_is_not_counted():
    specs = [ParameterSpec("a", 0.0)]
    prompts, converged, _ = simulate(ToleranceUser, specs, additive(1.0, 0.5), 200, theta_star=10.0, epsilon=0.1)
    args = dict(eta0=np.array([[1.0]]), width=np.array([[0.2]]), gamma=np.array([[0.5]]))
    assert converged and prompts > theory.paper_bound(**args)[0] == 6
    assert prompts <= theory.corrected_bound(np.array([[-10.0]]), one_hot=False, **args)[0] == 10 + 3 * 2


def test_erratum_3_one_hot_prompts_add_up_over_components():
    specs = [ParameterSpec("a", 0.0), ParameterSpec("b", 0.0)]
    prompts, converged, _ = simulate(
        ToleranceUser, specs, additive(1.0, 0.5), 200, theta_star=5.3, epsilon=0.1, choose="first"
    )
    args = dict(error0=np.array([[-5.3, -5.3]]), eta0=np.ones((1, 2)), width=np.full((1, 2), 0.2),
                gamma=np.full((1, 2), 0.5))
    assert converged
    assert prompts > theory.corrected_bound(one_hot=False, **args)[0]
    assert prompts <= theory.corrected_bound(one_hot=True, **args)[0]


def test_erratum_6_interleaved_one_hot_prompts_never_converge_with_the_literal_flip_test():
    specs = [ParameterSpec("a", 0.0), ParameterSpec("b", 0.0)]
    user = dict(theta_star=0.5, epsilon=0.1, choose="cycle")
    _, literal, path = simulate(ToleranceUser, specs, additive(1.0, 0.5, "previous"), 500, **user)
    _, last_nonzero, _ = simulate(ToleranceUser, specs, additive(1.0, 0.5), 500, **user)
    assert not literal and last_nonzero
    assert {p["a"] for p in path} == {0.0, 1.0}  # a step of 1 forever: no flip was ever seen


def test_the_proofs_alpha_is_exceeded_and_the_corrected_one_holds():
    specs = [ParameterSpec("a", 0.0)]
    _, _, path = simulate(GradientOracleUser, specs, additive(1.0, 0.5), 80, theta_star=10.0)
    errors = np.array([[[p["a"] - 10.0] for p in path]])
    check = theory.check_envelope(errors, np.array([[-10.0]]), np.array([[1.0]]), np.array([[0.5]]), np.array([1e-11]))
    assert check["alpha_paper"][0] == pytest.approx(0.5 ** (10 - 5 - 2))
    assert check["exceeded_paper"][0] and not check["exceeded_corrected"][0]
    assert 0 < check["alpha_fit"][0] <= check["alpha_corrected"][0]


# --- what holds, for any user and updater settings -------------------------------------------------

components = st.integers(1, 3)
value = st.floats(-20, 20)


@st.composite
def tolerance_case(draw, flip_rules=("last_nonzero",), chooses=("all", "first", "random", "cycle")):
    q = draw(components)
    names = NAMES[:q]
    theta0 = [draw(value) for _ in names]
    star = [draw(value) for _ in names]
    eps = [draw(st.floats(1e-3, 2.0)) for _ in names]
    eta0 = [draw(st.floats(0.05, 10.0)) for _ in names]
    gamma = [draw(st.floats(0.05, 0.95)) for _ in names]
    bounded = draw(st.booleans())
    specs = []
    for n, t0, ts in zip(names, theta0, star):
        lo, hi = (min(t0, ts) - draw(st.floats(0, 5)), max(t0, ts) + draw(st.floats(0, 5))) if bounded else (-math.inf, math.inf)
        specs.append(ParameterSpec(n, t0, lo, hi))
    return dict(
        specs=specs, star=star, eps=eps, eta0=eta0, gamma=gamma, seed=draw(st.integers(0, 2**32)),
        choose=draw(st.sampled_from(chooses)), flip_rule=draw(st.sampled_from(flip_rules)),
    )


def check_corrected_bound(case):
    names = [s.name for s in case["specs"]]
    updater = additive(dict(zip(names, case["eta0"])), dict(zip(names, case["gamma"])), case["flip_rule"])
    one_hot = case["choose"] != "all"
    bound = theory.corrected_bound(
        np.array([[s.initial - t for s, t in zip(case["specs"], case["star"])]]), np.array([case["eta0"]]),
        2 * np.array([case["eps"]]), np.array([case["gamma"]]), one_hot,
    )[0]
    prompts, converged, _ = simulate(
        ToleranceUser, case["specs"], updater, int(bound) + 10, seed=case["seed"],
        theta_star=dict(zip(names, case["star"])), epsilon=dict(zip(names, case["eps"])), choose=case["choose"],
    )
    assert converged and prompts <= bound


@settings(max_examples=300, deadline=None)
@given(case=tolerance_case())
def test_theorem2_corrected_bound_is_never_exceeded(case):
    check_corrected_bound(case)


@settings(max_examples=150, deadline=None)
@given(case=tolerance_case(flip_rules=("previous",), chooses=("all", "first")))
def test_the_literal_flip_test_is_enough_when_prompts_do_not_interleave(case):
    check_corrected_bound(case)


@settings(max_examples=150, deadline=None)
@given(star=st.lists(st.floats(0.02, 50), min_size=2, max_size=2), rel_eps=st.floats(0.001, 0.5),
       eta0=st.floats(1.05, 8), gamma=st.floats(0.05, 0.95), choose=st.sampled_from(["all", "first", "cycle"]))
def test_theorem2_holds_for_the_multiplicative_law_in_log_coordinates(star, rel_eps, eta0, gamma, choose):
    specs = [ParameterSpec("a", 1.0, 0.01, 100.0), ParameterSpec("b", 1.0, 0.01, 100.0)]
    updater = MultiplicativeUpdater(MultiplicativeUpdater.Params(eta0=eta0, gamma=gamma), Context())
    eps = [rel_eps * s for s in star]
    width = np.log((np.array(star) + eps) / (np.array(star) - eps))
    bound = theory.corrected_bound(
        -np.log([star]), np.full((1, 2), math.log(eta0)), width[None], np.full((1, 2), gamma), choose != "all"
    )[0]
    prompts, converged, _ = simulate(
        ToleranceUser, specs, updater, int(bound) + 10, theta_star=dict(a=star[0], b=star[1]),
        epsilon=dict(a=eps[0], b=eps[1]), choose=choose,
    )
    assert converged and prompts <= bound


@settings(max_examples=200, deadline=None)
@given(q=st.integers(1, 2), data=st.data(), eta0=st.floats(0.05, 10), gamma=st.floats(0.05, 0.95))
def test_theorem1_corrected_envelope_holds(q, data, eta0, gamma):
    names = NAMES[:q]
    theta0 = [data.draw(value) for _ in names]
    star = [data.draw(value) for _ in names]
    assume(max(abs(a - b) for a, b in zip(theta0, star)) > 1e-6)
    specs = [ParameterSpec(n, t) for n, t in zip(names, theta0)]
    _, _, path = simulate(GradientOracleUser, specs, additive(eta0, gamma), 150, theta_star=dict(zip(names, star)))
    errors = np.array([[[p[n] - s for n, s in zip(names, star)] for p in path]])
    e0 = np.array([[t - s for t, s in zip(theta0, star)]])
    resolution = np.array([1e-12 * (1 + max(map(abs, theta0 + star)))])
    check = theory.check_envelope(errors, e0, np.full((1, q), eta0), np.full((1, q), gamma), resolution)
    assert not check["exceeded_corrected"][0]
    assert check["alpha_fit"][0] <= check["alpha_corrected"][0] * (1 + 1e-9)
