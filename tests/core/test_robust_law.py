"""The robust sign-step law: the paper's law that takes a misunderstood prompt back.

Theorem R1 (noiseless bound) and Theorem R2 (a wrong reversal followed by two right prompts is
undone exactly) are property-tested here; docs/theory.md states them and the sweep measures them.
"""

import math

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from chatmpc_core import Context, ParameterSpec
from chatmpc_core.api.errors import ComponentError
from chatmpc_core.language import theory
from chatmpc_core.language.robust import Memory, RobustRule, Wall, robust_one
from chatmpc_core.language.updating import ADDITIVE_LAW, LOG_LAW
from chatmpc_plugins.updaters.additive import AdditiveUpdater
from chatmpc_plugins.updaters.multiplicative import MultiplicativeUpdater

NAMES = ["a", "b", "c"]
SPECS = [ParameterSpec("vase", 0.4, 0.01, 1.0), ParameterSpec("toy", 0.4, 0.01, 1.0)]


def multiplicative(**kw):
    return MultiplicativeUpdater(MultiplicativeUpdater.Params(**kw), Context())


def additive(**kw):
    return AdditiveUpdater(AdditiveUpdater.Params(**kw), Context())


def vase_after(updater, signs):
    state = updater.initial(SPECS)
    for s in signs:
        state = updater.update(state, {"vase": s})
    return state.theta["vase"]


def test_done_when_a_misread_prompt_costs_the_robust_law_little():
    # "Separate from the vase." twice, one read the wrong way, then four more.
    signs = [-1, -1, +1, -1, -1, -1, -1]
    after_two = vase_after(multiplicative(eta0=2.0, gamma=0.5), signs[:2])
    paper = vase_after(multiplicative(eta0=2.0, gamma=0.5), signs)
    robust = vase_after(multiplicative(eta0=2.0, gamma=0.5, law="robust"), signs)
    assert after_two == pytest.approx(0.1)
    assert paper == pytest.approx(0.0707, abs=1e-4)  # the paper's law: γ² for good
    # The misread prompt costs two: the second right one refutes it (tentatively, without
    # stepping onto where it was said) and the last three halve θ from 0.05.
    assert robust <= after_two / 2 and robust == pytest.approx(0.0125)


def test_the_paper_law_stays_the_default_bit_for_bit():
    rng = np.random.default_rng(3)
    signs = rng.choice([-1, 0, 1], size=(60, 2))
    default, paper = additive(eta0=0.7, gamma=0.3), additive(eta0=0.7, gamma=0.3, law="paper")
    specs = [ParameterSpec("vase", 0.0), ParameterSpec("toy", 0.0)]
    a, b = default.initial(specs), paper.initial(specs)
    for s in signs:
        marker = {"vase": int(s[0]), "toy": int(s[1])}
        a, b = default.update(a, marker), paper.update(b, marker)
        assert a.theta == b.theta and a.eta == b.eta and "robust" not in a.memory
    assert default.vector_law is ADDITIVE_LAW and paper.vector_law is ADDITIVE_LAW
    assert additive(law="robust").vector_law is None


def test_a_refuted_prompt_is_replayed_where_it_was_said():
    spec = ParameterSpec("a", 0.0)
    # Without tentative refutations (as for a wall tried once): the step stops on the wall and the
    # prompt said there refutes it.
    rule, state = RobustRule(0.5, None, 1.0, False), (0.0, 1.0, 0, Memory())
    whats = []
    for s in (+1, +1, -1, +1, +1, +1):  # the third is wrong
        theta, eta, last, mem, what = robust_one(ADDITIVE_LAW, *state, s, 0.25, rule, spec, False)
        state = (theta, eta, last, mem)
        whats.append(what)
    assert whats == [None, None, "flip", "double_flip", None, "undone"]
    assert state[0] == pytest.approx(3.0) and state[1] == 1.0  # as if it had never been said


