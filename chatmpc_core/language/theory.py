"""The convergence bounds of the paper's §III, as printed and as corrected (SPEC §2 errata).

Everything is in the update law's coordinate (θ for the additive law, log θ for the
multiplicative one) and vectorised: arrays of shape (..., q), the last axis over θ's components.
``width`` is the width of a component's acceptance interval in that coordinate (2ε additively).

Theorem 1 (gradient oracle): ‖θ(τ) - θ*‖ ≤ α γ^{τ/C}, C = ⌈1/γ⌉. The proof's
μ(τ) ≥ D + ⌊(τ-D)/C⌋ should read 1 + ⌊(τ-D)/C⌋ (only one flip has happened at τ = D), so its
α = γ^{D-D/C-2} η0 is too small whenever D ≥ 2; the corrected α_i = max(η0 γ^{-1-D/C},
|e0| γ^{-(D-1)/C}) also covers the approach before the first flip.

Theorem 2 (tolerance user): per component, at most D_i prompts approach θ*_i and m_i phases of at
most C_i prompts follow, m_i being the first phase whose step γ^{m} η0 fits the acceptance
interval: τ_i ≤ D_i + m_i C_i. Markers that move every component at once need max_i τ_i prompts;
one-hot markers need Σ_i τ_i.

The robust law (chatmpc_core.language.robust), Theorem R1: τ_i ≤ D'_i + m_i C_i + K_i, where the
approach D'_i grows its steps by 1/γ up to η_max (D'_i = D_i for η_max = η0), m_i counts decays
from the approach's last step L0_i and K_i = ⌈log_{1/δ}(1/γ_i)⌉ - 1 (0 for γ_i ≥ δ = ½) pays
for double flips decaying by δ instead of γ.
"""

from __future__ import annotations

import numpy as np

# Relative slack so that a step equal to the interval's width in exact arithmetic, which may
# land just outside it in floating point, counts as not fitting.
_FIT_SLACK = 1e-9


def _f(x) -> np.ndarray:
    return np.asarray(x, dtype=float)


def flip_interval(gamma) -> np.ndarray:
    """C = ⌈1/γ⌉: prompts between flips at most."""
    return np.ceil(1.0 / _f(gamma))


def approach_steps(error0, eta0) -> np.ndarray:
    """D = ⌈|θ0 - θ*| / η0⌉: prompts before the first flip at most (erratum 2)."""
    return np.ceil(np.abs(_f(error0)) / _f(eta0))


def flips_to_fit(eta0, width, gamma) -> np.ndarray:
    """m: the fewest decays γ after which the step η0 γ^m fits an interval of ``width``."""
    eta0, width, gamma = _f(eta0), _f(width), _f(gamma)
    fit = width * (1 - _FIT_SLACK)
    with np.errstate(divide="ignore", invalid="ignore"):
        m = np.ceil(np.log(eta0 / fit) / np.log(1.0 / gamma))
    return np.where(eta0 <= fit, 0.0, m)


def paper_bound(eta0, width, gamma) -> np.ndarray:
    """Theorem 2 as printed with log base 1/γ (erratum 1): max_i ⌈log_{1/γ}(η0/2ε)⌉ ⌈1/γ⌉."""
    with np.errstate(divide="ignore"):
        logs = np.log(_f(eta0) / _f(width)) / np.log(1.0 / _f(gamma))
    return np.max(np.maximum(np.ceil(logs), 0.0) * flip_interval(gamma), axis=-1)


def paper_bound_base_gamma(eta0, width, gamma) -> np.ndarray:
    """Theorem 2 literally, log base γ: negative whenever η0 > 2ε (erratum 1)."""
    with np.errstate(divide="ignore"):
        logs = np.log(_f(eta0) / _f(width)) / np.log(_f(gamma))
    return np.max(np.ceil(logs) * flip_interval(gamma), axis=-1)


def component_bound(error0, eta0, width, gamma) -> np.ndarray:
    """τ_i ≤ D_i + m_i C_i: prompts about component i until it is inside its interval."""
    return approach_steps(error0, eta0) + flips_to_fit(eta0, width, gamma) * flip_interval(gamma)


def corrected_bound(error0, eta0, width, gamma, one_hot: bool) -> np.ndarray:
    """Prompts until θ is in the acceptance region: Σ_i τ_i for one-hot markers, else max_i."""
    per = component_bound(error0, eta0, width, gamma)
    return per.sum(axis=-1) if one_hot else per.max(axis=-1)


def rate(gamma) -> np.ndarray:
    """γ^{1/C}: the envelope's decay per prompt."""
    gamma = _f(gamma)
    return gamma ** (1.0 / flip_interval(gamma))


def alpha_paper(error0, eta0, gamma) -> np.ndarray:
    """α_i = γ^{D - D/C - 2} η0, as in the proof of Theorem 1."""
    gamma, eta0 = _f(gamma), _f(eta0)
    d, c = approach_steps(error0, eta0), flip_interval(gamma)
    return gamma ** (d - d / c - 2) * eta0


