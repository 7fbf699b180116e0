"""The aspect classifier of sbert_knn: trained reproducibly, kept under the hash of what it learned
from, retrained when that changes, trained for a user's own intents file, and what it answers.

Every test here runs the real packaged all-MiniLM-L6-v2 (in NumPy). Training sets are tiny (two
pets, a few dozen prompts) and trained once per module where they can be shared.
"""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from conftest import CONFIGS, write
from chatmpc_core import Context, Intent, ParameterSpec
from chatmpc_core.api.errors import ComponentError
from chatmpc_core.cli.app import app
from chatmpc_core.language.intents import load_intents
from chatmpc_plugins.extractors.aspect import data
from chatmpc_plugins.extractors.aspect.decide import answer
from chatmpc_plugins.extractors.aspect.model import AspectModel
from chatmpc_plugins.extractors.sbert_knn import SbertKnnExtractor

PETS = (ParameterSpec("cat", 0.4, 0.01, 1.0), ParameterSpec("dog", 0.4, 0.01, 1.0))
PETS_INTENTS = """
intents:
  closer_to_cat:
    description: Allowing the robot closer to the cat
    marker: {cat: 1}
    examples:
      - "You can come closer to the cat."
      - "No need to be so careful around the cat."
      - "You are too far from the cat."
      - "The cat does not mind, go near it."
      - "Stop avoiding the cat so much."
      - "You may pass right by the cat."
  away_from_cat:
    description: Keeping more distance from the cat
    marker: {cat: -1}
    examples:
      - "Keep away from the cat."
      - "You are too close to the cat."
      - "Give the cat more room."
      - "You nearly hit the cat!"
      - "Please stay far from the cat."
      - "Be careful around the cat."
  closer_to_dog:
    description: Allowing the robot closer to the dog
    marker: {dog: 1}
    examples:
      - "You can come closer to the dog."
      - "No need to be so careful around the dog."
      - "You are too far from the dog."
      - "The dog does not mind, go near it."
      - "Stop avoiding the dog so much."
      - "You may pass right by the dog."
  away_from_dog:
    description: Keeping more distance from the dog
    marker: {dog: -1}
    examples:
      - "Keep away from the dog."
      - "You are too close to the dog."
      - "Give the dog more room."
      - "You nearly hit the dog!"
      - "Please stay far from the dog."
      - "Be careful around the dog."
out_of_scope: ["What colour is the cat?", "Is the dog asleep?", "The cat is called Tom."]
"""
PETS_LABELLED = """cat=-1,dog=+1\tKeep away from the cat, but you can go closer to the dog.
cat=+1,dog=-1\tYou can pass near the cat while the dog needs more room.
none\tWhere is the dog's ball?
"""


def pets_extractor(folder, seed=0, epochs=15, cache=True, **params):
    """An extractor for the pets intents in ``folder`` (its model kept in folder/cache)."""
    intents = folder / "pets.yaml"
    if not intents.exists():
        write(intents, PETS_INTENTS)
    return SbertKnnExtractor(
        SbertKnnExtractor.Params(intents=str(intents), classifier="aspect", train_seed=seed,
                                 train_epochs=epochs, cache=cache, cache_dir=str(folder / "cache"), **params),
        Context(base_dirs=(folder,), parameters=PETS),
    )


@pytest.fixture(scope="module")
def pets(tmp_path_factory):
    folder = tmp_path_factory.mktemp("pets")
    return folder, pets_extractor(folder)


# --- training: reproducible, kept, retrained when its data change --------------------------------


def test_a_users_intents_file_with_other_objects_trains_and_answers(pets):
    folder, extractor = pets
    assert extractor.train()["source"] == "trained"
    assert extractor.train()["aspects"] == ["cat", "dog"]
    assert extractor.extract("Keep away from the cat.").marker == {"cat": -1}
    assert extractor.extract("You can come closer to the dog.").marker == {"dog": 1}
    lost = extractor.extract("What is the weather like tomorrow?")
    assert not lost.understood and lost.marker == {}


def test_the_same_seed_gives_the_same_predictions(pets, tmp_path):
    folder, first = pets
    again = pets_extractor(folder, cache=False)  # trained anew, not read back
    assert again.train()["source"] == "trained"
    prompts = ["Keep away from the cat.", "the dog is fine", "hello there"]
    assert np.array_equal(first.aspect.probabilities(prompts), again.aspect.probabilities(prompts))
    other = pets_extractor(folder, seed=1, cache=False)
    assert not np.array_equal(first.aspect.probabilities(prompts), other.aspect.probabilities(prompts))


