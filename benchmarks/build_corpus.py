"""Merge the writers' prompts and the blind second labels into the corpus the extractor learns from.

    python benchmarks/build_corpus.py            # tests/data/corpus → configs/corpus
    python benchmarks/build_corpus.py --check    # fail if configs/corpus is not what it would write

Inputs (docs/intents.md, "How the corpus was made"):

* ``tests/data/corpus/raw/wNN_<experiment>.tsv``: one ``label<TAB>prompt`` per line, as the
  writer wrote it (``vase=-1``, ``vase=-1,toy=+1``, ``none``, ...);
* ``tests/data/corpus/blind/wNN_<experiment>.tsv``: ``line<TAB>label``, the second labeller's label
  of the raw file's line (1-based), given without seeing the first label.

Output, per experiment, ``configs/corpus/<experiment>.tsv`` with the columns ``writer``, ``split``,
``label``, ``prompt`` (a header row first), and ``configs/corpus/stats.json``. A label is
normalised (components sorted, ``+1``); a prompt whose blind label disagrees is dropped; a prompt
no blind label covers is kept and counted as such. A prompt said twice (the same words, ignoring
case and spacing) is kept once, in the split that is scored (held-out before dev before train), so
no training prompt repeats a scored one; a prompt given two different labels is dropped.

The driving prompts labelled ``none`` were sorted once more, by two more blind labellers each
(``tests/data/corpus/remarks/A`` and ``B``, ``line<TAB>kind`` per raw line): what is behind or
passed, beside, a clear road, an obstacle gone, far off the road, or other. Where the two agree, the
kind is written to ``configs/corpus/driving_remarks.tsv`` (``writer``, ``split``, ``kind``,
``prompt``), else ``?``: the remarks that must never create an obstacle are picked out by it.

The splits are by writer and fixed before a round's models are trained: the held-out writers are
never looked at while developing, and are scored once, at the round's end. A new round brings new
held-out writers; the old ones then train (``FORMER_HELDOUT``).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from chatmpc_core.language.evaluation import NONE, marker_label, parse_marker  # noqa: E402

EXPERIMENTS = ("navigation", "driving")
HELDOUT = ("w85", "w86", "w87", "w88", "w89", "w90", "w91", "w92")
"""The held-out writers of the seventh round (w85-w100 were written for it; w93-w100 train)."""
DEV = ("w02", "w05", "w14")
FORMER_HELDOUT = {1: ("w01", "w03", "w06"), 2: ("w21", "w22", "w23", "w24", "w25", "w26"),
                  3: ("w29", "w30", "w31", "w32", "w33", "w34"), 4: ("w37", "w38", "w39", "w41", "w42", "w43"),
                  5: ("w61", "w62", "w63", "w64", "w65", "w66"), 6: ("w77", "w78", "w79", "w80", "w81", "w82")}
"""Held-out writers of earlier rounds: scored once, at their round's end, and train since."""
SPLIT_ORDER = ("heldout", "dev", "train")
"""Where a prompt said twice is kept: the first of these splits it occurs in."""
HEADER = ("writer", "split", "label", "prompt")
REMARKS_HEADER = ("writer", "split", "kind", "prompt")
KINDS = ("behind", "beside", "clear", "gone", "far", "other")
"""What a driving prompt that warns of nothing speaks of (``remarks_of``)."""


def split_of(writer: str) -> str:
    return "heldout" if writer in HELDOUT else "dev" if writer in DEV else "train"


def normalise(label: str) -> str:
    """``toy=1,vase=-1`` and ``vase=-1, toy=+1`` → ``toy=+1,vase=-1``; ``none`` stays."""
    label = label.strip()
    if label.lower() == NONE:
        return NONE
    return marker_label(parse_marker(label))


def _key(prompt: str) -> str:
    return re.sub(r"\s+", " ", prompt).strip().casefold()


def read_raw(path: Path) -> list[tuple[int, str, str]]:
    """(line, normalised label, prompt) per labelled line of a writer's file."""
    rows = []
    for number, line in enumerate(path.read_text(encoding="utf-8").split("\n"), start=1):
        line = line.removesuffix("\r")
        if not line.strip():
            continue
        label, tab, prompt = line.partition("\t")
        if not tab or not prompt.strip() or "\t" in prompt:
            raise SystemExit(f"{path}:{number}: expected 'label<TAB>prompt'")
        try:
            rows.append((number, normalise(label), prompt.strip()))
        except ValueError as exc:
            raise SystemExit(f"{path}:{number}: {exc}") from None
    return rows