def test_a_reversal_against_a_wall_is_held_until_said_again():
    spec = ParameterSpec("a", 1.0)
    rule = RobustRule(0.5, None, 2.0)

    def run(signs):
        state, whats = (1.0, 2.0, 0, Memory()), []
        for s in signs:
            theta, eta, last, mem, what = robust_one(ADDITIVE_LAW, *state, s, 0.4375, rule, spec, False)
            state = (theta, eta, last, mem)
            whats.append(what)
        return state, whats

    # A user who wants θ in [1.0625, 1.1875] said "up" at 1, then "down" at 3, 2.125 and 1.25
    # (which jumps to 0.375, past the wall at 1) and "up" at 0.375 (to 0.7578). "Down" there is
    # below where "up" was said first: it contradicts that wall, so it is held.
    path = [+1, -1, -1, -1, +1]
    (theta, _, _, mem), whats = run(path + [-1])
    assert whats[-1] == "held" and mem.held == -1 and theta == pytest.approx(0.7578125)
    # "Up" again forgets it: the same step as without it.
    (theta, *_), whats = run(path + [-1, +1])
    assert whats[-1] is None and theta == pytest.approx(0.7578125 + 0.3828125)
    # Said again, it refutes the wall and is replayed where that prompt was said (1), with the
    # step stored there (2) but at most 1/(γ δ) times the present one: 0.3828 / 0.21875 = 1.75.
    (theta, *_), whats = run(path + [-1, -1])
    assert whats[-2:] == ["held", "undone"] and theta == pytest.approx(1.0 - 1.75)


def test_the_robust_options_are_checked():
    with pytest.raises(ComponentError, match="eta_max for 'vase' must be at least eta0"):
        multiplicative(eta0=2.0, law="robust", eta_max=1.5).initial(SPECS)
    with pytest.raises(ComponentError, match="eta_min for 'vase' must be in"):
        multiplicative(eta0=2.0, law="robust", eta_min=0.9).initial(SPECS)
    with pytest.raises(ComponentError, match="eta_min for 'vase' must be in"):
        additive(eta0=1.0, law="robust", eta_min=2.0).initial(SPECS)
    with pytest.raises(ComponentError, match="away must be -1 or \\+1"):
        multiplicative(away=0.5).initial(SPECS)
    with pytest.raises(ValidationError, match="double_flip_decay"):
        multiplicative(double_flip_decay=0.2)
    with pytest.raises(ValidationError, match="law"):
        multiplicative(law="fancy")


def test_eta_min_floors_the_steps_and_eta_max_lets_them_grow_back():
    u = additive(eta0=1.0, gamma=0.5, law="robust", eta_min=0.3, eta_max=4.0)
    state = u.initial([ParameterSpec("a", 0.0)])
    for s in (+1, -1, +1, -1, +1):
        state = u.update(state, {"a": s})
    assert state.eta["a"] == pytest.approx(0.3)
    growing = u.initial([ParameterSpec("a", 0.0)])
    steps = []
    for _ in range(4):
        before = growing.theta["a"]
        growing = u.update(growing, {"a": +1})
        steps.append(growing.theta["a"] - before)
    assert steps == pytest.approx([1.0, 2.0, 4.0, 4.0])


def test_a_step_that_misread_prompts_shrank_far_from_any_wall_grows_back():
    spec, rule = ParameterSpec("a", 0.0), RobustRule(0.5, None, 1.0)
    wall = Memory(up=(Wall(2.0, 1.0, -1, False),))  # "lower" was said at 2
    # Going up with a step of 0.001, 2 below that wall: a noiseless run keeps the wall within
    # e/min(γ, δ); here it is 2000 steps away, so the step grows to 2·min(γ, δ) = 0.5.
    theta, eta, *_, what = robust_one(ADDITIVE_LAW, 0.0, 0.001, +1, wall, +1, 0.25, rule, spec, False)
    assert what == "grown" and eta == pytest.approx(0.5) and theta == pytest.approx(0.5)
    near = robust_one(ADDITIVE_LAW, 1.9, 0.1, +1, wall, +1, 0.25, rule, spec, False)
    assert near[-1] is None and near[1] == 0.1


# --- Theorem R1: the noiseless bound ---------------------------------------------------------------


