"""Start-up time of the command line, against the time Python takes to import torch.

    python benchmarks/bench_startup.py                  # 5 repetitions, a table
    python benchmarks/bench_startup.py --repeat 9 --json
    python benchmarks/bench_startup.py --imports 12     # also the slowest imports of each command

Each repetition runs, as subprocesses one after another (so that all three see the same machine
load), ``python -c "import torch"``, ``chatmpc run CONFIG --out TMP -q`` and
``chatmpc interpret CONFIG PROMPT``, each with one thread (``OMP_NUM_THREADS=1`` and the like).
Reported: the median wall time of each and the ratios run / import torch and interpret / import
torch, and the same for the CPU time the process used (user + system, which leaves out the time
the OS gave to other processes: the steadier figure on a busy machine). One untimed round comes
first, so that the caches a first run fills (the examples' embeddings and the classifiers fitted
on them, under the user's cache folder) are filled: the figures are those of every run after
the first. ``--cold`` also times one run with an empty cache folder.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
THREADS = {v: "1" for v in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS")}


def chatmpc_command() -> list[str]:
    """The installed ``chatmpc`` script run by this interpreter (as a user's shell runs it)."""
    script = Path(sys.executable).parent / "chatmpc"
    if script.exists():
        return [sys.executable, str(script)]
    return [sys.executable, "-c", "import sys; from chatmpc_core.cli import main; sys.argv[0] = 'chatmpc'; sys.exit(main())"]


def commands(config: Path, prompt: str, out: Path) -> dict[str, list[str]]:
    cli = chatmpc_command()
    return {
        "import_torch": [sys.executable, "-c", "import torch"],
        "run": [*cli, "run", str(config), "--out", str(out), "-q"],
        "interpret": [*cli, "interpret", str(config), prompt],
    }


def timed(argv: list[str], env: dict[str, str]) -> tuple[float, float]:
    """Wall and CPU seconds (user + system) of one run; a failure stops the benchmark."""
    start = time.perf_counter()
    proc = subprocess.Popen(argv, env=env, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    stderr = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed (exit {proc.returncode}):\n{stderr.decode(errors='replace')}")
    return wall, usage.ru_utime + usage.ru_stime


def slowest_imports(argv: list[str], env: dict[str, str], top: int) -> list[tuple[str, float]]:
    """The ``top`` imports of one run that took longest with what they imported (``-X importtime``'s
    cumulative column), only those imported at top level (not those inside another's figure)."""
    proc = subprocess.run([argv[0], "-X", "importtime", *argv[1:]], env=env, cwd=ROOT,
                          capture_output=True, text=True)
    rows = []
    for line in proc.stderr.splitlines():
        if not line.startswith("import time:") or "|" not in line:
            continue
        _, cumulative, name = line.split("|", 2)
        if cumulative.strip().isdigit() and not name.startswith("  "):  # "  a.b" is nested
            rows.append((name.strip(), int(cumulative) / 1e6))
    return sorted(rows, key=lambda r: -r[1])[:top]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=Path, default=ROOT / "configs" / "navigation_env_a.yaml")
    parser.add_argument("--prompt", default="Separate from the vase.")
    parser.add_argument("--repeat", type=int, default=5, help="timed repetitions (median of these)")
    parser.add_argument("--cold", action="store_true", help="also time one run with an empty cache folder")
    parser.add_argument("--imports", type=int, default=0, metavar="N",
                        help="also list the N slowest top-level imports of run and interpret")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    args = parser.parse_args()
    if args.repeat < 1:
        parser.error("--repeat must be at least 1")
    env = {**os.environ, **THREADS}
    with tempfile.TemporaryDirectory() as tmp:
        cmds = commands(args.config.resolve(), args.prompt, Path(tmp) / "record")
        for argv in cmds.values():  # untimed: fills the caches, loads the files into memory
            timed(argv, env)
        samples: dict[str, list[tuple[float, float]]] = {name: [] for name in cmds}
        for _ in range(args.repeat):
            for name, argv in cmds.items():
                samples[name].append(timed(argv, env))
        cold = None
        if args.cold:
            cold = timed(cmds["run"], {**env, "XDG_CACHE_HOME": str(Path(tmp) / "empty-cache")})
        imports = {name: slowest_imports(cmds[name], env, args.imports) for name in ("run", "interpret")} \
            if args.imports else {}

    wall = {n: statistics.median(w for w, _ in s) for n, s in samples.items()}
    cpu = {n: statistics.median(c for _, c in s) for n, s in samples.items()}
    result = {
        "config": str(args.config), "prompt": args.prompt, "repeat": args.repeat, "threads": 1,
        "import_torch_s": wall["import_torch"], "run_s": wall["run"], "interpret_s": wall["interpret"],
        "run_ratio": wall["run"] / wall["import_torch"],
        "interpret_ratio": wall["interpret"] / wall["import_torch"],
        "cpu_s": cpu,
        "cpu_run_ratio": cpu["run"] / cpu["import_torch"],
        "cpu_interpret_ratio": cpu["interpret"] / cpu["import_torch"],
        "samples_wall_s": {n: [round(w, 3) for w, _ in s] for n, s in samples.items()},
    }
    if cold is not None:
        result["cold_run_s"] = cold[0]
    if imports:
        result["slowest_imports_s"] = {n: dict(rows) for n, rows in imports.items()}
    if args.json:
        print(json.dumps(result))
        return
    print(f"{'command':<12} {'wall s':>7} {'× torch':>8} {'cpu s':>7} {'× torch':>8}   (median of {args.repeat}, one thread)")
    for name in cmds:
        print(f"{name:<12} {wall[name]:7.2f} {wall[name] / wall['import_torch']:8.2f} "
              f"{cpu[name]:7.2f} {cpu[name] / cpu['import_torch']:8.2f}")
    if cold is not None:
        print(f"run with an empty cache folder (the first run): {cold[0]:.2f} s wall")
    for name, rows in imports.items():
        print(f"\nslowest top-level imports of {name} (cumulative s):")
        for module, seconds in rows:
            print(f"  {seconds:6.3f}  {module}")


if __name__ == "__main__":
    main()
