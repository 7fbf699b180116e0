"""Train the aspect models of the bundled intents and put them where the package ships them.

    python benchmarks/ship_aspect_models.py            # both bundled configs
    python benchmarks/ship_aspect_models.py --check    # fail unless the shipped models are current

Builds each bundled config's extractor (training it when no model is kept for its current
intents, corpus and settings), copies the model into ``plugins/extractors/aspect/trained/`` and
removes shipped models no bundled config uses any more. Run it after changing a bundled intents
file, the corpus, or the training code; otherwise the first run of that config trains.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
BUNDLED = (ROOT / "configs" / "navigation_env_a.yaml", ROOT / "configs" / "driving_case1.yaml")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only check that the shipped models are current")
    args = parser.parse_args()
    from chatmpc_core.runtime.experiment import load_experiment
    from chatmpc_plugins.extractors.aspect.store import SHIPPED, file_name

    keep = set()
    for config in BUNDLED:
        if args.check:
            os.environ["CHATMPC_NO_TRAINING"] = "1"
        extractor = load_experiment(config).extractor
        account = extractor.train()
        name = file_name(Path(extractor.params.intents).stem, account["key"])
        keep.add(name)
        if args.check:
            if account["source"] != "shipped":
                raise SystemExit(f"{config.name}: no shipped model for its intents: run {Path(__file__).name}")
            continue
        if account["source"] != "shipped":
            SHIPPED.mkdir(exist_ok=True)
            shutil.copyfile(account["path"], SHIPPED / name)
        size = (SHIPPED / name).stat().st_size / 2**20
        print(f"{config.name}: {name} ({account['source']}, {account['rows']} rows, {size:.1f} MiB)")
    for stale in sorted(SHIPPED.glob("*.npz")):
        if stale.name not in keep:
            if args.check:
                raise SystemExit(f"{stale.name} is shipped but no bundled config uses it")
            stale.unlink()
            print(f"removed {stale.name}")
    if args.check:
        print("shipped aspect models: current")


if __name__ == "__main__":
    main()
