"""Intent extractors on the labelled development sets: accuracy, rejection, latency, build time.

    python benchmarks/bench_intents.py                 # every alternative, both domains
    python benchmarks/bench_intents.py --only default  # the shipped extractor only
    python benchmarks/bench_intents.py --holdout --json out.json
    python benchmarks/bench_intents.py --markers            # full-marker sets: exact, wrong sign
    python benchmarks/bench_intents.py --markers --holdout  # ... and their hold-out sets
    python benchmarks/bench_intents.py --markers --round 1  # an earlier round's sets
    python benchmarks/bench_intents.py --corpus             # the corpus's dev writers (bench_corpus.py)
    python benchmarks/bench_intents.py --corpus --split heldout

Each alternative is the experiment's config with ``--set`` overrides, scored by
``chatmpc_core.language.evaluation.evaluate`` (the same code as ``chatmpc eval-intents``). The
sentence model runs on one thread (``--threads``: NumPy's BLAS, which runs the default model, and
torch alike). "med ms" and "p90 ms" are wall time per prompt, "cpu ms" the thread's processor time
(the cost on an idle machine, when others share it). The library imports are timed on their own,
before the first build.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

DOMAINS = {
    "navigation": (ROOT / "configs" / "navigation_env_a.yaml", ROOT / "configs" / "intents" / "navigation.yaml"),
    "driving": (ROOT / "configs" / "driving_case1.yaml", ROOT / "configs" / "intents" / "driving.yaml"),
}
# The intents files list the paper's examples first: Table II has 5 per intent, Table III 8, 9, 8.
TABLE_ROWS = {"obstacle_front": 9, "obstacle_left_front": 8, "obstacle_right_front": 8}
TABLE_ROWS_DEFAULT = 5

NO_REJECTION = ["extractor.out_of_scope=false", "extractor.min_similarity=-1",
                "extractor.min_confidence=0", "extractor.min_margin=0"]


def allow_folder(folder: str) -> None:
    """Let the configs read the table-only intents files written into ``folder``."""
    from chatmpc_core.config.loading import ALLOW_PATH_ENV

    os.environ[ALLOW_PATH_ENV] = os.pathsep.join(p for p in (os.environ.get(ALLOW_PATH_ENV), folder) if p)


def table_only(intents: Path, folder: Path) -> Path:
    """A copy of ``intents`` with only the paper's table examples."""
    import yaml

    data = yaml.safe_load(intents.read_text(encoding="utf-8"))
    for name, spec in data["intents"].items():
        spec["examples"] = spec["examples"][: TABLE_ROWS.get(name, TABLE_ROWS_DEFAULT)]
    out = folder / f"table_{intents.name}"
    out.write_text(yaml.safe_dump(data, sort_keys=False, allow_unicode=True), encoding="utf-8")
    return out


def alternatives(intents: Path, table: Path) -> dict[str, list[str]]:
    sbert = ["extractor.type=sbert_knn", f"extractor.intents={intents}"]
    return {
        "regex": ["extractor.type=regex", f"extractor.intents={intents}"],
        "paper: knn, table examples, no rejection": [
            "extractor.type=sbert_knn", f"extractor.intents={table}", "extractor.classifier=knn", *NO_REJECTION
        ],
        "knn, all examples, no rejection": [*sbert, "extractor.classifier=knn", *NO_REJECTION],
        "knn, all examples": [*sbert, "extractor.classifier=knn"],
        "logreg, all examples": [*sbert, "extractor.classifier=logreg"],
        "factored, table examples": [
            "extractor.type=sbert_knn", f"extractor.intents={table}", "extractor.classifier=factored"
        ],
        "factored, no none class": [*sbert, "extractor.out_of_scope=false"],
        "default (factored)": sbert,
    }


