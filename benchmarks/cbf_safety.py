"""How often CBF-MPC enters an obstacle, over horizons and environments, with and without rescue.

Runs the navigation experiments (regex extractor, the paper's prompts) for every horizon in
``--horizons`` in environments A and B, once with ``controller.rescue=true`` (the default) and
once with the bare controller, and prints per setting: trials that entered an obstacle (at the
samples or along the path between them), the deepest entry, and the fallbacks used.

With ``--solvers`` it runs every setting once per QP solver and also prints, for every solver
after the first, the largest distance between its positions and the first solver's (same step,
every trial) and whether each trial's outcome (goal reached, obstacle entered, steps) is the same.

    python benchmarks/cbf_safety.py                  # horizons 2..20
    python benchmarks/cbf_safety.py --horizons 4 6 8 --json
    python benchmarks/cbf_safety.py --solvers clarabel daqp osqp
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = {"A": ROOT / "configs/navigation_env_a_regex.yaml", "B": ROOT / "configs/navigation_env_b_regex.yaml"}


def run_one(config: Path, horizon: int, rescue: bool, out: Path, theta0: float | None, solver: str | None = None) -> dict:
    extra = ["--set", f"controller.theta0={theta0}", "--set", "user.prompts=[]"] if theta0 else []
    if solver:
        extra += ["--set", f"controller.solver={solver}"]
    cmd = [
        sys.executable, "-m", "chatmpc_core.cli.app", "run", str(config), "-q", "--out", str(out),
        "--set", f"controller.horizon={horizon}", "--set", f"controller.rescue={str(rescue).lower()}",
        "--set", "output.figures=false", *extra,
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    done = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if done.returncode != 0:
        return {"error": done.stderr.strip().splitlines()[-1:]}
    summary = json.loads((out / "summary.json").read_text())
    fallbacks: Counter = Counter()
    for line in (out / "events.jsonl").read_text().splitlines():
        event = json.loads(line)
        if event.get("event") == "solver_fallback":
            fallbacks[event["fallback"]] += 1
    trials = summary["trials"]
    entries = [min(t["min_clearance"].values()) for t in trials if t["min_clearance"]]
    positions = []
    for path in sorted((out / "trajectories").glob("trial_*.csv")):
        with path.open() as f:
            positions.append([(float(r["px"]), float(r["py"])) for r in csv.DictReader(f)])
    return {
        "positions": positions,
        "outcomes": [(t["reached_goal"], t["collided"]) for t in trials],
        "trials": len(trials),
        "entered": sum(1 for t in trials if t["collided"]),
        "deepest_entry_m": round(max(0.0, -min(entries)), 4) if entries else 0.0,
        "reached_goal": sum(1 for t in trials if t["reached_goal"]),
        "fallbacks": dict(fallbacks),
    }


def compare(reference: dict, other: dict) -> dict:
    """Largest position difference (m) at the same step, and whether every trial ended alike."""
    diff = 0.0
    same_steps = len(reference["positions"]) == len(other["positions"])
    for a, b in zip(reference["positions"], other["positions"]):
        same_steps &= len(a) == len(b)
        for (ax, ay), (bx, by) in zip(a, b):
            diff = max(diff, ((ax - bx) ** 2 + (ay - by) ** 2) ** 0.5)
    same = same_steps and reference["outcomes"] == other["outcomes"]
    return {"vs": reference["solver"], "max_position_difference_m": diff, "same_outcome": same}


def describe(r: dict, theta0) -> str:
    setting = "paper prompts" if theta0 is None else f"θ0={theta0}"
    solver = "" if r["solver"] == "default" else f" {r['solver']}"
    line = (f"{setting} env {r['env']} H={r['horizon']:2d} rescue={'on ' if r['rescue'] else 'off'}{solver}: "
            f"entered {r.get('entered', '?')}/{r.get('trials', '?')} trials, "
            f"deepest {r.get('deepest_entry_m', '?')} m, goal "
            f"{r.get('reached_goal', '?')}, fallbacks {r.get('fallbacks', r.get('error'))}")
    if "vs" in r:
        line += (f"; vs {r['vs']}: positions within {r['max_position_difference_m']:.1e} m, "
                 f"{'same' if r['same_outcome'] else 'DIFFERENT'} outcome")
    return line


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--horizons", type=int, nargs="+", default=list(range(2, 21)))
    parser.add_argument(
        "--theta0", type=float, nargs="*", default=[],
        help="Also run with θ0 = this for every obstacle and no prompts (e.g. 1.0, the bound).",
    )
    parser.add_argument(
        "--solvers", nargs="+", default=[None], choices=["daqp", "osqp", "clarabel"],
        help="Run every setting with each of these QP solvers and compare them with the first.",
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for theta0 in (None, *args.theta0):
            for env, config in CONFIGS.items():
                for horizon in args.horizons:
                    for rescue in (True, False):
                        first = None
                        for solver in args.solvers:
                            out = Path(tmp) / f"{env}-{horizon}-{rescue}-{theta0}-{solver}"
                            r = {"env": env, "horizon": horizon, "rescue": rescue, "theta0": theta0,
                                 "solver": solver or "default", **run_one(config, horizon, rescue, out, theta0, solver)}
                            first = first or r
                            if r is not first and "positions" in r and "positions" in first:
                                r.update(compare(first, r))
                            rows.append(r)
                            if not args.json:
                                print(describe(r, theta0), flush=True)
    for r in rows:
        r.pop("positions", None)
    if args.json:
        print(json.dumps(rows, indent=1))
        return
    for rescue in (True, False):
        mine = [r for r in rows if r["rescue"] == rescue and "entered" in r and r["solver"] == rows[0]["solver"]]
        print(f"rescue {'on' if rescue else 'off'}: "
              f"{sum(r['entered'] for r in mine)} of {sum(r['trials'] for r in mine)} trials entered "
              f"an obstacle over {len(mine)} settings")
    for solver in args.solvers[1:]:
        mine = [r for r in rows if r["solver"] == solver and "vs" in r]
        if mine:
            print(f"{solver} vs {args.solvers[0]}: positions within "
                  f"{max(r['max_position_difference_m'] for r in mine):.1e} m over {len(mine)} settings; "
                  f"{sum(not r['same_outcome'] for r in mine)} with a different outcome")


if __name__ == "__main__":
    main()
