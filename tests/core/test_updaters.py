"""The update law (paper eqs. (3)-(4), Remark 1) and the designer's bounds."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from chatmpc_core import Context, ParameterSpec
from chatmpc_core.api.errors import ComponentError
from chatmpc_plugins.updaters.additive import AdditiveUpdater
from chatmpc_plugins.updaters.multiplicative import MultiplicativeUpdater

SPECS = [ParameterSpec("vase", 0.4, 0.01, 1.0), ParameterSpec("toy", 0.4, 0.01, 1.0)]


def additive(**kw):
    return AdditiveUpdater(AdditiveUpdater.Params(**kw), Context())


def multiplicative(**kw):
    return MultiplicativeUpdater(MultiplicativeUpdater.Params(**kw), Context())


def run(updater, markers, specs=SPECS):
    state = updater.initial(specs)
    states = [state]
    for m in markers:
        state = updater.update(state, m)
        states.append(state)
    return states


def test_paper_example_separate_from_the_vase_halves_theta():
    states = run(multiplicative(eta0=2.0), [{"vase": -1}, {"toy": +1}])
    assert states[1].theta == pytest.approx({"vase": 0.2, "toy": 0.4})
    assert states[2].theta == pytest.approx({"vase": 0.2, "toy": 0.8})


def test_additive_step_and_decay_on_flip():
    specs = [ParameterSpec("a", 0.0)]
    states = run(additive(eta0=1.0, gamma=0.5), [{"a": 1}, {"a": 1}, {"a": -1}, {"a": -1}, {"a": 1}], specs)
    assert [s.theta["a"] for s in states] == pytest.approx([0, 1, 2, 1.5, 1.0, 1.25])
    assert [s.eta["a"] for s in states] == pytest.approx([1, 1, 1, 0.5, 0.5, 0.25])


def test_per_parameter_steps_and_decays():
    specs = [ParameterSpec("a", 0.0), ParameterSpec("b", 0.0)]
    u = additive(eta0={"a": 1.0, "b": 0.1}, gamma={"a": 0.5, "b": 0.9})
    states = run(u, [{"a": 1, "b": 1}, {"a": -1, "b": -1}], specs)
    assert states[2].theta == pytest.approx({"a": 0.5, "b": 0.1 - 0.09})


def test_flip_rules_with_interleaved_one_hot_markers():
    # Prompts alternate between parameters: the literal rule compares with s_i(τ-1) = 0 and never
    # decays; the default compares with the last non-zero marker of that parameter (erratum 6).
    specs = [ParameterSpec("a", 0.0), ParameterSpec("b", 0.0)]
    markers = [{"a": 1}, {"b": 1}, {"a": -1}, {"b": -1}]
    last = run(additive(eta0=1.0, gamma=0.5), markers, specs)[-1]
    literal = run(additive(eta0=1.0, gamma=0.5, flip_rule="previous"), markers, specs)[-1]
    assert last.eta == {"a": 0.5, "b": 0.5}
    assert literal.eta == {"a": 1.0, "b": 1.0}


def test_unknown_parameter_in_step_settings_is_a_component_error():
    with pytest.raises(ComponentError, match="unknown parameter"):
        additive(eta0={"vase": 1.0, "sofa": 2.0}).initial(SPECS)


def test_gamma_outside_unit_interval_is_rejected():
    with pytest.raises(ComponentError, match="gamma"):
        additive(gamma=1.5).initial(SPECS)


def test_multiplicative_needs_positive_bounds():
    with pytest.raises(ComponentError, match="positive"):
        multiplicative().initial([ParameterSpec("a", 1.0, 0.0, 2.0)])


def test_marker_for_unknown_parameter_is_rejected():
    u = additive()
    with pytest.raises(ValueError, match="unknown"):
        u.update(u.initial(SPECS), {"sofa": 1})


markers = st.lists(
    st.fixed_dictionaries({"vase": st.sampled_from([-1, 0, 1]), "toy": st.sampled_from([-1, 0, 1])}),
    max_size=60,
)
bounds = st.tuples(st.floats(0.001, 10), st.floats(0.001, 10)).map(sorted)


@settings(max_examples=300, deadline=None)
@given(markers=markers, bounds=bounds, eta0=st.floats(1.01, 20), gamma=st.floats(0.05, 0.95),
       which=st.sampled_from(["additive", "multiplicative"]), where=st.floats(0, 1))
def test_bounds_hold_whatever_the_user_says(markers, bounds, eta0, gamma, which, where):
    lo, hi = bounds
    init = lo + where * (hi - lo)
    specs = [ParameterSpec("vase", init, lo, hi), ParameterSpec("toy", init, lo, hi)]
    u = additive(eta0=eta0, gamma=gamma) if which == "additive" else multiplicative(eta0=eta0, gamma=gamma)
    for state in run(u, markers, specs):
        for value in state.theta.values():
            assert lo <= value <= hi


@settings(max_examples=200, deadline=None)
@given(markers=markers, eta0=st.floats(1.05, 8), gamma=st.floats(0.05, 0.95))
def test_multiplicative_is_the_additive_law_on_log_theta(markers, eta0, gamma):
    specs = [ParameterSpec("vase", 1.0, 1e-12, 1e12), ParameterSpec("toy", 1.0, 1e-12, 1e12)]
    log_specs = [ParameterSpec("vase", 0.0), ParameterSpec("toy", 0.0)]
    mult = run(multiplicative(eta0=eta0, gamma=gamma), markers, specs)
    add = run(additive(eta0=math.log(eta0), gamma=gamma), markers, log_specs)
    for m, a in zip(mult, add):
        for name in ("vase", "toy"):
            assert math.log(m.theta[name]) == pytest.approx(a.theta[name], abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(theta_star=st.floats(-50, 50), eta0=st.floats(0.1, 10), gamma=st.floats(0.1, 0.9))
def test_gradient_oracle_error_shrinks_below_every_tolerance(theta_star, eta0, gamma):
    # Theorem 1: with s = -sgn(θ - θ*), |θ - θ*| shrinks geometrically.
    u = additive(eta0=eta0, gamma=gamma)
    state = u.initial([ParameterSpec("a", 0.0)])
    for _ in range(2000):
        e = state.theta["a"] - theta_star
        if abs(e) < 1e-6:
            break
        state = u.update(state, {"a": -1 if e > 0 else 1})
    assert abs(state.theta["a"] - theta_star) < 1e-6