def alpha_corrected(error0, eta0, gamma) -> np.ndarray:
    """α_i = max(η0 γ^{-1-D/C}, |e0| γ^{-(D-1)/C}): after and before the first flip."""
    gamma, eta0, e0 = _f(gamma), _f(eta0), np.abs(_f(error0))
    d, c = approach_steps(e0, eta0), flip_interval(gamma)
    return np.maximum(eta0 * gamma ** (-1 - d / c), e0 * gamma ** (-(d - 1) / c))


def envelope(alpha, gamma, tau) -> np.ndarray:
    """√Σ_i (α_i γ_i^{τ/C_i})² at prompts ``tau`` (shape (T,)): (..., T)."""
    terms = _f(alpha)[..., None, :] * rate(gamma)[..., None, :] ** _f(tau)[:, None]
    return np.sqrt((terms**2).sum(axis=-1))


def check_envelope(errors, error0, eta0, gamma, resolution) -> dict[str, np.ndarray]:
    """Compare error trajectories with Theorem 1's envelope.

    ``errors`` (N, T, q): θ(τ) - θ* in the law's coordinate, NaN after a run's last prompt.
    Errors at or below ``resolution`` (N,) are floating-point rounding, not convergence, and
    are not checked. Returns per run: the proof's and the corrected α, the smallest α that fits
    (α_fit = max_τ ‖e(τ)‖ / r^τ with r the slowest γ_i^{1/C_i}) and whether each envelope is
    exceeded.
    """
    errors = _f(errors)
    tau = np.arange(errors.shape[1])
    norm = np.sqrt((errors**2).sum(axis=-1))
    checked = ~np.isnan(norm) & (norm > _f(resolution)[:, None])
    a_paper = np.sqrt((alpha_paper(error0, eta0, gamma) ** 2).sum(axis=-1))
    a_corr = np.sqrt((alpha_corrected(error0, eta0, gamma) ** 2).sum(axis=-1))
    env_paper = envelope(alpha_paper(error0, eta0, gamma), gamma, tau)
    env_corr = envelope(alpha_corrected(error0, eta0, gamma), gamma, tau)
    slowest = rate(gamma).max(axis=-1)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        ratio = np.where(checked, norm / slowest[:, None] ** tau[None, :], 0.0)
    return {
        "alpha_paper": a_paper,
        "alpha_corrected": a_corr,
        "alpha_fit": ratio.max(axis=1),
        "exceeded_paper": (checked & (norm > env_paper * (1 + 1e-9))).any(axis=1),
        "exceeded_corrected": (checked & (norm > env_corr * (1 + 1e-9))).any(axis=1),
    }


def double_flip_extra(gamma, delta) -> np.ndarray:
    """K = max(0, ⌈log_{1/δ}(1/γ)⌉ - 1): prompts double flips cost the robust law's bound."""
    gamma, delta = _f(gamma), _f(delta)
    ratio = np.log(gamma) / np.log(delta)
    return np.maximum(np.ceil(ratio * (1 - _FIT_SLACK)) - 1, 0.0)


def robust_approach(error0, eta0, gamma, eta_max) -> tuple[np.ndarray, np.ndarray]:
    """(D', L0): prompts before the robust law's first flip, its steps growing by 1/γ from η0 up
    to η_max, and the last of those steps (D' = D and L0 = η0 when η_max = η0)."""
    e0, eta0, gamma = np.abs(_f(error0)), _f(eta0), _f(gamma)
    eta_max = np.maximum(_f(eta_max), eta0)
    r = 1.0 / gamma
    with np.errstate(divide="ignore", invalid="ignore"):
        k_cap = np.where(eta_max > eta0, np.ceil(np.log(eta_max / eta0) / np.log(r) - _FIT_SLACK), 0.0)
        grown = eta0 * (r**k_cap - 1) / (r - 1)  # covered by the steps before the cap
        j = np.ceil(np.log1p(e0 * (r - 1) / eta0) / np.log(r))
    in_growth = (k_cap > 0) & (grown >= e0)
    d = np.where(in_growth, np.maximum(j, 1.0), k_cap + np.ceil(np.maximum(e0 - grown, 0.0) / eta_max))
    last = np.where(in_growth, eta0 * r ** (np.maximum(j, 1.0) - 1), np.where(k_cap > 0, eta_max, eta0))
    return np.where(e0 > 0, d, 0.0), last


def robust_component_bound(error0, eta0, width, gamma, delta=0.5, eta_max=None) -> np.ndarray:
    """Theorem R1 per component: τ_i ≤ D'_i + m_i C_i + K_i."""
    d, last = robust_approach(error0, eta0, gamma, eta0 if eta_max is None else eta_max)
    return d + flips_to_fit(last, width, gamma) * flip_interval(gamma) + double_flip_extra(gamma, delta)


def robust_bound(error0, eta0, width, gamma, one_hot: bool, delta=0.5, eta_max=None) -> np.ndarray:
    """Theorem R1: Σ_i τ_i for one-hot markers, else max_i."""
    per = robust_component_bound(error0, eta0, width, gamma, delta, eta_max)
    return per.sum(axis=-1) if one_hot else per.max(axis=-1)
