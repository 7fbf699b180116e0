"""Results: rows appended as they come, resumed by key, summarised per block and grid cell."""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from chatmpc_core.api.errors import ConfigError
from chatmpc_core.sweep.executors import execute, tasks_for
from chatmpc_core.sweep.plan import Sweep, load_sweep

RESULTS, SUMMARY = "results.jsonl", "summary.json"


def read_results(path: Path) -> dict[str, dict]:
    """Rows by key; a torn last line (an interrupted write) is cut off the file."""
    if not path.exists():
        return {}
    data = path.read_bytes()
    rows: dict[str, dict] = {}
    good = 0
    offset = 0
    for line in data.splitlines(keepends=True):
        offset += len(line)
        try:
            row = json.loads(line) if line.endswith(b"\n") else None
        except json.JSONDecodeError:
            row = None
        if not isinstance(row, dict) or "key" not in row:
            break
        rows.setdefault(row["key"], row)
        good = offset
    if good < len(data):
        with open(path, "r+b") as f:
            f.truncate(good)
    return rows


@dataclass
class SweepOutcome:
    out: Path
    total: int
    done_before: int
    ran: int
    summary: dict
    rows: list[dict] = field(default_factory=list)


def run_sweep(
    path: str | Path,
    out: str | Path | None = None,
    executor: str = "local",
    workers: int = 1,
    address: str | None = None,
    stop_after: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    plots: bool = True,
    chunk: int | None = None,
) -> SweepOutcome:
    """Run the runs of a sweep not yet in ``OUT/results.jsonl``, then summarise all of them.

    ``stop_after``: stop once that many new rows are written (an interruption, for tests)."""
    if executor not in ("local", "ray"):
        raise ConfigError(f"unknown executor {executor!r}; use local or ray")
    if address and executor != "ray":
        raise ConfigError("--address is for --executor ray")
    sweep = load_sweep(path)
    out = Path(out) if out is not None else Path("runs") / "sweeps" / sweep.name
    out.mkdir(parents=True, exist_ok=True)
    results_path = out / RESULTS
    done = read_results(results_path)
    wanted = {r.key for r in sweep.runs}
    todo = [r for r in sweep.runs if r.key not in done]
    inputs = {r.key: r.inputs for r in todo}
    done_before = len(wanted & set(done))
    total = len(sweep.runs)
    ran = 0
    start = time.perf_counter()
    if todo:
        # Local workers and Ray actors on this machine end with this process.
        tasks = tasks_for(sweep, todo, chunk, parent=os.getpid() if workers > 1 or executor == "ray" else None)
        with open(results_path, "a", encoding="utf-8") as f:
            stream = execute(tasks, executor, workers, address)
            try:
                for rows in stream:
                    if stop_after is not None:
                        rows = rows[: max(0, stop_after - ran)]
                    f.write("".join(line + "\n" for line, _ in rows))
                    f.flush()
                    for _, row in rows:
                        row["inputs"] = inputs[row["key"]].as_dict()
                        done[row["key"]] = row
                    ran += len(rows)
                    if progress:
                        progress(done_before + ran, total)
                    if stop_after is not None and ran >= stop_after:
                        break
            finally:
                stream.close()
    rows = [done[r.key] for r in sweep.runs if r.key in done]
    summary = summarise(sweep, rows)
    summary["wall_s"] = round(time.perf_counter() - start, 3)
    summary["executor"] = {"kind": executor, "workers": workers, "address": address}
    if plots and rows:
        from chatmpc_core.sweep.plots import plot_summary

        summary["figures"] = plot_summary(rows, out)
    write_summary(out / SUMMARY, summary)
    return SweepOutcome(out, total, done_before, ran, summary, rows)


def write_summary(path: Path, summary: dict) -> None:
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def _stats(values: list[float]) -> dict | None:
    if not values:
        return None
    a = np.asarray(values, dtype=float)
    return {"mean": round(float(a.mean()), 3), "median": float(np.median(a)),
            "p90": float(np.percentile(a, 90)), "max": float(a.max())}


def _exceeded(row: dict, bound: str) -> bool | None:
    """Whether the prompts needed exceed a bound; None when a capped run leaves it open."""
    b = row.get(bound)
    if b is None:
        return None
    if row["converged"]:
        return row["prompts"] > b
    return True if row["prompts_total"] >= b else None


def summarise(sweep: Sweep, rows: list[dict]) -> dict:
    """Per block and grid cell: convergence, prompts, and how often each bound is exceeded."""
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        groups.setdefault((row["inputs"]["block"], row["inputs"]["cell"]), []).append(row)
    out = []
    for (block, cell), members in groups.items():
        first = members[0]["inputs"]
        g: dict[str, Any] = {
            "block": block, "cell": cell, "kind": first["kind"], "runs": len(members),
            "user": first["user"], "updater": first["updater"],
            "extractor": first["extractor"] if first["extractor"] == "perfect" else first["extractor"].get("type"),
            "converged": round(sum(bool(r["converged"]) for r in members) / len(members), 6),
            "never_converged": sum(not r["converged"] for r in members),
            "prompts": _stats([r["prompts"] for r in members if r["converged"]]),
            "misunderstood": sum(r["misunderstood"] for r in members),
            "sentences": sum(r["sentences"] for r in members),
        }
        if any(r.get("bound_corrected") is not None for r in members):
            for bound in ("bound_paper_base_gamma", "bound_paper", "bound_corrected"):
                flags = [_exceeded(r, bound) for r in members]
                known = [f for f in flags if f is not None]
                g[f"exceeded_{bound[6:]}"] = {
                    "fraction": round(sum(known) / len(known), 6) if known else None,
                    "count": int(sum(known)), "undetermined": len(flags) - len(known),
                }
            ratios = [r["prompts"] / r["bound_corrected"] for r in members if r["converged"] and r["bound_corrected"]]
            g["prompts_over_corrected_bound"] = _stats(ratios)
        envelopes = [r["envelope"] for r in members if r.get("envelope")]
        if envelopes:
            g["theorem1"] = {
                "exceeded_paper_alpha": round(sum(e["exceeded_paper"] for e in envelopes) / len(envelopes), 6),
                "exceeded_corrected_alpha": round(sum(e["exceeded_corrected"] for e in envelopes) / len(envelopes), 6),
                "fit_over_corrected_alpha": _stats([e["alpha_fit"] / e["alpha_corrected"] for e in envelopes if e["alpha_corrected"] > 0]),
                "fit_over_paper_alpha": _stats([e["alpha_fit"] / e["alpha_paper"] for e in envelopes if e["alpha_paper"] > 0]),
            }
        if first["kind"] == "closed_loop":
            g["trials"] = _stats([r["trials"] for r in members])
            g["collided"] = sum(r["collided"] for r in members)
        out.append(g)
    return {
        "name": sweep.name, "description": sweep.description, "seed": sweep.seed,
        "runs": len(sweep.runs), "rows": len(rows), "missing": len(sweep.runs) - len(rows), "groups": out,
    }
