"""What sbert_knn keeps between runs: the examples' embeddings and the classifiers fitted on them.

A build on the same examples embeds nothing and fits nothing, so a run after the first imports
no model library (the fake embedder of test_sbert_knn for most tests, the real model for the last).
"""

import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import CONFIGS, write
from chatmpc_plugins.extractors import sbert_knn
from test_sbert_knn import HashedWords, build


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))


def test_example_embeddings_are_cached_on_disk_by_model_and_examples(tmp_path):
    cache = tmp_path / "emb"
    first = HashedWords()
    build(embedder=first, cache=True, cache_dir=str(cache))
    assert first.calls == 1 and len(list(cache.glob("*.npy"))) == 1
    again = HashedWords()
    build(embedder=again, cache=True, cache_dir=str(cache))
    assert again.calls == 0
    other = HashedWords(dim=128)
    other.name = "another-model"
    build(embedder=other, cache=True, cache_dir=str(cache))
    assert other.calls == 1 and len(list(cache.glob("*.npy"))) == 2


def test_a_broken_or_unwritable_cache_only_costs_time(tmp_path):
    cache = tmp_path / "emb"
    build(cache=True, cache_dir=str(cache))
    for f in cache.glob("*.npy"):
        f.write_bytes(b"not an array")
    embedder = HashedWords()
    extractor = build(embedder=embedder, cache=True, cache_dir=str(cache))
    assert embedder.calls == 1 and extractor.extract("Separate from the vase.").understood
    blocked = write(tmp_path / "file", "a file where the cache folder should be")
    assert build(cache=True, cache_dir=str(blocked / "sub")).extract("Separate from the vase.").understood


def test_fitted_classifiers_are_cached_and_read_back_without_sklearn(tmp_path, monkeypatch):
    cache = tmp_path / "emb"
    first = build(cache=True, cache_dir=str(cache))
    fits = sorted((cache / "fits").glob("*.npz"))
    assert len(fits) == 3  # the group model and the two direction models
    prompts = ["Separate from the vase.", "you can get closer to the toy", "what is the weather?"]
    expected = [first.classifier.scores(p, first.embedder.encode([p])[0]) for p in prompts]
    # With scikit-learn unimportable, a build of the same examples still works: nothing is fitted.
    monkeypatch.setitem(sys.modules, "sklearn", None)
    monkeypatch.setitem(sys.modules, "sklearn.linear_model", None)
    again = build(cache=True, cache_dir=str(cache))
    for prompt, (p, p_none) in zip(prompts, expected):
        q, q_none = again.classifier.scores(prompt, again.embedder.encode([prompt])[0])
        np.testing.assert_array_equal(q, p)
        assert q_none == p_none
    monkeypatch.undo()
    # Other training data (another C) is another fit; a broken file is fitted anew.
    build(cache=True, cache_dir=str(cache), classifier="logreg")
    assert len(list((cache / "fits").glob("*.npz"))) == 4
    for f in fits:
        f.write_bytes(b"not a fit")
    rebuilt = build(cache=True, cache_dir=str(cache))
    np.testing.assert_array_equal(rebuilt.classifier.scores(prompts[0], rebuilt.embedder.encode([prompts[0]])[0])[0],
                                  expected[0][0])
    assert all(np.load(f)["coef"].ndim == 2 for f in fits)


def test_without_the_cache_nothing_is_written(tmp_path):
    build(cache=False, cache_dir=str(tmp_path / "emb"))
    assert not (tmp_path / "emb").exists()


def test_the_default_cache_is_in_the_user_cache_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert sbert_knn.default_cache_dir() == tmp_path / "chatmpc" / "embeddings"


def test_a_build_on_cached_examples_imports_no_model_library(tmp_path):
    """The start-up path of a run: examples embedded and classifiers fitted by an earlier run."""
    code = (
        "import sys\n"
        "from chatmpc_core import Context, ParameterSpec\n"
        "from chatmpc_plugins.extractors.sbert_knn import SbertKnnExtractor as E\n"
        f"context = Context(base_dirs=({str(CONFIGS)!r},), parameters=(ParameterSpec('vase', 0.4, 0.01, 1.0), "
        "ParameterSpec('toy', 0.4, 0.01, 1.0)))\n"
        "x = E(E.Params(intents='intents/navigation.yaml'), context)\n"
        "print(x.extract('Separate from the vase.').name, "
        "sorted(m for m in ('torch', 'transformers', 'sentence_transformers', 'sklearn', 'scipy') if m in sys.modules))\n"
    )
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path)}
    runs = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
            for _ in range(2)]
    assert runs[0].stdout.startswith("away_from_vase [") and "'sklearn'" in runs[0].stdout  # it fitted
    assert runs[1].stdout.strip() == "away_from_vase []"
    assert runs[0].stderr == runs[1].stderr == ""