# Full-marker sets (tests/data/<name>_markers_<split>.tsv) by round and domain. Each round was
# written apart from the extractor before the changes tuned on its dev split; its hold-out split
# was scored once, at their end, and became development data for the next round. Rounds 6 to 8
# are hold-out splits only: the extractor tuned on the rounds before, measured once.
MARKER_ROUNDS = {
    1: (("dev", "holdout"), {"navigation": ["navigation", "twopart"], "driving": ["driving"]}),
    2: (("dev2", "holdout2"), {"navigation": ["navigation", "twopart"], "driving": ["driving", "driving_twopart"]}),
    3: (("dev3", "holdout3"), {"navigation": ["navigation", "twopart"], "driving": ["driving", "driving_twopart"]}),
    4: (("dev4", "holdout4"), {"navigation": ["navigation", "twopart"], "driving": ["driving", "driving_twopart"]}),
    5: (("dev5", "holdout5"), {"navigation": ["navigation", "twopart"], "driving": ["driving", "driving_twopart"]}),
    6: ((None, "holdout6"), {"navigation": ["navigation", "twopart"], "driving": ["driving", "driving_twopart"]}),
    7: ((None, "holdout7"), {"navigation": ["navigation", "twopart"], "driving": ["driving", "driving_twopart"]}),
    8: ((None, "holdout8"), {"navigation": ["navigation", "twopart"], "driving": ["driving", "driving_twopart"]}),
}
MULTI_SETS = {"twopart", "driving_twopart"}


def marker_alternatives(intents: Path) -> dict[str, list[str]]:
    sbert = ["extractor.type=sbert_knn", f"extractor.intents={intents}"]
    return {
        "regex": ["extractor.type=regex", f"extractor.intents={intents}"],
        "factored, one component, no questions": [
            *sbert, "extractor.parts=false", "extractor.ask_margin=0"
        ],
        "default (factored, parts, questions)": sbert,
    }


def encoder_ms(datasets: list[Path]) -> tuple[float, float]:
    """The sentence model's forward pass alone on the same prompts (p50 wall, p50 thread ms):
    the reference each extractor's latency is compared with."""
    import numpy as np

    from chatmpc_core import Context
    from chatmpc_core.language.evaluation import read_dataset
    from chatmpc_plugins.extractors.embedding import load_embedder

    embedder = load_embedder(None, Context(base_dirs=(ROOT / "configs",), parameters=()))
    prompts = [s.prompt for d in datasets for s in read_dataset(d)]
    embedder.encode(prompts[:1])
    wall, cpu = [], []
    for prompt in prompts:
        start, start_cpu = time.perf_counter(), time.thread_time()
        embedder.encode([prompt])
        wall.append((time.perf_counter() - start) * 1e3)
        cpu.append((time.thread_time() - start_cpu) * 1e3)
    return float(np.median(wall)), float(np.median(cpu))


def run_markers(args) -> list[dict]:
    """Exact match, any wrong sign, rejection, questions and latency on the full-marker sets."""
    from chatmpc_core.runtime.scoring import evaluate

    (dev, holdout), marker_sets = MARKER_ROUNDS[args.round]
    splits = [sp for sp in ([dev, holdout] if args.holdout else [dev]) if sp is not None]  # round 6: no dev split
    if not splits:
        raise SystemExit(f"round {args.round} has only a hold-out split: add --holdout")
    datasets = [ROOT / "tests" / "data" / f"{n}_markers_{sp}.tsv"
                for d in (args.domain or marker_sets) for n in marker_sets[d] for sp in splits]
    ref_wall, ref_cpu = encoder_ms(datasets)
    print(f"reference: the sentence model alone, p50 {ref_wall:.2f} ms wall, {ref_cpu:.2f} ms thread")
    header = (f"{'set':<25} {'alternative':<40} {'in scope':>8} {'rej':>6} {'exact':>6} {'wrong':>6} "
              f"{'asked':>6} {'p50 ms':>7} {'cpu ms':>7} {'x model':>7}")
    print(header)
    print("-" * len(header))
    results = []
    for domain in args.domain or marker_sets:
        config, intents = DOMAINS[domain]
        for name, overrides in marker_alternatives(intents).items():
            if args.only and args.only not in name:
                continue
            for set_name in marker_sets[domain]:
                for split in splits:
                    dataset = ROOT / "tests" / "data" / f"{set_name}_markers_{split}.tsv"
                    r = evaluate(config, dataset, overrides)
                    m = r["markers"]
                    group = m["multi"] if set_name in MULTI_SETS else m["single"]
                    pct = lambda v: "     —" if v is None else f"{100 * v:5.1f}%"  # noqa: E731
                    print(
                        f"{set_name + ' ' + split:<25} {name:<40} {pct(r['accuracy']):>8} "
                        f"{pct(r['rejection_rate'])} {pct(group['exact_match'])} {pct(group['wrong_sign'])} "
                        f"{pct(r['question_rate'])} {r['latency_ms']['p50']:7.2f} {r['cpu_ms']['median']:7.2f} "
                        f"{r['cpu_ms']['median'] / ref_cpu:7.2f}",
                        flush=True,
                    )
                    results.append({"set": set_name, "split": split, "round": args.round, "alternative": name,
                                    "overrides": overrides, "reference_ms": {"wall": ref_wall, "cpu": ref_cpu}, **r})
    return results


