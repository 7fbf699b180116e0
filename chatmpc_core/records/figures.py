"""Figures like the paper's: each trial's path with obstacles to scale; θ over prompts."""

from __future__ import annotations

from pathlib import Path


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _folder(out_dir: Path):
    from chatmpc_core.records.writer import SafeFolder

    return SafeFolder(out_dir)


def _save(fig, path: Path) -> None:
    """Save as PNG inside the record's folder, never through a link planted there."""
    folder = _folder(path.parent.parent)
    try:
        with folder.open(f"{path.parent.name}/{path.name}", "wb") as f:
            fig.savefig(f, format="png", dpi=130)
    finally:
        folder.close()


def draw_all(out_dir: Path, summary: dict, trials, environment, invert_y: bool = False) -> list[Path]:
    """Write ``figures/trajectories.png`` and ``figures/theta.png``; return their paths."""
    try:
        plt = _pyplot()
    except ImportError:
        import importlib.util

        if importlib.util.find_spec("matplotlib") is not None:
            # Installed but failing to import (e.g. an interrupt swallowed half-way through its
            # import): an error, so that the record is not called complete without its figures.
            raise
        return []
    fig_dir = Path(out_dir) / "figures"
    folder = _folder(Path(out_dir))
    try:
        folder.mkdir("figures")
    finally:
        folder.close()
    return [trajectories(plt, fig_dir, trials, environment, invert_y), theta(plt, fig_dir, summary)]


def trajectories(plt, fig_dir: Path, trials, environment, invert_y: bool = False) -> Path:
    fig, ax = plt.subplots(figsize=(6, 6.8))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    drawn_virtual = set()
    for o in environment.obstacles:
        style = dict(fill=True, alpha=0.35) if o.recognized else dict(fill=False, ls="--", lw=1.5)
        ax.add_patch(plt.Circle(o.center, o.radius, color="0.3", **style))
        ax.annotate(o.name, o.center, ha="center", va="center", fontsize=8)
    for i, t in enumerate(trials):
        if not t.positions:
            continue
        c = colors[i % len(colors)]
        p = [tuple(q) for q in t.positions]
        xs, ys = zip(*p)
        said = [*t.prompts, *t.prompts_during]
        label = f"trial {t.index}" + (f": {said[-1]}" if said else "")
        ax.plot(xs, ys, "-", color=c, lw=1.6, label=label[:60])
        ax.plot(xs[0], ys[0], "o", color=c, ms=4)
        for o in t.controller_obstacles:
            key = (o["name"], tuple(o["center"]), o["radius"])
            if any(o["name"] == e.name for e in environment.obstacles) or key in drawn_virtual:
                continue
            drawn_virtual.add(key)
            ax.add_patch(plt.Circle(o["center"], o["radius"], color=c, fill=False, ls=":", lw=1.5))
    goal = environment.goal
    ax.add_patch(plt.Circle(goal, environment.goal_tolerance, color="green", alpha=0.5))
    ax.plot(*goal, "*", color="green", ms=12, label="goal")
    ax.set_aspect("equal", adjustable="datalim")
    if invert_y:
        ax.invert_yaxis()
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=2, frameon=False)
    ax.set_title("Trajectories")
    path = fig_dir / "trajectories.png"
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return path


def theta(plt, fig_dir: Path, summary: dict) -> Path:
    history = summary.get("theta_history") or []
    fig, ax = plt.subplots(figsize=(6, 3.2))
    for spec in summary.get("parameters", []):
        name = spec["name"]
        values = [h[name] for h in history]
        line, = ax.step(range(len(values)), values, where="post", marker="o", label=f"θ_{name}")
        for bound in (spec["lower"], spec["upper"]):
            if bound is not None and abs(bound) < 1e300:
                ax.axhline(bound, color=line.get_color(), ls=":", lw=0.8)
    ax.set_xlabel("change τ")
    ax.set_ylabel("θ")
    ax.set_title("Parameters over prompts")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    path = fig_dir / "theta.png"
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return path
