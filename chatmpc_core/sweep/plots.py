"""Figures of a sweep's rows: prompts against the bounds, Theorem 1's envelope, the closed loop."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from chatmpc_core.language import theory
def _label(cell: tuple[str, str], width: int = 30) -> str:
    """A block and its grid values, without the axis names, wrapped for a plot."""
    import re
    import textwrap

    values = re.sub(r"(^|, )[\w.]+=", r"\1", cell[1])
    return "\n".join(textwrap.wrap(" ".join(filter(None, (cell[0], values))), width))


def plot_summary(rows: list[dict], out: Path) -> list[str]:
    """Prompts against the bounds, the Theorem 1 envelope, the closed loop: PNGs in ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    tol = [r for r in rows if r.get("bound_corrected") is not None and r.get("bound_paper") is not None
           and r["converged"]]
    if tol:
        by_cell: dict[tuple, list[dict]] = {}
        for r in tol:
            by_cell.setdefault((r["inputs"]["block"], r["inputs"]["cell"]), []).append(r)
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
        for ax, bound, title in ((axes[0], "bound_paper", "Theorem 2 as printed (log base 1/γ)"),
                                 (axes[1], "bound_corrected", "corrected: approach D, Σ for one-hot")):
            top = 1
            for cell, sel in by_cell.items():
                sel = sel[:3000]  # enough to see the cloud; the summary counts every run
                xy = np.array([(r[bound], r["prompts"]) for r in sel], dtype=float)
                top = max(top, xy.max())
                ax.scatter(xy[:, 0], xy[:, 1], s=3, alpha=0.3, label=_label(cell, 60))
            ax.plot([0, top], [0, top], "k--", lw=1, label="prompts = bound")
            ax.set_xlabel("bound (prompts)")
            ax.set_ylabel("prompts to converge")
            ax.set_title(title)
        axes[1].legend(fontsize=6, markerscale=3)
        fig.tight_layout()
        fig.savefig(out / "prompts_vs_bounds.png", dpi=120)
        plt.close(fig)
        files.append("prompts_vs_bounds.png")
    traced = [r for r in rows if r.get("errors") and r.get("envelope")]
    if traced:
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
        ax = axes[0]
        for i, r in enumerate(traced[:6]):
            gamma = np.array(list(r["inputs"]["gamma"].values()))
            tau = np.arange(len(r["errors"]))
            env = r["envelope"]["alpha_corrected"] * theory.rate(gamma).max() ** tau
            line, = ax.semilogy(tau, np.maximum(r["errors"], 1e-300), lw=1.2)
            ax.semilogy(tau, env, "--", color=line.get_color(), lw=0.8)
            ax.semilogy(tau, r["envelope"]["alpha_paper"] * theory.rate(gamma).max() ** tau, ":",
                        color=line.get_color(), lw=0.8)
        ax.set_ylim(1e-12, 10 * max(max(r["errors"]) for r in traced[:6]))
        ax.set_xlabel("prompt τ")
        ax.set_ylabel("‖θ(τ) − θ*‖")
        ax.set_title("gradient oracle: error, corrected α γ^{τ/C} (--), proof's α (:)")
        ax = axes[1]
        env = [r["envelope"] for r in rows if r.get("envelope")]
        fit_c = [e["alpha_fit"] / e["alpha_corrected"] for e in env if e["alpha_corrected"] > 0 and e["alpha_fit"] > 0]
        fit_p = [e["alpha_fit"] / e["alpha_paper"] for e in env if e["alpha_paper"] > 0 and e["alpha_fit"] > 0]
        both = np.clip(np.array(fit_c + fit_p), 1e-8, 1e12)
        bins = np.logspace(np.log10(both.min()), np.log10(both.max()) + 1e-9, 60)
        ax.hist(np.clip(fit_c, 1e-8, 1e12), bins=bins, alpha=0.6, label="α_fit / corrected α")
        ax.hist(np.clip(fit_p, 1e-8, 1e12), bins=bins, alpha=0.6, label="α_fit / proof's α (clipped at 1e12)")
        ax.axvline(1.0, color="k", lw=1)
        ax.set_xscale("log")
        ax.set_xlabel("smallest α that fits / α  (> 1: the envelope is exceeded)")
        ax.set_ylabel("runs")
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out / "theorem1_envelope.png", dpi=120)
        plt.close(fig)
        files.append("theorem1_envelope.png")
    loop = [r for r in rows if r["inputs"]["kind"] == "closed_loop"]
    if loop:
        cells = sorted({(r["inputs"]["block"], r["inputs"]["cell"]) for r in loop})
        fig, ax = plt.subplots(figsize=(max(6, 1.6 * len(cells) + 2), 5))
        data = [[r["prompts"] for r in loop if (r["inputs"]["block"], r["inputs"]["cell"]) == c and r["converged"]]
                for c in cells]
        sat = [np.mean([bool(r["converged"]) for r in loop if (r["inputs"]["block"], r["inputs"]["cell"]) == c]) for c in cells]
        ax.boxplot([d if d else [np.nan] for d in data])
        ax.set_xticks(range(1, len(cells) + 1),
                      [f"{_label(c, 24)}\n{s:.0%} satisfied" for c, s in zip(cells, sat)], fontsize=7)
        ax.set_ylabel("prompts until satisfied")
        ax.set_title("closed loop: user, extractor, updater, controller and plant")
        fig.tight_layout()
        fig.savefig(out / "closed_loop.png", dpi=120)
        plt.close(fig)
        files.append("closed_loop.png")
    return files
