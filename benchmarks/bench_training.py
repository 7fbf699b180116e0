"""How long the aspect model of each bundled config takes to train, and whether it comes out the same.

    python benchmarks/bench_training.py                 # both bundled configs
    python benchmarks/bench_training.py --domain driving

Trains each bundled config's aspect model afresh (as on the first use of a user's own intents
file with the corpus, or ``chatmpc train-intents --force``), into a temporary cache so the kept
models stay as they are, and prints the training rows, the seconds (the training's wall time, and this process's
processor time for the build and the training), the load average around it, and whether the weights equal the shipped model's
(training is deterministic for a given seed and thread count). The issue's bound is 10 minutes on
2 processor cores; torch trains on ``Settings.threads`` (2) threads whatever the machine has. A
machine busy with other work makes the wall time longer (the load average says how busy it was).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
CONFIGS = {"navigation": ROOT / "configs" / "navigation_env_a.yaml", "driving": ROOT / "configs" / "driving_case1.yaml"}


def same_weights(a: Path, b: Path) -> bool:
    import numpy as np

    with np.load(a) as x, np.load(b) as y:
        names = [n for n in x.files if n != "meta"]
        return sorted(names) == sorted(n for n in y.files if n != "meta") and all(
            np.array_equal(x[n], y[n]) for n in names)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--domain", choices=sorted(CONFIGS), action="append")
    args = parser.parse_args()
    from bench_intents import allow_folder
    from chatmpc_plugins.extractors.aspect.store import SHIPPED, file_name

    from chatmpc_core.runtime.experiment import load_experiment

    print(f"{'domain':<11} {'rows':>6} {'train s':>8} {'cpu s':>8} {'load before/after':>18}  same as shipped")
    with tempfile.TemporaryDirectory() as tmp:
        allow_folder(tmp)
        for domain in args.domain or sorted(CONFIGS, reverse=True):
            overrides = [f"extractor.cache_dir={tmp}"]
            before = os.getloadavg()[0]
            cpu = time.process_time()
            # Built first (trains here when no model is kept for these rows), then trained anew
            # unless the build just did: the model's own account says how long the training took.
            extractor = load_experiment(CONFIGS[domain], overrides=overrides).extractor
            account = extractor.train(force=True)
            wall, cpu = account["training_seconds"], time.process_time() - cpu
            after = os.getloadavg()[0]
            shipped = SHIPPED / file_name(Path(extractor.params.intents).stem, account["key"])
            same = same_weights(Path(account["path"]), shipped) if shipped.is_file() and account["path"] else None
            print(f"{domain:<11} {account['rows']:>6} {wall:8.1f} {cpu:8.1f} {before:8.2f} / {after:<8.2f}  "
                  f"{'no shipped model' if same is None else same}", flush=True)


if __name__ == "__main__":
    main()