def tolerance_run(updater, specs, star, eps, choose, rounds):
    """A noiseless tolerance user (Assumption 2) against ``updater``: (prompts, converged, refuted,
    tentative), where ``refuted`` also counts steps that grew after a first flip and tentative
    refutations that the next prompt did not take back (never, noiselessly); ``tentative``: how
    many tentative refutations were made."""
    state = updater.initial(specs)
    names = [s.name for s in specs]
    refuted = tentative = 0
    for prompts in range(rounds):
        flipped = {n: bool(state.memory.get("robust", {}).get(n, Memory()).up) and
                   bool(state.memory["robust"][n].down) for n in names}
        wants = {n: (0 if abs(state.theta[n] - star[n]) <= eps[n] else (-1 if state.theta[n] > star[n] else 1))
                 for n in names}
        out = [n for n in names if wants[n]]
        if not out:
            return prompts, True, refuted, tentative
        marker = wants if choose == "all" else {out[0]: wants[out[0]]}
        pending = {n: state.memory.get("robust", {}).get(n, Memory()).alt for n in names}
        for n, sign in marker.items():  # would this prompt refute a wall? (robust_one's test)
            if not sign:
                continue
            if pending[n] is not None:
                # A tentative refutation: the next prompt turns back, and the law takes the state
                # it would have had on the wall (a noiseless user says there what it said before).
                refuted += sign != -state.last_sign[n]
                continue
            ahead = state.memory.get("robust", {}).get(n, Memory()).ahead(sign)
            y = updater.law.forward(state.theta[n])
            refuted += bool(ahead) and sign * (y - ahead[-1].y) >= -1e-9 * (abs(y) + abs(updater.law.step_size(state.eta[n])))
        before = state
        state = updater.update(state, marker)
        made = {n for n in names if state.memory.get("robust", {}).get(n, Memory()).alt is not None}
        tentative += len(made)
        refuted += sum(flipped[n] and state.eta[n] > before.eta[n] and n not in made and pending[n] is None
                       for n in names)
    return rounds, False, refuted, tentative


