"""The corpus: merged from the writers' files and the blind labels (benchmarks/build_corpus.py),
committed under configs/corpus, split by writer, read by eval-intents one split at a time."""

import hashlib
import importlib.util
import json

import pytest
from typer.testing import CliRunner

from conftest import CONFIGS, ROOT, write
from chatmpc_core.api.errors import ConfigError
from chatmpc_core.cli.app import app
from chatmpc_core.language.evaluation import read_dataset

spec = importlib.util.spec_from_file_location("build_corpus", ROOT / "benchmarks" / "build_corpus.py")
build_corpus = importlib.util.module_from_spec(spec)
spec.loader.exec_module(build_corpus)

CORPUS = CONFIGS / "corpus"


def test_labels_are_normalised():
    assert build_corpus.normalise("vase=-1, toy=1") == "toy=+1,vase=-1"
    assert build_corpus.normalise("front=+1,left_front=+1") == "front=+1,left_front=+1"
    assert build_corpus.normalise("None") == "none"
    with pytest.raises(ValueError):
        build_corpus.normalise("vase=2")


def test_blind_disagreements_are_dropped_duplicates_kept_once_in_the_scored_split(tmp_path):
    raw, blind = tmp_path / "raw", tmp_path / "blind"
    write(raw / "w04_navigation.tsv", "vase=-1\tMind the vase.\ntoy=1\tGo near the toy.\nnone\tHello!\n"
                                      "toy=-1\tCareful, toy.\n")
    write(raw / "w85_navigation.tsv", "none\thello!\nvase=1,toy=-1\tVase fine, toy not.\n")
    write(raw / "w02_navigation.tsv", "toy=-1\tCareful, toy.\nvase=+1\tMind the vase.\n")
    write(blind / "w04_navigation.tsv", "1\tvase=-1\n2\ttoy=-1\n3\tnone\n")  # line 2 disagrees; 4 unlabelled
    write(raw / "w04_driving.tsv", "front=+1\tCar ahead.\n")
    corpora, stats = build_corpus.build(raw, blind)
    rows = corpora["navigation"]
    assert ("w04", "train", "toy=+1", "Go near the toy.") not in rows
    # "Hello!" is in the held-out split (w85) too: kept there only.
    assert [r for r in rows if r[3].lower() == "hello!"] == [("w85", "heldout", "none", "hello!")]
    assert ("w85", "heldout", "toy=-1,vase=+1", "Vase fine, toy not.") in rows
    # One prompt with two labels (w04 vase=-1, w02 vase=+1) is dropped everywhere.
    assert not [r for r in rows if r[3] == "Mind the vase."]
    assert [r for r in rows if r[3] == "Careful, toy."] == [("w02", "dev", "toy=-1", "Careful, toy.")]
    s = stats["experiments"]["navigation"]
    assert s["blind"] == {"writers_with_blind_labels": ["w04"], "labelled": 3, "agreed": 2,
                          "disagreed_dropped": 1, "agreement_rate": round(2 / 3, 4),
                          "without_blind_label_kept": 5}
    assert s["dropped_two_labels"] == 2 and s["dropped_duplicates"] == 2
    text = build_corpus.render(rows)
    assert text.splitlines()[0] == "writer\tsplit\tlabel\tprompt"


def test_remarks_keep_the_kind_both_labellers_gave_and_question_the_rest(tmp_path):
    raw, remarks = tmp_path / "raw", tmp_path / "remarks"
    write(raw / "w37_driving.tsv", "none\tA truck behind us.\nfront=+1\tCar ahead.\nnone\tRoad's open.\n"
                                   "none\tNice song.\nnone\tCows in a field.\n")
    write(remarks / "A" / "w37_driving_none.tsv", "1\tbehind\n3\tclear\n4\tother\n5\tfar\n")
    write(remarks / "B" / "w37_driving_none.tsv", "1\tBehind\n3\tgone\n4\tother\n5\tfield\n")
    rows = [("w37", "heldout", "none", "A truck behind us."), ("w37", "heldout", "front=+1", "Car ahead."),
            ("w37", "heldout", "none", "Road's open."), ("w37", "heldout", "none", "Nice song."),
            ("w37", "heldout", "none", "Cows in a field.")]
    out, stats = build_corpus.remarks_of(raw, remarks, rows)
    assert out == [("w37", "heldout", "behind", "A truck behind us."), ("w37", "heldout", "?", "Road's open."),
                   ("w37", "heldout", "other", "Nice song."), ("w37", "heldout", "?", "Cows in a field.")]
    assert stats["labelled"] == 4 and stats["agreed"] == 2
    assert stats["kinds"]["heldout"] == {"?": 2, "behind": 1, "other": 1}


