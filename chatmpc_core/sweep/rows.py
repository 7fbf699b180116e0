"""Rows of updater-only runs, with the bounds of Theorems 1 and 2 in the law's coordinate."""

from __future__ import annotations

from operator import attrgetter

import numpy as np

from chatmpc_core.language import theory
from chatmpc_core.api.interfaces import BatchRule
from chatmpc_core.sweep.runs import Run, UpdaterRow
from chatmpc_core.language.updating import SignStepLaw, SignStepUpdater


def law_of(updater_cls) -> SignStepLaw | None:
    """The sign-step law an updater class declares (None: it declares none)."""
    return updater_cls.law if issubclass(updater_cls, SignStepUpdater) else None


def arrays(runs: list[Run], field: str, names: list[str]) -> np.ndarray:
    """One of the runs' numeric inputs (``theta0``, ...) as an array (runs, parameters)."""
    value = attrgetter(field)
    return np.array([[value(run.inputs)[n] for n in names] for run in runs], dtype=float)


def coordinate(law: SignStepLaw | None):
    """θ → the update law's coordinate (log θ for the multiplicative law), with numpy."""
    if law is None or not law.log:
        return lambda x: x, False

    def log(x):
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.log(x)

    return log, True


def theorem2_bounds(runs: list[Run], names, law, choose) -> dict[str, np.ndarray]:
    """Theorem 2's bounds for users of Assumption 2, in the law's coordinate (a row each)."""
    fwd, log = coordinate(law)
    theta0, star = arrays(runs, "theta0", names), arrays(runs, "theta_star", names)
    eta0, gamma, eps = arrays(runs, "eta0", names), arrays(runs, "gamma", names), arrays(runs, "epsilon", names)
    step0 = np.log(eta0) if log else eta0
    # Multiplicatively the interval is [log(θ*-ε), log(θ*+ε)], unbounded below if θ* ≤ ε.
    low = np.where(star - eps > 0, fwd(np.where(star - eps > 0, star - eps, 1.0)), -np.inf)
    width = fwd(star + eps) - low if log else 2 * eps
    block = runs[0].inputs.updater
    if block.get("law") == "robust":  # Theorem R1 (docs/theory.md); a task's runs share a cell
        cap = block.get("eta_max")
        cap = eta0 if cap is None else arrays(runs, "eta0", names) * 0 + _per(cap, names)
        corrected = theory.robust_bound(fwd(theta0) - fwd(star), step0, width, gamma, choose != "all",
                                        block.get("double_flip_decay", 0.5), np.log(cap) if log else cap)
    else:
        corrected = theory.corrected_bound(fwd(theta0) - fwd(star), step0, width, gamma, choose != "all")
    return {
        "bound_paper": theory.paper_bound(step0, width, gamma),
        "bound_paper_base_gamma": theory.paper_bound_base_gamma(step0, width, gamma),
        "bound_corrected": corrected,
    }


def _per(value, names) -> np.ndarray:
    """A block's one-value-or-per-parameter option as a row (parameters,)."""
    return np.array([value[n] if isinstance(value, dict) else value for n in names], dtype=float)


def bound_values(bounds: dict[str, np.ndarray], j: int) -> dict[str, int | None]:
    return {name: (int(v[j]) if np.isfinite(v[j]) else None) for name, v in bounds.items()}


def theory_rows(runs: list[Run], names, law, rule: BatchRule | None, theta, prompts, sentences,
                rounds, entered, flips, misunderstood, path) -> list[UpdaterRow]:
    """Rows of updater-only runs; Theorem 2's bounds for users of Assumption 2, Theorem 1's
    envelope where the path was tracked (Assumption 1)."""
    fwd, log = coordinate(law)
    theta0 = arrays(runs, "theta0", names)
    star = arrays(runs, "theta_star", names)
    eta0 = arrays(runs, "eta0", names)
    gamma = arrays(runs, "gamma", names)
    step0 = np.log(eta0) if log else eta0
    error0 = fwd(theta0) - fwd(star)
    converged = entered >= 0
    bounds = theorem2_bounds(runs, names, law, rule.choose) if rule is not None and rule.assumption == 2 else {}
    check = None
    if path is not None:
        errors = fwd(path) - fwd(star)[:, None, :]
        scale = np.maximum(np.abs(fwd(star)).max(axis=1), np.abs(fwd(theta0)).max(axis=1))
        check = theory.check_envelope(errors, error0, step0, gamma, 1e-12 * (1 + scale))
        norms = np.sqrt((errors**2).sum(axis=-1))
    rows = []
    for j, run in enumerate(runs):
        row = UpdaterRow(
            key=run.key,
            inputs=run.inputs,
            prompts=int(entered[j] if converged[j] else prompts[j]),
            prompts_total=int(prompts[j]),
            sentences=int(sentences[j]),
            rounds=int(rounds[j]),
            converged=bool(converged[j]),
            theta_final={nm: float(theta[j, i]) for i, nm in enumerate(names)},
            flips={nm: int(flips[j, i]) for i, nm in enumerate(names)},
            misunderstood=int(misunderstood[j]),
        )
        if bounds:
            values = bound_values(bounds, j)
            row.bound_paper, row.bound_paper_base_gamma = values["bound_paper"], values["bound_paper_base_gamma"]
            row.bound_corrected = values["bound_corrected"]
        if check is not None:
            row.envelope = {k: (bool(v[j]) if v.dtype == bool else float(v[j])) for k, v in check.items()}
            if run.inputs.record_errors:
                row.errors = [float(x) for x in norms[j, : prompts[j] + 1]]
        rows.append(row)
    return rows