def time_imports() -> float:
    start = time.perf_counter()
    import sentence_transformers  # noqa: F401
    import sklearn.linear_model  # noqa: F401

    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", help="run only alternatives whose name contains this")
    parser.add_argument("--domain", choices=sorted(DOMAINS), action="append")
    parser.add_argument("--holdout", action="store_true", help="also score the hold-out sets")
    parser.add_argument("--markers", action="store_true",
                        help="score the full-marker sets (navigation, two-part, driving) instead")
    parser.add_argument("--round", type=int, choices=sorted(MARKER_ROUNDS), default=max(MARKER_ROUNDS),
                        help="which round of full-marker sets (--markers; default: the latest)")
    parser.add_argument("--corpus", action="store_true",
                        help="score the corpus's writer splits: the classifiers side by side (bench_corpus.py)")
    parser.add_argument("--split", choices=["train", "dev", "heldout"], help="--corpus: which writers (default dev)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--json", type=Path, help="write every result here")
    args = parser.parse_args()

    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(args.threads)  # read when numpy and torch load, just below
    start = time.perf_counter()
    import torch

    torch.set_num_threads(args.threads)
    torch_s = time.perf_counter() - start
    imports_s = time_imports()
    from chatmpc_core.runtime.scoring import evaluate

    print(f"imports: torch {torch_s:.2f} s, sentence-transformers + scikit-learn {imports_s:.2f} s; "
          f"torch threads {torch.get_num_threads()}")
    if args.markers or args.corpus:
        if args.corpus:
            from bench_corpus import run as run_corpus

            results = run_corpus(args, evaluate, table_only, allow_folder)
        else:
            results = run_markers(args)
        if args.json:
            args.json.write_text(json.dumps({"imports_s": {"torch": torch_s, "libraries": imports_s},
                                             "threads": args.threads, "results": results}, indent=2))
        return
    results = []
    header = (f"{'domain':<11} {'set':<8} {'alternative':<42} {'acc':>6} {'rej':>6} {'med ms':>7} "
              f"{'p90 ms':>7} {'cpu ms':>7} {'build s':>8}")
    print(header)
    print("-" * len(header))
    with tempfile.TemporaryDirectory() as tmp:
        allow_folder(tmp)
        for domain in args.domain or sorted(DOMAINS, reverse=True):
            config, intents = DOMAINS[domain]
            table = table_only(intents, Path(tmp))
            sets = ["dev", "holdout"] if args.holdout else ["dev"]
            for name, overrides in alternatives(intents, table).items():
                if args.only and args.only not in name:
                    continue
                for split in sets:
                    dataset = ROOT / "tests" / "data" / f"{domain}_{split}.tsv"
                    r = evaluate(config, dataset, overrides)
                    build = r["build_seconds"]["extractor"]
                    print(
                        f"{domain:<11} {split:<8} {name:<42} {100 * r['accuracy']:5.1f}% "
                        f"{100 * r['rejection_rate']:5.1f}% {r['latency_ms']['median']:7.2f} "
                        f"{r['latency_ms']['p90']:7.2f} {r['cpu_ms']['median']:7.2f} "
                        f"{'' if build is None else f'{build:8.2f}'}",
                        flush=True,
                    )
                    results.append({"domain": domain, "set": split, "alternative": name,
                                    "overrides": overrides, **r})
    if args.json:
        args.json.write_text(json.dumps({"imports_s": {"torch": torch_s, "libraries": imports_s},
                                         "threads": args.threads, "results": results}, indent=2))


if __name__ == "__main__":
    main()