value = st.floats(-10, 10, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(data=st.data(), q=st.integers(1, 3), choose=st.sampled_from(["all", "first"]), bounded=st.booleans(),
       grow=st.sampled_from([1.0, 1.0, 3.0]))
def test_theorem_r1_the_noiseless_bound_is_never_exceeded(data, q, choose, bounded, grow):
    names = NAMES[:q]
    theta0 = {n: data.draw(value) for n in names}
    star = {n: data.draw(value) for n in names}
    eps = {n: data.draw(st.floats(1e-3, 2.0)) for n in names}
    eta0 = {n: data.draw(st.floats(0.05, 10.0)) for n in names}
    gamma = data.draw(st.floats(0.05, 0.95))
    specs = []
    for n in names:
        lo, hi = (min(theta0[n], star[n]) - data.draw(st.floats(0, 5)),
                  max(theta0[n], star[n]) + data.draw(st.floats(0, 5))) if bounded else (-math.inf, math.inf)
        specs.append(ParameterSpec(n, theta0[n], lo, hi))
    eta_max = {n: eta0[n] * grow for n in names}
    updater = additive(eta0=eta0, gamma=gamma, law="robust", eta_max=eta_max)
    row = lambda d: np.array([[d[n] for n in names]])  # noqa: E731
    bound = theory.robust_bound(row(theta0) - row(star), row(eta0), 2 * row(eps), np.full((1, q), gamma),
                                choose != "all", 0.5, row(eta_max))[0]
    prompts, converged, refuted, _ = tolerance_run(updater, specs, star, eps, choose, int(bound) + 10)
    assert converged and prompts <= bound
    assert refuted == 0  # a noiseless user never contradicts a wall, nor needs a step back


@settings(max_examples=150, deadline=None)
@given(star=st.floats(0.02, 50), rel_eps=st.floats(0.001, 0.5), eta0=st.floats(1.05, 8), gamma=st.floats(0.05, 0.95))
def test_theorem_r1_holds_for_the_multiplicative_law_in_log_coordinates(star, rel_eps, eta0, gamma):
    specs = [ParameterSpec("a", 1.0, 0.01, 100.0)]
    updater = multiplicative(eta0=eta0, gamma=gamma, law="robust")
    eps = rel_eps * star
    width = math.log((star + eps) / (star - eps))
    bound = theory.robust_bound(np.array([[-math.log(star)]]), np.array([[math.log(eta0)]]), np.array([[width]]),
                                np.array([[gamma]]), True)[0]
    prompts, converged, *_ = tolerance_run(updater, specs, {"a": star}, {"a": eps}, "first", int(bound) + 10)
    assert converged and prompts <= bound


@settings(max_examples=300, deadline=None)
@given(theta0=value, star=value, eps=st.floats(1e-3, 1.0), eta0=st.floats(0.05, 5.0), gamma=st.floats(0.05, 0.95),
       lower=st.floats(0, 3), log=st.booleans())
@example(theta0=0.0, star=1.3, eps=0.01, eta0=2.5, gamma=0.5, lower=3.0, log=False)  # makes a tentative one
@example(theta0=0.10859142852459736, star=4.96875, eps=0.10859142852459736, eta0=4.96875,
         gamma=0.10859142852459736, lower=0.0, log=False)  # a wall on the interval's edge
def test_tentative_refutations_leave_a_noiseless_users_prompts_as_they_were(theta0, star, eps, eta0, gamma, lower,
                                                                            log):
    # The same noiseless user with and without the rule: every tentative refutation is taken back
    # at the next prompt, which the user says as it would have on the wall.
    law = LOG_LAW if log else ADDITIVE_LAW
    if log:
        theta0, star, eta0 = math.exp(theta0 / 5), math.exp(star / 5), 1.0 + eta0
    spec = ParameterSpec("a", theta0, min(theta0, star) - lower if not log else 1e-3, math.inf)

    def run(tentative):
        state, n, walls = (theta0, eta0, 0, Memory()), 0, []
        rule = RobustRule(0.5, None, eta0, tentative)
        while n < 2000:
            s = 0 if abs(state[0] - star) <= eps else (-1 if state[0] > star else 1)
            if not s:
                return n, walls
            *state, what = robust_one(law, *state, s, gamma, rule, spec, False)
            if what == "tentative":
                walls.append(state[3].alt[0])  # θ on the wall it refuted
            n += 1
        return n, walls

    (with_rule, walls), (without, none) = run(True), run(False)
    assert none == []
    if with_rule != without:
        # Only rounding tells them apart: the step onto a wall lands within 1e-9 of it, and where
        # the wall is as close to the edge of the person's interval, that step may land inside
        # (one prompt fewer without the rule).
        edge = [w for w in walls if abs(abs(w - star) - eps) <= 1e-9 * (abs(star) + abs(eta0) + 1)]
        assert with_rule == without + 1 and edge, (with_rule, without, walls)


def test_a_tentative_refutation_is_confirmed_by_going_on_and_taken_back_by_turning_back():
    spec, rule = ParameterSpec("a", 0.0), RobustRule(0.5, None, 1.0)
    state = (0.0, 1.0, 0, Memory())
    for s in (+1, +1, -1, +1):  # the third is the misread one: the law is now half way back
        *state, what = robust_one(ADDITIVE_LAW, *state, s, 0.25, rule, spec, False)
    assert state[0] == pytest.approx(1.875) and what == "double_flip"
    # "Up" again: the step would land on 2, where "down" was said; it is refuted there and now.
    *tentative, what = robust_one(ADDITIVE_LAW, *state, +1, 0.25, rule, spec, False)
    assert what == "tentative" and tentative[0] == pytest.approx(3.0) and tentative[1] == 1.0
    assert tentative[3].alt is not None
    # Going on confirms it: the state is that of a run without the misread prompt.
    *confirmed, what = robust_one(ADDITIVE_LAW, *tentative, +1, 0.25, rule, spec, False)
    assert confirmed[0] == pytest.approx(4.0) and confirmed[3].alt is None
    # Turning back: the law is where a step onto 2 and "down" said there would have left it.
    on_wall = robust_one(ADDITIVE_LAW, *state, +1, 0.25, RobustRule(0.5, None, 1.0, False), spec, False)
    assert on_wall[0] == pytest.approx(2.0)
    expected = robust_one(ADDITIVE_LAW, *on_wall[:4], -1, 0.25, rule, spec, False)
    *back, what = robust_one(ADDITIVE_LAW, *tentative, -1, 0.25, rule, spec, False)
    assert back[:3] == pytest.approx(expected[:3]) and what == expected[4] == "flip"
    assert back[3].up[-1].y == pytest.approx(2.0) and back[3].up[-1].tried
    # A wall confirmed so is not refuted tentatively again: the step stops on it.
    assert back[3].up[-1].tried


def test_the_robust_bound_is_the_papers_for_gamma_at_least_a_half():
    args = (np.array([[7.3, -2.1]]), np.array([[0.4, 1.3]]), np.array([[0.01, 0.2]]))
    for g in (0.5, 0.7, 0.9):
        gamma = np.full((1, 2), g)
        assert theory.robust_bound(*args, gamma, True) == theory.corrected_bound(*args, gamma, True)
    k = theory.double_flip_extra(np.array([0.1, 0.3, 0.49, 0.5]), 0.5)
    assert k.tolist() == [3.0, 1.0, 1.0, 0.0]  # ⌈log2(1/γ)⌉ - 1


# --- Theorem R2: a wrong reversal is undone ----------------------------------------------------------


@settings(max_examples=400, deadline=None)
@given(theta0=value, star=value, eps=st.floats(1e-3, 1.0), eta0=st.floats(0.05, 5.0),
       gamma=st.floats(0.05, 0.95), k=st.integers(1, 40))
@example(theta0=0.0, star=1.5, eps=1 / 3, eta0=1.1, gamma=1 / 3, k=2)  # the way back enters the interval
def test_theorem_r2_a_wrong_reversal_costs_at_most_two_prompts_and_is_undone(theta0, star, eps, eta0, gamma, k):
    updater = additive(eta0=eta0, gamma=gamma, law="robust")
    state = updater.initial([ParameterSpec("a", theta0)])
    right = lambda st_: 0 if abs(st_.theta["a"] - star) <= eps else (-1 if st_.theta["a"] > star else 1)  # noqa: E731
    # A noiseless run, up to the first prompt from the k-th on whose right sign goes on the same way.
    for n in range(400):
        s = right(state)
        if not s or n >= k and s == state.last_sign["a"]:
            break
        state = updater.update(state, {"a": s})
    assume(s != 0 and s == state.last_sign["a"])
    once = updater.update(state, {"a": s})
    noisy = updater.update(state, {"a": -s})  # read the wrong way
    held = noisy.memory["robust"]["a"].held == -s
    if held:  # it contradicted a wall: θ stayed, and the next right prompt forgets it
        assert noisy.theta == state.theta
    for _ in range(1 if held else 2):
        if right(noisy) == 0:
            # The way back passed through the person's interval: satisfied sooner, no prompt more.
            assert abs(noisy.theta["a"] - star) <= eps
            return
        assert right(noisy) == s
        noisy = updater.update(noisy, {"a": s})
    if right(noisy) == 0 and right(once) != 0:
        return  # the way back ended in the person's interval: satisfied sooner
    # Where the right prompt alone was itself a tentative refutation, the noisy run may be in the
    # state on the wall that it stands for (which a noiseless next prompt takes).
    got = direct(noisy)
    same = [w for w in {direct(once), settled(once)} if got[1:] == w[1:]
            and got[0] == pytest.approx(w[0], rel=1e-9, abs=1e-9 * (abs(star) + eta0))]
    assert same, (got, direct(once), settled(once))


def direct(state):
    return state.theta["a"], state.eta["a"], state.last_sign["a"], state.memory["robust"]["a"].flip


def settled(state):
    """(θ, η, last sign, flip flag) of parameter "a", or, after a tentative refutation, those of
    the state on the wall it stands for (which the next prompt takes if it turns back, and a
    noiseless user's next prompt does)."""
    mem = state.memory["robust"]["a"]
    if mem.alt is not None:
        theta, eta, last, on_wall = mem.alt
        return theta, eta, last, on_wall.flip
    return direct(state)


# --- the sweep -------------------------------------------------------------------------------------


def test_the_sweep_runs_the_robust_law_one_by_one_with_its_own_bound(tmp_path):
    from conftest import CONFIGS, write
    from chatmpc_core.sweep import load_sweep, run_sweep

    path = write(tmp_path / "laws.yaml", f"""
name: laws
seed: 5
parameters: [vase, toy]
user: {{type: tolerance, templates: {CONFIGS / "users" / "navigation_templates.yaml"}}}
theta0: {{uniform: [-5, 5]}}
theta_star: {{uniform: [-5, 5]}}
epsilon: {{loguniform: [0.01, 0.5]}}
eta0: {{loguniform: [0.1, 5]}}
gamma: {{uniform: [0.1, 0.9], shared: true}}
max_rounds: 600
draws: 25
blocks:
  - name: laws
    grid:
      updater.law: [paper, robust]
      user.p_wrong: [0.0, 0.1]
""")
    sweep = load_sweep(path)
    engines = {run.inputs.updater.get("law"): sweep.engines[run.key] for run in sweep.runs}
    assert engines == {"paper": "vectorised", "robust": "plugins"}
    rows = run_sweep(path, tmp_path / "out", plots=False).rows
    for row in rows:
        i = row["inputs"]
        names = ["vase", "toy"]
        arr = lambda k: np.array([[i[k][n] for n in names]])  # noqa: E731
        args = (arr("theta0") - arr("theta_star"), arr("eta0"), 2 * arr("epsilon"), arr("gamma"), True)
        bound = theory.robust_bound(*args) if i["updater"]["law"] == "robust" else theory.corrected_bound(*args)
        assert row["bound_corrected"] == int(bound[0])
        if i["user"]["p_wrong"] == 0:
            assert row["converged"] and row["prompts"] <= row["bound_corrected"]
    robust = [r for r in rows if r["inputs"]["updater"]["law"] == "robust" and r["inputs"]["user"]["p_wrong"]]
    assert all(r["converged"] for r in robust)
