"""Record the rows of the bundled sweeps (configs/sweeps/) at their fixed seeds, shrunk to a
few draws per grid cell, and compare them with a saved reference, row for row (floats within a relative 1e-9, keys
made from inputs rounded to 12 significant digits, so that any machine's numpy reproduces it).

    python benchmarks/sweep_rows.py                 # compare with tests/data/sweep_reference.jsonl
    python benchmarks/sweep_rows.py --write         # (re)write the reference

The bundled files are copied with their folder tree (so relative paths, and with them every
run's key and seed, stay as in the originals); only ``draws`` and ``max_trials`` are lowered.
tests/core/test_sweep_reference.py runs the same comparison.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import tempfile
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
REFERENCE = ROOT / "tests" / "data" / "sweep_reference.jsonl"
# Sweep file → (draws per cell, closed-loop trials at most).
SHRINK = {"theory.yaml": (4, None), "closed_loop.yaml": (1, 2), "noisy_users.yaml": (4, 2)}


def _shrink(data: dict, draws: int, trials: int | None) -> dict:
    """Fewer draws per cell; fewer trials in the closed-loop blocks (a sweep whose blocks mix
    both kinds gets its closed-loop ones one draw each)."""
    mixed = any(b.get("kind", data.get("kind")) != "closed_loop" for b in data.get("blocks") or [data])
    for block in [data, *(data.get("blocks") or [])]:
        loop = block.get("kind", data.get("kind")) == "closed_loop"
        if "draws" in block or block is data:
            block["draws"] = min(int(block.get("draws", draws)), 1 if loop and mixed else draws)
        if trials is not None and (loop or not mixed):
            block["max_trials"] = trials
    return data


def record_rows() -> list[dict]:
    """Rows of the shrunk bundled sweeps, in each sweep's run order, one process, no plots."""
    from chatmpc_core.sweep import run_sweep

    rows: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        configs = Path(tmp) / "configs"
        shutil.copytree(ROOT / "configs", configs)
        # The bundled sweeps read ../users and ../intents, outside their own folder: allowed as
        # for the installed configs, which the copy stands in for.
        from chatmpc_core.config.loading import ALLOW_PATH_ENV

        previous = os.environ.get(ALLOW_PATH_ENV)
        os.environ[ALLOW_PATH_ENV] = os.pathsep.join(p for p in (previous, str(configs.resolve())) if p)
        for name, (draws, trials) in SHRINK.items():
            path = configs / "sweeps" / name
            data = _shrink(yaml.safe_load(path.read_text(encoding="utf-8")), draws, trials)
            path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
            outcome = run_sweep(path, Path(tmp) / "out" / name, plots=False)
            rows += [{"sweep": name, **json.loads(json.dumps(r))} for r in outcome.rows]
        if previous is None:
            os.environ.pop(ALLOW_PATH_ENV, None)
        else:
            os.environ[ALLOW_PATH_ENV] = previous
    return rows


def read_reference(path: Path = REFERENCE) -> list[dict]:
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line]


REL_TOL, ABS_TOL = 1e-9, 1e-12
"""Floats agree within this (another numpy or BLAS build may differ in the last bits); every
other value must be equal."""


def close(got, want) -> bool:
    """``got`` equals ``want``, floats within REL_TOL (or ABS_TOL near zero)."""
    if isinstance(want, dict):
        return isinstance(got, dict) and got.keys() == want.keys() and all(close(got[k], want[k]) for k in want)
    if isinstance(want, list):
        return isinstance(got, list) and len(got) == len(want) and all(map(close, got, want))
    if isinstance(want, float) and isinstance(got, (int, float)) and not isinstance(got, bool):
        return math.isclose(got, want, rel_tol=REL_TOL, abs_tol=ABS_TOL) or (math.isnan(got) and math.isnan(want))
    return type(got) is type(want) and got == want


def compare(rows: list[dict], reference: list[dict]) -> list[str]:
    """What differs, row by row (empty: the same rows, floats within REL_TOL)."""
    problems = []
    if len(rows) != len(reference):
        problems.append(f"{len(rows)} rows, the reference has {len(reference)}")
    for i, (got, want) in enumerate(zip(rows, reference)):
        if not close(got, want):
            keys = sorted(k for k in set(got) | set(want) if not close(got.get(k), want.get(k)))
            problems.append(f"row {i} ({want.get('sweep')}, {want.get('key')}): {', '.join(keys)} differ")
    return problems


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--write", action="store_true", help="write the reference instead")
    args = parser.parse_args()
    rows = record_rows()
    if args.write:
        REFERENCE.write_text("".join(json.dumps(r, sort_keys=True) + "\n" for r in rows), encoding="utf-8")
        print(f"wrote {len(rows)} rows to {REFERENCE.relative_to(ROOT)}")
        return 0
    problems = compare(rows, read_reference())
    print(f"{len(rows)} rows: " + ("the same as the reference, row for row (floats within 1e-9)" if not problems else "DIFFERENT"))
    for p in problems[:20]:
        print("  " + p)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