def _digest(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


def test_the_committed_corpus_is_what_the_builder_writes():
    # Compared by digest: a failure must not print prompts of the held-out writers.
    data = ROOT / "tests" / "data" / "corpus"
    written = build_corpus.files(data / "raw", data / "blind", data / "remarks")
    assert set(written) == {"navigation.tsv", "driving.tsv", "driving_remarks.tsv", "stats.json"}
    for name, text in written.items():
        committed = _digest((CORPUS / name).read_text(encoding="utf-8"))
        assert committed == _digest(text), f"{name} is stale: run python benchmarks/build_corpus.py"


def test_the_corpus_is_large_wide_and_split_by_writer():
    # Each round brings held-out writers no earlier round scored, and the rounds are numbered on.
    rounds = list(build_corpus.FORMER_HELDOUT.values())
    assert list(build_corpus.FORMER_HELDOUT) == list(range(1, len(rounds) + 1))
    assert all(not (set(a) & set(b)) for i, a in enumerate(rounds) for b in rounds[i + 1:] + [build_corpus.HELDOUT])
    stats = json.loads((CORPUS / "stats.json").read_text(encoding="utf-8"))
    for name in ("navigation", "driving"):
        s = stats["experiments"][name]
        assert len(s["writers"]) >= 19 and s["kept"] >= 3000 and s["out_of_scope_share"] >= 0.25
        writers = [set(s["splits"][sp]["writers"]) for sp in ("train", "dev", "heldout")]
        assert not (writers[0] & writers[1] or writers[0] & writers[2] or writers[1] & writers[2])
        assert writers[2] == set(build_corpus.HELDOUT) and writers[1] == set(build_corpus.DEV)
        # Earlier rounds' held-out writers were scored once, at their round's end; they train since.
        assert set().union(*build_corpus.FORMER_HELDOUT.values()) <= writers[0]


def test_a_corpus_file_is_read_one_split_at_a_time(tmp_path):
    path = write(tmp_path / "c.tsv", "writer\tsplit\tlabel\tprompt\nw1\ttrain\tvase=-1\tMind the vase.\n"
                                     "w2\tdev\tnone\tHello.\nw3\theldout\ttoy=+1\tGo near the toy.\n")
    assert [s.prompt for s in read_dataset(path)] == ["Mind the vase.", "Hello.", "Go near the toy."]
    assert [s.prompt for s in read_dataset(path, split="dev")] == ["Hello."]
    assert [s.marker for s in read_dataset(path, split="train,heldout")] == [{"vase": -1}, {"toy": 1}]
    with pytest.raises(ConfigError, match="no labelled prompts in split nowhere"):
        read_dataset(path, split="nowhere")
    plain = write(tmp_path / "p.tsv", "none\tHello.\n")
    with pytest.raises(ConfigError, match="has no 'writer"):
        read_dataset(plain, split="dev")
    broken = write(tmp_path / "b.tsv", "writer\tsplit\tlabel\tprompt\nw1\ttrain\tvase=-1\n")
    with pytest.raises(ConfigError, match=r"b.tsv:2: expected .writer<TAB>split"):
        read_dataset(broken)


def test_eval_intents_scores_a_split_of_a_corpus_file(tmp_path):
    path = write(tmp_path / "c.tsv", "writer\tsplit\tlabel\tprompt\nw1\ttrain\tvase=-1\tKeep away from the vase.\n"
                                     "w2\tdev\tnone\tPut on some music.\nw2\tdev\taway_from_vase\tSeparate from the vase.\n")
    config = CONFIGS / "navigation_env_a_regex.yaml"
    result = CliRunner().invoke(app, ["eval-intents", str(config), str(path), "--split", "dev", "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    assert report["counts"] == {"prompts": 2, "in_scope": 1, "out_of_scope": 1}
    assert report["dataset"].endswith("c.tsv (dev)")
