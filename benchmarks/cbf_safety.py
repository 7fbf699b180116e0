"""How often CBF-MPC enters an obstacle, over horizons and environments, with and without rescue.

Runs the navigation experiments (regex extractor, the paper's prompts) for every horizon in
``--horizons`` in environments A and B, once with ``controller.rescue=true`` (the default) and
once with the bare controller, and prints per setting: trials that entered an obstacle (at the
samples or along the path between them), the deepest entry, and the fallbacks used.

    python benchmarks/cbf_safety.py                  # horizons 2..20
    python benchmarks/cbf_safety.py --horizons 4 6 8 --json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = {"A": ROOT / "configs/navigation_env_a_regex.yaml", "B": ROOT / "configs/navigation_env_b_regex.yaml"}


def run_one(config: Path, horizon: int, rescue: bool, out: Path, theta0: float | None) -> dict:
    extra = ["--set", f"controller.theta0={theta0}", "--set", "user.prompts=[]"] if theta0 else []
    cmd = [
        sys.executable, "-m", "chatmpc_core.cli", "run", str(config), "-q", "--out", str(out),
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
    return {
        "trials": len(trials),
        "entered": sum(1 for t in trials if t["collided"]),
        "deepest_entry_m": round(max(0.0, -min(entries)), 4) if entries else 0.0,
        "reached_goal": sum(1 for t in trials if t["reached_goal"]),
        "fallbacks": dict(fallbacks),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--horizons", type=int, nargs="+", default=list(range(2, 21)))
    parser.add_argument(
        "--theta0", type=float, nargs="*", default=[],
        help="Also run with θ0 = this for every obstacle and no prompts (e.g. 1.0, the bound).",
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for theta0 in (None, *args.theta0):
            for env, config in CONFIGS.items():
                for horizon in args.horizons:
                    for rescue in (True, False):
                        out = Path(tmp) / f"{env}-{horizon}-{rescue}-{theta0}"
                        rows.append({"env": env, "horizon": horizon, "rescue": rescue, "theta0": theta0,
                                     **run_one(config, horizon, rescue, out, theta0)})
                        if not args.json:
                            r = rows[-1]
                            setting = "paper prompts" if theta0 is None else f"θ0={theta0}"
                            print(f"{setting} env {env} H={horizon:2d} rescue={'on ' if rescue else 'off'}: "
                                  f"entered {r.get('entered', '?')}/{r.get('trials', '?')} trials, "
                                  f"deepest {r.get('deepest_entry_m', '?')} m, goal "
                                  f"{r.get('reached_goal', '?')}, fallbacks {r.get('fallbacks', r.get('error'))}",
                                  flush=True)
    if args.json:
        print(json.dumps(rows, indent=1))
        return
    for rescue in (True, False):
        mine = [r for r in rows if r["rescue"] == rescue and "entered" in r]
        print(f"rescue {'on' if rescue else 'off'}: "
              f"{sum(r['entered'] for r in mine)} of {sum(r['trials'] for r in mine)} trials entered "
              f"an obstacle over {len(mine)} settings")


if __name__ == "__main__":
    main()
