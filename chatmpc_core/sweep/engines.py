"""The two engines of updater-only runs: many users at once, or the plugins one by one.

The vectorised engine runs the user's declared batch rule (:class:`BatchRule`, with
:func:`batch_marker`) and the updater's declared sign-step law (:meth:`SignStepLaw.batch`): the
same law the updater class applies, so both engines give the same rows to the last bit.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from chatmpc_core.api.interfaces import Context, ParameterSpec, VectorisableUser
from chatmpc_core.language.simulated import BEHAVIOUR_SALT, batch_marker, has_randomness, uniforms
from chatmpc_core.sweep.components import CACHE, bounds_of, build_user_and_updater, construct, specs_of, updater_params, user_params
from chatmpc_core.sweep.rows import arrays, law_of, theory_rows
from chatmpc_core.sweep.runs import Run, UpdaterRow


def run_vectorised(runs: list[Run]) -> list[UpdaterRow]:
    first = runs[0].inputs
    names = first.names
    user_entry = CACHE.entry("user", first.user["type"])
    updater_entry = CACHE.entry("updater", first.updater["type"])
    context = Context(parameters=tuple(ParameterSpec(n, 0.0) for n in names))
    per0 = first.numbers()
    uparams = construct(user_entry, user_params(first.user, per0, user_entry), context, None, (), build=False)
    law_params = construct(updater_entry, updater_params(first.updater, per0, updater_entry), context, None, (), build=False)
    rule = user_entry.cls.batch_rule(uparams)
    law, previous = updater_entry.cls.law, law_params.flip_rule == "previous"

    n, q, rounds_max = len(runs), len(names), int(first.max_rounds)
    theta = arrays(runs, "theta0", names)
    star = arrays(runs, "theta_star", names)
    eps = arrays(runs, "epsilon", names)
    eta = arrays(runs, "eta0", names)
    gamma = arrays(runs, "gamma", names)
    # A task's runs are of one grid cell: they share θ's bounds.
    low, high = bounds_of(first)
    lo, hi = np.tile(low, (n, 1)), np.tile(high, (n, 1))
    p_missing = np.full(n, rule.p_missing)
    p_wrong = np.full(n, rule.p_wrong)
    noisy = has_randomness(rule.choose, rule.p_missing, rule.p_wrong)
    rngs = [Context(seed=run.inputs.seed).rng(BEHAVIOUR_SALT) for run in runs] if noisy else []

    last_sign = np.zeros((n, q), dtype=np.int64)
    last_index = np.full(n, -1)
    prompts = np.zeros(n, dtype=np.int64)
    sentences = np.zeros(n, dtype=np.int64)
    rounds = np.zeros(n, dtype=np.int64)
    flips = np.zeros((n, q), dtype=np.int64)
    entered = np.full(n, -1)
    silent_inside = rule.assumption == 2
    track = rule.assumption == 1
    path = np.full((n, rounds_max + 1, q), np.nan) if track else None
    if track:
        path[:, 0] = theta
    block = 64
    draws = np.zeros((n, block, 3))
    certain = np.tile([1.0, 1.0, 0.0], (n, 1))
    live = np.arange(n)  # runs still going; finished ones cost nothing from then on
    for r in range(rounds_max + 1):
        err = theta[live] - star[live]
        inside = np.abs(err) <= eps[live]
        new = live[inside.all(axis=1) & (entered[live] < 0)]
        entered[new] = prompts[new]
        wants = -np.sign(err).astype(np.int64)
        if silent_inside:
            wants[inside] = 0
        going = wants.any(axis=1)
        live, wants = live[going], wants[going]
        if r == rounds_max or not len(live):
            break
        if noisy and r % block == 0:
            draws = uniforms(rngs, block)
        u = draws[live, r % block] if noisy else certain[: len(live)]
        rounds[live] += 1
        markers, last_index[live] = batch_marker(
            wants, rule.choose, u, p_missing[live], p_wrong[live], last_index[live]
        )
        spoke = markers.any(axis=1)
        idx, s = live[spoke], markers[spoke]
        if not len(idx):
            continue
        t, eta[idx], last_sign[idx], flip = law.batch(
            theta[idx], eta[idx], last_sign[idx], s, gamma[idx], lo[idx], hi[idx], previous
        )
        theta[idx] = t
        flips[idx] += flip
        prompts[idx] += 1
        sentences[idx] += (s != 0).sum(axis=1)
        if track:
            path[idx, prompts[idx]] = t
    return theory_rows(runs, names, law, rule, theta, prompts, sentences, rounds, entered, flips,
                       np.zeros(n, dtype=np.int64), path)


def run_plugins(runs: list[Run], base_dir: Path) -> list[UpdaterRow]:
    from chatmpc_core.language.interpreter import Interpreter

    first = runs[0].inputs
    names = first.names
    n, q, rounds_max = len(runs), len(names), int(first.max_rounds)
    law = law_of(CACHE.entry("updater", first.updater["type"]).cls)
    out = {k: np.zeros(n, dtype=np.int64) for k in ("prompts", "sentences", "rounds", "misunderstood")}
    entered = np.full(n, -1)
    theta_final = np.zeros((n, q))
    flips = np.zeros((n, q), dtype=np.int64)
    rule = None
    path = None
    for j, run in enumerate(runs):
        inputs = run.inputs
        specs = specs_of(inputs)
        context = Context(seed=inputs.seed, base_dirs=(base_dir,), parameters=specs)
        user, updater = build_user_and_updater(inputs, context)
        if j == 0:  # a task's runs are of one grid cell: one user class, one rule
            rule = user.batch_rule(user.params) if isinstance(user, VectorisableUser) else None
            if rule is not None and rule.assumption == 1:
                path = np.full((n, rounds_max + 1, q), np.nan)
        extractor = None if inputs.extractor == "perfect" else CACHE.extractor(inputs.extractor, specs, base_dir)
        interpreter = Interpreter(extractor, updater, specs) if extractor else None
        state = interpreter.state if interpreter else updater.initial(specs)
        star, eps = inputs.theta_star, inputs.epsilon

        def apply(marker: dict) -> None:
            nonlocal state
            for i, nm in enumerate(names):
                flips[j, i] += marker.get(nm, 0) * state.last_sign[nm] == -1
            state = updater.update(state, marker)

        if path is not None:
            path[j, 0] = [state.theta[nm] for nm in names]
        for r in range(rounds_max + 1):
            theta = state.theta
            user.set_theta(theta)
            if star and eps:
                inside = all(abs(theta[nm] - star[nm]) <= eps[nm] for nm in names)
            else:
                inside = user.satisfied()
            if entered[j] < 0 and inside:
                entered[j] = out["prompts"][j]
            if user.satisfied() or r == rounds_max:
                break
            out["rounds"][j] += 1
            texts = user.before_trial(r + 1)
            if user.meant is None or not texts:
                continue
            if interpreter is None:
                apply(user.meant)
            else:
                for text, want in user.utterances:
                    before = interpreter.state
                    result = interpreter.interpret(text)
                    if result.marker != {nm: want.get(nm, 0) for nm in names}:
                        out["misunderstood"][j] += 1
                    if interpreter.state is not before:
                        for i, nm in enumerate(names):
                            flips[j, i] += result.marker.get(nm, 0) * before.last_sign[nm] == -1
                state = interpreter.state
            out["prompts"][j] += 1
            out["sentences"][j] += len(texts)
            if path is not None:
                path[j, out["prompts"][j]] = [state.theta[nm] for nm in names]
        theta_final[j] = [state.theta[nm] for nm in names]
    return theory_rows(runs, names, law, rule, theta_final, out["prompts"], out["sentences"],
                       out["rounds"], entered, flips, out["misunderstood"], path)
