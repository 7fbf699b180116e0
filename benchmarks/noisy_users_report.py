"""The tables of docs/theory.md, "The robust law", from a run of configs/sweeps/noisy_users.yaml.

    chatmpc sweep configs/sweeps/noisy_users.yaml --out runs/sweeps/noisy_users
    python benchmarks/noisy_users_report.py runs/sweeps/noisy_users

Per law, wrong-prompt and missing-prompt rate: how many users converge, their mean prompts (and
that over the same law's noiseless mean and over the paper's law's), how often the law's own
noiseless bound (Theorem 2 for the paper's law, R1 for the robust law) is exceeded, and how many
users stay within B/(1 − 2p) (Theorem R2's count when every wrong prompt costs two prompts). Then the closed-loop
coupled case of environment A. Exits 1 when a row it reads is missing from the folder.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from collections import defaultdict
from pathlib import Path


def load(folder: Path) -> list[dict]:
    path = folder / "results.jsonl"
    if not path.exists():
        raise SystemExit(f"{path} not found: run chatmpc sweep configs/sweeps/noisy_users.yaml --out {folder}")
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def updater_cells(rows: list[dict], block: str) -> dict[tuple, list[dict]]:
    cells: dict[tuple, list[dict]] = defaultdict(list)
    for r in rows:
        i = r["inputs"]
        if i["block"] == block:
            u = i["user"]
            cells[(i["updater"].get("law", "paper"), u.get("p_wrong", 0.0), u.get("p_missing", 0.0))].append(r)
    return cells


def updater_table(rows: list[dict], block: str) -> list[str]:
    cells = updater_cells(rows, block)
    noiseless = {}
    for (law, p, miss), runs in cells.items():
        if p == 0:
            noiseless[(law, miss)] = statistics.fmean(r["prompts"] for r in runs if r["converged"])
    out = ["| law | p_wrong | p_missing | users | converged | mean prompts (converged) | × noiseless | × paper's noiseless | noiseless bound exceeded | within B/(1−2p) |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for (law, p, miss), runs in sorted(cells.items()):
        done = [r for r in runs if r["converged"]]
        mean = statistics.fmean(r["prompts"] for r in done) if done else float("nan")
        bounded = [r for r in runs if r["bound_corrected"] is not None]
        exceeded = sum(r["prompts"] > r["bound_corrected"] or not r["converged"] for r in bounded)
        within = sum(r["converged"] and r["prompts"] <= r["bound_corrected"] / (1 - 2 * p) for r in bounded) if p < 1 / 2 else 0
        ratio = mean / noiseless[(law, miss)] if (law, miss) in noiseless else float("nan")
        paper = mean / noiseless[("paper", miss)] if ("paper", miss) in noiseless else float("nan")
        out.append(f"| {law} | {p:.0%} | {miss:.0%} | {len(runs)} | {len(done) / len(runs):.1%} | {mean:.1f} | "
                   f"{ratio:.2f} | {paper:.2f} | {exceeded / max(len(bounded), 1):.1%} | {within / max(len(bounded), 1):.1%} |")
    return out


def loop_table(rows: list[dict]) -> list[str]:
    cells: dict[str, list[dict]] = defaultdict(list)
    for r in rows:
        if r["inputs"]["block"] == "coupled":
            cells[r["inputs"]["cell"]].append(r)
    out = ["| cell | runs | satisfied | trials (mean) | prompts (mean) | collided |", "|---|---|---|---|---|---|"]
    for cell, runs in sorted(cells.items()):
        ok = sum(bool(r["converged"]) for r in runs)
        out.append(f"| {cell} | {len(runs)} | {ok / len(runs):.1%} | {statistics.fmean(r['trials'] for r in runs):.1f} | "
                   f"{statistics.fmean(r['prompts'] for r in runs):.1f} | {sum(r['collided'] for r in runs)} |")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, help="the sweep's output folder")
    args = parser.parse_args(argv)
    rows = load(args.folder)
    blocks = {r["inputs"]["block"] for r in rows}
    missing = {"noisy", "laws", "navigation", "coupled"} - blocks
    for block, title in (("noisy", "theory.yaml's noisy block, recomputed"), ("laws", "both laws"),
                         ("navigation", "experiment A's updater")):
        if block in blocks:
            print(f"\n### {title} ({block})\n")
            print("\n".join(updater_table(rows, block)))
    if "coupled" in blocks:
        print("\n### closed loop, environment A, vase ≥ 2.0 m and toy ≥ 1.0 m (coupled)\n")
        print("\n".join(loop_table(rows)))
    if missing:
        print(f"\nmissing blocks: {', '.join(sorted(missing))}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
