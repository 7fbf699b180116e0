"""The classifiers side by side on the corpus's writer splits (``bench_intents.py --corpus``).

    python benchmarks/bench_intents.py --corpus                   # dev writers
    python benchmarks/bench_intents.py --corpus --split heldout   # the held-out writers (once)

Each alternative is the experiment's config with ``--set`` overrides, scored on one split of
``configs/corpus/<domain>.tsv`` by ``chatmpc_core.runtime.scoring.evaluate`` (as
``chatmpc eval-intents CONFIG configs/corpus/<domain>.tsv --split SPLIT``). Columns: in scope (exact
marker), one component, several (two-part, two places), out of scope rejected, driving remarks about
what is behind, passed, beside, gone or clear (``REMARK_KINDS``) rejected, any
wrong sign, asked back, p50 wall and thread ms per prompt, build seconds.
"""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CORPUS = ROOT / "configs" / "corpus"
REMARK_KINDS = ("behind", "beside", "clear", "gone")
"""The driving remarks that must never create an obstacle: of what is behind or passed, beside the
car, a clear road, an obstacle gone (the kinds two blind labellers agreed on, ``driving_remarks.tsv``)."""


def alternatives(domain: str, table: Path, split: str) -> dict[str, list[str]]:
    """The classifiers compared. Scored on the dev writers, the aspect models learn from the train
    writers only (the models the settings were chosen with); on the held-out writers, from train
    and dev, as the shipped model does."""
    sbert = ["extractor.type=sbert_knn", f"extractor.intents={ROOT / 'configs' / 'intents' / f'{domain}.yaml'}"]
    splits = "[train]" if split in ("train", "dev") else "[train, dev]"
    aspect = [*sbert, "extractor.classifier=aspect", f"extractor.training_data=[{CORPUS / f'{domain}.tsv'}]",
              f"extractor.training_splits={splits}"]
    no_rejection = ["extractor.out_of_scope=false", "extractor.min_similarity=-1",
                    "extractor.min_confidence=0", "extractor.min_margin=0"]
    lexicon = {"aspect, with lexicon features": [*aspect, "extractor.lexicon_features=256"]} if splits == "[train]" else {}
    # The lexicon's features lost on the dev writers (docs/intents.md): the held-out writers score the choice only.
    return {
        "paper: knn, table examples, no rejection": [
            "extractor.type=sbert_knn", f"extractor.intents={table}", "extractor.classifier=knn", *no_rejection],
        "knn, all examples": [*sbert, "extractor.classifier=knn"],
        "factored (lexicon, parts, questions)": [*sbert, "extractor.classifier=factored"],
        **lexicon,
        "aspect (the bundled configs')": aspect,
    }


def _remarks_rejected(result: dict, dataset: Path, split: str) -> float | None:
    from chatmpc_core.language.evaluation import read_dataset

    kinds = dataset.with_name(f"{dataset.stem}_remarks.tsv")
    if not kinds.exists():
        return None
    said = {p for _, _, kind, p in (line.split("\t", 3) for line in kinds.read_text(encoding="utf-8").splitlines()[1:])
            if kind in REMARK_KINDS}
    remarks = {s.prompt for s in read_dataset(dataset, split=split) if s.intent == "none" and s.prompt in said}
    if not remarks:
        return None
    moved = {e["prompt"] for e in result["errors"] if e["expected"] == "none" and e["got"] != "question"}
    return 1 - len(remarks & moved) / len(remarks)


def run(args, evaluate, table_only, allow_folder) -> list[dict]:
    import tempfile

    split = args.split or "dev"
    pct = lambda v: "     —" if v is None else f"{100 * v:5.1f}%"  # noqa: E731
    header = (f"{'domain':<11} {'alternative':<42} {'in scope':>8} {'one':>6} {'several':>7} {'rej':>6} "
              f"{'remarks':>7} {'wrong':>6} {'asked':>6} {'p50 ms':>7} {'cpu ms':>7} {'build s':>8}")
    print(f"split: {split}")
    print(header)
    print("-" * len(header))
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        allow_folder(tmp)
        for domain in args.domain or ("navigation", "driving"):
            config = ROOT / "configs" / ("navigation_env_a.yaml" if domain == "navigation" else "driving_case1.yaml")
            table = table_only(ROOT / "configs" / "intents" / f"{domain}.yaml", Path(tmp))
            dataset = CORPUS / f"{domain}.tsv"
            for name, overrides in alternatives(domain, table, split).items():
                if args.only and args.only not in name:
                    continue
                r = evaluate(config, dataset, overrides, split)
                m = r["markers"]
                remarks = _remarks_rejected(r, dataset, split) if domain == "driving" else None
                build = r["build_seconds"]["extractor"]
                print(f"{domain:<11} {name:<42} {pct(r['accuracy']):>8} {pct(m['single']['exact_match'])} "
                      f"{pct(m['multi']['exact_match']):>7} {pct(r['rejection_rate'])} {pct(remarks):>7} "
                      f"{pct(m['wrong_sign'])} {pct(r['question_rate'])} {r['latency_ms']['p50']:7.2f} "
                      f"{r['cpu_ms']['median']:7.2f} {'' if build is None else f'{build:8.2f}'}", flush=True)
                results.append({"domain": domain, "split": split, "alternative": name, "overrides": overrides,
                                "remarks_rejected": remarks, **r})
    return results