def test_a_kept_model_is_read_back_and_changed_data_retrain(pets):
    folder, first = pets
    kept = pets_extractor(folder)
    account = kept.train()
    assert account["source"] == "cache" and account["key"] == first.train()["key"]
    assert AspectModel.load(folder / "cache" / "aspect" / account["path"].rsplit("/", 1)[1]).meta["key"] == account["key"]
    # The user's own labelled prompts are part of what it learns from: a new key, trained anew.
    write(folder / "mine.tsv", PETS_LABELLED)
    more = pets_extractor(folder, training_data=[str(folder / "mine.tsv")])
    assert more.train()["source"] == "trained" and more.train()["key"] != account["key"]
    assert more.train()["rows"] > account["rows"]


def test_train_intents_retrains_on_request_and_refuses_extractors_that_learn_nothing(pets, tmp_path):
    folder, _ = pets
    config = write(folder / "pets_config.yaml", f"""
extends: chatmpc:navigation_base.yaml
environment:
  obstacles:
    - {{name: cat, center: [-1.0, -3.0], radius: 0.5}}
    - {{name: dog, center: [-3.0, -1.0], radius: 0.5}}
extractor: {{type: sbert_knn, intents: pets.yaml, classifier: aspect, train_epochs: 15, cache_dir: cache,
            training_data: []}}
""")
    runner = CliRunner()
    kept = runner.invoke(app, ["train-intents", str(config), "--json"])
    assert kept.exit_code == 0, kept.output
    assert json.loads(kept.output)["source"] == "cache"
    regex = runner.invoke(app, ["train-intents", str(CONFIGS / "navigation_env_a_regex.yaml")])
    assert regex.exit_code == 2 and "learns no model" in regex.output


def test_training_data_must_exist(pets):
    folder, _ = pets
    with pytest.raises(ComponentError, match="training data not found"):
        pets_extractor(folder, training_data=[str(folder / "nowhere.tsv")])


# --- the training set -----------------------------------------------------------------------------


def test_labelled_files_and_corpus_files_give_one_sign_per_aspect(tmp_path):
    intents = load_intents(write(tmp_path / "pets.yaml", PETS_INTENTS))
    aspects = data.aspects_of(intents)
    assert [(a.name, a.phrase, a.signs) for a in aspects] == [("cat", "cat", (-1, 1)), ("dog", "dog", (-1, 1))]
    plain = data.read_labelled(write(tmp_path / "mine.tsv", PETS_LABELLED), intents, aspects, "training_data")
    assert [r.signs for r in plain] == [(-1, 1), (1, -1), (0, 0)]
    corpus = write(tmp_path / "corpus.tsv", "writer\tsplit\tlabel\tprompt\n"
                   "w1\ttrain\tcat=-1\tMind the cat.\nw2\tdev\tdog=+1\tGo near the dog.\n"
                   "w3\ttrain\taway_from_dog\tThe dog bites.\nw4\ttrain\tvase=-1\tMind the vase.\n")
    rows = data.read_labelled(corpus, intents, aspects, "training_data")
    # Only the train split; a parameter these intents do not move is 0 for all of theirs.
    assert [(r.text, r.signs) for r in rows] == [("Mind the cat.", (-1, 0)), ("The dog bites.", (0, -1)),
                                                 ("Mind the vase.", (0, 0))]
    both = data.read_labelled(corpus, intents, aspects, "training_data", ("train", "dev"))
    assert [r.text for r in both] == ["Mind the cat.", "Go near the dog.", "The dog bites.", "Mind the vase."]
    with pytest.raises(ComponentError, match="no labelled prompts in split heldout"):
        data.read_labelled(corpus, intents, aspects, "training_data", ("heldout",))


def test_joined_prompts_speak_of_two_aspects_with_both_labels():
    rows = [data.Row("Keep away from the cat.", (-1, 0)), data.Row("Go near the dog.", (0, 1)),
            data.Row("Nice weather.", (0, 0)), data.Row("The cat is fine.", (1, 0))]
    out = data.joined(rows, 20, seed=3)
    assert out and out == data.joined(rows, 20, seed=3)
    for r in out:
        assert sum(1 for s in r.signs if s) in (1, 2)
        assert r.text not in {x.text for x in rows}
    assert not [r for r in out if "cat" in r.text.lower() and r.text.lower().count("cat") > 1]


