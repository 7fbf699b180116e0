"""How fast sweeps run: simulated users per minute without a plant, closed-loop runs per minute.

    python benchmarks/bench_sweep.py                 # everything (Ray if it is installed)
    python benchmarks/bench_sweep.py --users 20000 --no-ray --no-profile

Updater-only runs use the perfect extractor (the vectorised engine); the same users through the
plugin classes one by one are timed for comparison. Closed-loop runs are experiment A with a
distance-preference user, with 1 and 2 local worker processes and with Ray on 2 workers; one run
is profiled to show where its time goes.
"""

from __future__ import annotations

import argparse
import cProfile
import importlib.util
import io
import json
import os
import pstats
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"
os.environ.setdefault("OMP_NUM_THREADS", "1")

THEORY = """
name: bench_users
seed: 1
parameters: [vase, toy]
user: {{type: tolerance, choose: first}}
theta0: {{uniform: [-10, 10]}}
theta_star: {{uniform: [-10, 10]}}
epsilon: {{loguniform: [0.001, 1.0]}}
eta0: {{loguniform: [0.1, 10.0]}}
gamma: {{uniform: [0.1, 0.9], shared: true}}
max_rounds: 3000
draws: {draws}
{engine}
"""

LOOP = """
name: bench_loop
seed: 2
kind: closed_loop
experiment: {experiment}
max_trials: 8
user:
  type: distance_preference
  templates: {templates}
  preferences: {{vase: {{at_least: 1.5}}, toy: {{at_most: 1.2}}}}
theta0: {{loguniform: [0.05, 1.0]}}
draws: {draws}
"""


def timed(label: str, fn):
    start = time.perf_counter()
    value = fn()
    seconds = time.perf_counter() - start
    print(f"  {label}: {seconds:.2f} s", flush=True)
    return value, seconds


def bench_users(tmp: Path, users: int, per_user: int) -> dict:
    from chatmpc_core.sweep import load_sweep, run_sweep, run_task, tasks_for

    print(f"updater-only, perfect extractor, tolerance users (first out of tolerance), {users} users")
    out = {}
    path = tmp / "users.yaml"
    path.write_text(THEORY.format(draws=users, engine=""))
    sweep, t_load = timed("expand the sweep", lambda: load_sweep(path))
    tasks = tasks_for(sweep, sweep.runs)
    rows, t_sim = timed("simulate in this process (vectorised engine only)",
                        lambda: [r for t in tasks for r in run_task(t)])
    out["engine_users_per_minute_1_core"] = round(users / t_sim * 60)
    for workers in (1, 2):
        _, t = timed(f"run_sweep end to end, {workers} worker(s), rows written, no plots",
                     lambda: run_sweep(path, tmp / f"users_w{workers}", workers=workers, plots=False))
        out[f"sweep_users_per_minute_{workers}_workers"] = round(users / t * 60)
    slow = tmp / "users_plugins.yaml"
    slow.write_text(THEORY.format(draws=per_user, engine="engine: plugins"))
    sweep = load_sweep(slow)
    _, t = timed(f"the same users one by one through the plugin classes ({per_user} users)",
                 lambda: [r for task in tasks_for(sweep, sweep.runs) for r in run_task(task)])
    out["plugins_users_per_minute_1_core"] = round(per_user / t * 60)
    out["mean_prompts"] = round(sum(r.prompts for r in rows) / len(rows), 2)
    return out


def bench_loop(tmp: Path, runs: int, ray: bool) -> dict:
    from chatmpc_core.sweep import run_sweep

    print(f"closed loop, experiment A, distance-preference user, {runs} runs (≤ 8 trials each)")
    path = tmp / "loop.yaml"
    path.write_text(LOOP.format(
        experiment=CONFIGS / "navigation_env_a.yaml",
        templates=CONFIGS / "users" / "navigation_templates.yaml", draws=runs,
    ))
    out = {}
    configs = [("local", 1), ("local", 2)] + ([("ray", 2)] if ray else [])
    reference = None
    for executor, workers in configs:
        start = time.perf_counter()
        marks: list[tuple[float, int]] = []
        outcome, t = timed(f"{executor}, {workers} worker(s), start-up included", lambda: run_sweep(
            path, tmp / f"loop_{executor}{workers}", executor=executor, workers=workers, plots=False,
            progress=lambda done, total: marks.append((time.perf_counter() - start, done))))
        rows = {r["key"]: r for r in outcome.rows}
        reference = reference or rows
        # Once every worker has built and compiled its controller: rows per minute from then on.
        warm = [m for m in marks if m[1] > workers]
        steady = (warm[-1][1] - warm[0][1]) / (warm[-1][0] - warm[0][0]) * 60 if len(warm) > 1 else None
        print(f"    first row after {marks[0][0]:.1f} s; then {steady:.0f} runs per minute" if steady else "")
        out[f"{executor}_{workers}_runs_per_minute"] = round(runs / t * 60, 1)
        out[f"{executor}_{workers}_runs_per_minute_warm"] = round(steady, 1) if steady else None
        out[f"{executor}_{workers}_first_row_s"] = round(marks[0][0], 2)
        out[f"{executor}_{workers}_same_rows"] = rows == reference
    trials = [r["trials"] for r in reference.values()]
    out["mean_trials_per_run"] = round(sum(trials) / len(trials), 2)
    out["mean_prompts_per_run"] = round(sum(r["prompts"] for r in reference.values()) / len(trials), 2)
    return out