def _numbered(path: Path, what: str):
    """(raw-file line, value) of each ``line<TAB>value`` line of a second labeller's file (none
    when it does not exist); comments and blank lines skipped."""
    if not path.exists():
        return
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        where, tab, value = line.partition("\t")
        if not tab or not where.strip().isdigit():
            raise SystemExit(f"{path}:{number}: expected 'line<TAB>{what}'")
        yield int(where), value.strip()


def read_blind(path: Path) -> dict[int, str]:
    """Raw-file line → the blind label (normalised); an unreadable label counts as a disagreement."""
    out: dict[int, str] = {}
    for where, label in _numbered(path, "label"):
        try:
            out[where] = normalise(label)
        except ValueError:
            out[where] = "?" + label
    return out


def build(raw_dir: Path, blind_dir: Path) -> tuple[dict[str, list[tuple[str, ...]]], dict]:
    corpora: dict[str, list[tuple[str, ...]]] = {}
    stats: dict = {"splits": {"heldout": list(HELDOUT), "dev": list(DEV)},
                   "former_heldout": {str(k): list(v) for k, v in FORMER_HELDOUT.items()}, "experiments": {}}
    for experiment in EXPERIMENTS:
        files = sorted(raw_dir.glob(f"w*_{experiment}.tsv"))
        writers = [f.name.split("_")[0] for f in files]
        counts = Counter()
        candidates = []  # (split rank, writer, split, label, prompt)
        blind_files = []
        for writer, path in zip(writers, files):
            blind = read_blind(blind_dir / path.name)
            if blind:
                blind_files.append(writer)
            for number, label, prompt in read_raw(path):
                counts["written"] += 1
                second = blind.get(number)
                if second is None:
                    counts["no_blind_label"] += 1
                elif second != label:
                    counts["blind_disagreed"] += 1
                    continue
                else:
                    counts["blind_agreed"] += 1
                split = split_of(writer)
                candidates.append((SPLIT_ORDER.index(split), writer, split, label, prompt))
        labels_of: dict[str, set[str]] = {}
        for _, _, _, label, prompt in candidates:
            labels_of.setdefault(_key(prompt), set()).add(label)
        seen: set[str] = set()
        rows = []
        # Scored splits first, so a prompt said in train and held-out is kept in held-out only.
        for _, writer, split, label, prompt in sorted(candidates, key=lambda c: c[0]):
            key = _key(prompt)
            if len(labels_of[key]) > 1:
                counts["dropped_two_labels"] += 1
                continue
            if key in seen:
                counts["dropped_duplicate"] += 1
                continue
            seen.add(key)
            rows.append((writer, split, label, prompt))
        order = {w: n for n, w in enumerate(writers)}
        rows.sort(key=lambda r: order[r[0]])  # stable: each writer's prompts in their own order
        corpora[experiment] = rows
        blind_n = counts["blind_agreed"] + counts["blind_disagreed"]
        per_split = {}
        for split in ("train", "dev", "heldout"):
            mine = [r for r in rows if r[1] == split]
            per_split[split] = {
                "writers": sorted({r[0] for r in mine}),
                "prompts": len(mine),
                "labels": dict(sorted(Counter(r[2] for r in mine).items())),
            }
        stats["experiments"][experiment] = {
            "writers": writers,
            "written": counts["written"],
            "kept": len(rows),
            "out_of_scope_share": round(sum(r[2] == NONE for r in rows) / max(len(rows), 1), 4),
            "blind": {
                "writers_with_blind_labels": blind_files,
                "labelled": blind_n,
                "agreed": counts["blind_agreed"],
                "disagreed_dropped": counts["blind_disagreed"],
                "agreement_rate": round(counts["blind_agreed"] / blind_n, 4) if blind_n else None,
                "without_blind_label_kept": counts["no_blind_label"],
            },
            "dropped_duplicates": counts["dropped_duplicate"],
            "dropped_two_labels": counts["dropped_two_labels"],
            "splits": per_split,
        }
    return corpora, stats