def test_misspelled_copies_keep_labels_and_slip_one_letter_a_word():
    rows = [data.Row("Keep away from the cat.", (-1, 0)), data.Row("Go near the dog.", (0, 1)),
            data.Row("Nice weather.", (0, 0)), data.Row("ok", (1, 1))]
    out = data.misspelled(rows, 1.0, seed=4)
    assert out == data.misspelled(rows, 1.0, seed=4) and out != data.misspelled(rows, 1.0, seed=5)
    original = {r.signs: r.text for r in rows}
    assert [r.signs for r in out] == [(-1, 0), (0, 1), (0, 0)]  # "ok" has no word of three letters
    for r in out:
        a, b = original[r.signs].split(), r.text.split()
        assert len(a) == len(b) and sum(x != y for x, y in zip(a, b)) >= 1
        for x, y in zip(a, b):  # one slip a word: a letter dropped, doubled, swapped or struck next door
            assert x[0] == y[0] and abs(len(x) - len(y)) <= 1
    assert data.misspelled(rows, 0.0, seed=4) == []
    assert set(data.NEIGHBOURS["g"]) == set("fhtyvb") and set(data.NEIGHBOURS["q"]) == set("wa")


def test_a_step_budget_cuts_the_last_epoch_short():
    from chatmpc_plugins.extractors.aspect.training import Settings

    assert Settings(epochs=8, batch=32).total_steps(6400) == 1600
    assert Settings(epochs=8, batch=32, max_steps=1000).total_steps(6400) == 1000
    assert Settings(epochs=8, batch=32, max_steps=5000).total_steps(6400) == 1600
    assert Settings(epochs=1, batch=32, min_steps=300).total_steps(320) == 300


# --- answers: markers, questions, not understood --------------------------------------------------


def _p(*rows):
    return np.array(rows, dtype=float)


def test_answers_combine_ask_and_reject(tmp_path):
    intents = load_intents(write(tmp_path / "pets.yaml", PETS_INTENTS))
    aspects = data.aspects_of(intents)
    both = answer("x", _p([0.9, 0.05, 0.05], [0.02, 0.08, 0.9]), aspects, intents, 0.5, 0.1)
    assert both.understood and both.marker == {"cat": -1, "dog": 1} and "cat" in both.description
    torn = answer("x", _p([0.45, 0.1, 0.45], [0.9, 0.05, 0.05]), aspects, intents, 0.5, 0.1)
    assert isinstance(torn, Intent) and torn.clarification is not None and not torn.understood
    assert all(o.marker.get("dog") == -1 for o in torn.clarification.options)  # the settled part kept
    still = answer("x", _p([0.1, 0.8, 0.1], [0.2, 0.7, 0.1]), aspects, intents, 0.5, 0.1)
    assert not still.understood and still.clarification is None


def test_a_sign_no_intent_gives_is_never_answered():
    intents = load_intents(write_places())
    aspects = data.aspects_of(intents)
    assert [a.signs for a in aspects] == [(1,), (1,)]
    # P(-1) is high but no intent lowers a place: it counts as standing still.
    got = answer("x", _p([0.7, 0.2, 0.1], [0.05, 0.15, 0.8]), aspects, intents, 0.5, 0.1)
    assert got.marker == {"right": 1}


def write_places():
    import tempfile
    from pathlib import Path

    folder = Path(tempfile.mkdtemp())
    return write(folder / "places.yaml", """
intents:
  left: {marker: {left: 1}, examples: [Something on the left.]}
  right: {marker: {right: 1}, examples: [Something on the right.]}
""")


def test_a_progress_bar_only_on_a_terminal(monkeypatch):
    import io
    import sys

    from chatmpc_plugins.extractors.aspect.store import terminal_progress

    monkeypatch.setattr(sys, "stderr", io.StringIO())
    assert terminal_progress("pets") is None  # a pipe, a log, a test: nothing drawn

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    monkeypatch.setattr(sys, "stderr", Terminal())
    bar = terminal_progress("pets")
    assert bar is not None
    bar("reading the prompts", 0.5)
    bar("training, epoch 1/1", 1.0)  # completes and stops the bar


def test_training_can_be_switched_off(tmp_path, monkeypatch):
    from chatmpc_plugins.extractors.aspect.store import NO_TRAINING

    monkeypatch.setenv(NO_TRAINING, "1")
    with pytest.raises(ComponentError, match="training is off"):
        pets_extractor(tmp_path)