def profile_loop(tmp: Path) -> dict:
    """One closed-loop run in this process, after the worker's one-off build and compile."""
    from chatmpc_core import sweep as sw
    from chatmpc_core.sweep.closed_loop import base_experiment
    from chatmpc_core.sweep.components import CACHE

    print("profile of one closed-loop run")
    path = tmp / "profile.yaml"
    path.write_text(LOOP.format(
        experiment=CONFIGS / "navigation_env_a.yaml",
        templates=CONFIGS / "users" / "navigation_templates.yaml", draws=2,
    ))
    swp = sw.load_sweep(path)
    CACHE.experiments.clear()  # measure the worker's one-off build and compile too
    first, second = swp.runs[:2]
    base = str(swp.base_dir)
    _, t_build = timed("build the experiment and compile the controller (once per worker)",
                       lambda: base_experiment((swp.base_dir / first.inputs.experiment).resolve(), [],
                                               first.inputs.max_trials))
    profiler = cProfile.Profile()
    start = time.perf_counter()
    profiler.enable()
    row = sw.run_task(sw.Task("closed_loop", base, [second]))[0].as_dict()
    profiler.disable()
    t_run = time.perf_counter() - start
    steps = sum(t["steps"] for t in row["per_trial"])
    stats = pstats.Stats(profiler)
    total = stats.total_tt

    def share(*names):
        return sum(v[3] for k, v in stats.stats.items() if any(n in f"{k[0]}:{k[2]}" for n in names))

    parts = {
        "controller act (whole step)": share("cbf_mpc.py:act"),
        "clarabel solve": share("'solve' of 'clarabel", "DefaultSolver"),
        "QP data update (affine map, solver.update)": share("cbf_mpc.py:_data"),
        "interpreter (regex extractor, updater)": share("interpreter.py:interpret"),
        "user (observe, before_trial)": share("simulated.py:observe", "simulated.py:before_trial"),
        "runtime bookkeeping (_account_*)": share("runtime.py:_account_sample", "runtime.py:_account_path"),
    }
    text = io.StringIO()
    pstats.Stats(profiler, stream=text).sort_stats("tottime").print_stats(12)
    print(f"  one run: {row['trials']} trials, {steps} control steps, {t_run * 1e3:.0f} ms "
          f"({t_run / max(steps, 1) * 1e3:.2f} ms per step)")
    for name, seconds in parts.items():
        print(f"    {name:<45} {seconds * 1e3:7.1f} ms  {seconds / total:6.1%}")
    return {
        "build_and_compile_s": round(t_build, 2),
        "run_ms": round(t_run * 1e3, 1),
        "steps": steps,
        "ms_per_step": round(t_run / max(steps, 1) * 1e3, 3),
        "shares": {k: round(v / total, 3) for k, v in parts.items()},
        "top_tottime": text.getvalue().splitlines()[-20:],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--users", type=int, default=100_000, help="simulated users, updater only")
    parser.add_argument("--per-user", type=int, default=2_000, help="users through the plugin classes")
    parser.add_argument("--loop-runs", type=int, default=48, help="closed-loop runs")
    parser.add_argument("--no-ray", action="store_true", help="skip the Ray executor")
    parser.add_argument("--no-profile", action="store_true", help="skip the profile of one run")
    parser.add_argument("--json", type=Path, help="also write the numbers to this file")
    args = parser.parse_args()
    ray = not args.no_ray
    if ray and importlib.util.find_spec("ray") is None:
        print("Ray is not installed: skipping it (pip install ray)")
        ray = False
    print(f"{os.cpu_count()} CPUs, Python {sys.version.split()[0]}, load average {os.getloadavg()[0]:.1f}")
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        results["updater_only"] = bench_users(tmp, args.users, args.per_user)
        results["closed_loop"] = bench_loop(tmp, args.loop_runs, ray)
        if not args.no_profile:
            results["profile"] = profile_loop(tmp)
    results["load_average_after"] = round(os.getloadavg()[0], 2)
    print(json.dumps({k: v for k, v in results.items() if k != "profile"}, indent=2))
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