def read_kinds(path: Path) -> dict[int, str]:
    """Raw-file line → the kind a remarks labeller gave it (anything not in ``KINDS``: ``?``)."""
    kinds = ((where, kind.lower()) for where, kind in _numbered(path, "kind"))
    return {where: kind if kind in KINDS else "?" for where, kind in kinds}


def remarks_of(raw_dir: Path, remarks_dir: Path, rows: list[tuple[str, ...]]) -> tuple[list[tuple[str, ...]], dict]:
    """The kind of every kept driving ``none`` prompt both remarks labellers sorted (``?`` where
    they differ), and how often they agreed."""
    kind_of: dict[str, str] = {}
    counts = Counter()
    for path in sorted(raw_dir.glob("w*_driving.tsv")):
        name = path.name.removesuffix(".tsv") + "_none.tsv"
        first, second = read_kinds(remarks_dir / "A" / name), read_kinds(remarks_dir / "B" / name)
        for number, label, prompt in read_raw(path):
            if label != NONE or number not in first or number not in second:
                continue
            agreed = first[number] == second[number] and first[number] != "?"
            counts["labelled"] += 1
            counts["agreed"] += agreed
            kind_of[_key(prompt)] = first[number] if agreed else "?"
    out = [(w, split, kind_of[_key(p)], p) for w, split, label, p in rows if label == NONE and _key(p) in kind_of]
    per_split = {split: dict(sorted(Counter(r[2] for r in out if r[1] == split).items()))
                 for split in ("train", "dev", "heldout")}
    stats = {"labelled": counts["labelled"], "agreed": counts["agreed"],
             "agreement_rate": round(counts["agreed"] / counts["labelled"], 4) if counts["labelled"] else None,
             "kinds": per_split}
    return out, stats


def render(rows: list[tuple[str, ...]], header: tuple[str, ...] = HEADER) -> str:
    return "\n".join("\t".join(r) for r in [header, *rows]) + "\n"


def files(raw_dir: Path, blind_dir: Path, remarks_dir: Path) -> dict[str, str]:
    """What the builder writes: file name → text."""
    corpora, stats = build(raw_dir, blind_dir)
    out = {f"{e}.tsv": render(rows) for e, rows in corpora.items()}
    remarks, stats["driving_remarks"] = remarks_of(raw_dir, remarks_dir, corpora["driving"])
    out["driving_remarks.tsv"] = render(remarks, REMARKS_HEADER)
    out["stats.json"] = json.dumps(stats, indent=2) + "\n"
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--raw", type=Path, default=ROOT / "tests" / "data" / "corpus" / "raw")
    parser.add_argument("--blind", type=Path, default=ROOT / "tests" / "data" / "corpus" / "blind")
    parser.add_argument("--remarks", type=Path, default=ROOT / "tests" / "data" / "corpus" / "remarks")
    parser.add_argument("--out", type=Path, default=ROOT / "configs" / "corpus")
    parser.add_argument("--check", action="store_true", help="only compare with what --out holds")
    args = parser.parse_args()
    outputs = files(args.raw, args.blind, args.remarks)
    if args.check:
        stale = [n for n, text in outputs.items()
                 if not (args.out / n).exists() or (args.out / n).read_text(encoding="utf-8") != text]
        if stale:
            raise SystemExit(f"{args.out}: out of date ({', '.join(stale)}); run benchmarks/build_corpus.py")
        print(f"{args.out}: up to date")
        return
    args.out.mkdir(parents=True, exist_ok=True)
    for name, text in outputs.items():
        (args.out / name).write_text(text, encoding="utf-8")
    stats = json.loads(outputs["stats.json"])
    for experiment, s in stats["experiments"].items():
        b = s["blind"]
        agreement = "no blind labels yet" if b["agreement_rate"] is None else \
            f"blind agreement {100 * b['agreement_rate']:.1f}% of {b['labelled']}"
        print(f"{experiment}: {len(s['writers'])} writers, {s['written']} written, {s['kept']} kept "
              f"({agreement}; {b['without_blind_label_kept']} kept without a blind label; "
              f"{s['dropped_duplicates']} duplicates, {s['dropped_two_labels']} with two labels dropped); "
              + ", ".join(f"{k} {v['prompts']}" for k, v in s["splits"].items()))
    r = stats["driving_remarks"]
    print(f"driving remarks: {r['agreed']} of {r['labelled']} sorted alike by both labellers")


if __name__ == "__main__":
    main()
