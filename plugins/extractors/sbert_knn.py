"""Sentence-embedding extractor (paper §V-A, §V-B): embed the prompt, classify it, or reject it.

The paper embeds a prompt with Sentence-BERT and gives the embedding to a k-nearest-neighbours
classifier trained on a few example prompts per intent. That gets the *object* of a prompt right
and its *direction* wrong: "you can get closer to the vase" and "you are too close to the vase"
are neighbours in embedding space. The default classifier (``factored``) therefore takes two
decisions:

* which parameters the prompt is about (the *group*: intents that move the same parameters),
  by logistic regression on the embedding plus the words of the prompt, with a ``none`` group
  trained on everyday requests the controller cannot act on;
* within a group of two opposite intents, which way, by logistic regression on the prompt's
  content words with the sign each word takes under negation ("too close", "no need to be
  careful"), shared by all such pairs, so what one object's examples teach carries over to the
  others; an embedding model votes too, with a small weight.

``knn`` (the paper's) and ``logreg`` (one classifier over the embedding) remain selectable, for
comparison. Everything about the domain comes from the intents file; the negation cues are
English function words (``sbert/lexicon.py``), the classifiers are in ``sbert/classifiers.py``,
the built-in out-of-scope prompts in ``sbert/data/out_of_scope.txt``, the sentence model in
``embedding.py`` (shared with ``fewshot_llm``).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field

from chatmpc_core import Intent, IntentExtractor, Params, hookimpl
from chatmpc_core.errors import ComponentError
from chatmpc_core.intents import load_intents, understood
from chatmpc_plugins.extractors import embedding
from chatmpc_plugins.extractors.embedding import (  # noqa: F401  (the plugin's public names)
    DEFAULT_MODEL,
    INSTALL_HINT,
    Embedder,
    EmbeddingCache,
    SentenceEmbedder,
    default_cache_dir,
)
from chatmpc_plugins.extractors.sbert.classifiers import Classifier, Factored, FlatLogReg, Knn, TrainingSet
from chatmpc_plugins.extractors.sbert.lexicon import signed_terms, stem, word_pairs  # noqa: F401

DATA = Path(__file__).parent / "sbert" / "data"


class SbertKnnParams(Params):
    intents: Path = Field(description="Intents YAML file (relative to the config file).")
    model: str | None = Field(
        None,
        description="Folder of a sentence-transformers model (relative to the config file); "
        f"default: the packaged {DEFAULT_MODEL} ({INSTALL_HINT}).",
    )
    device: str = Field("cpu", description="Torch device the model runs on.")
    classifier: Literal["factored", "logreg", "knn"] = Field(
        "factored",
        description="factored: group (which parameters) then direction (negation-aware); "
        "logreg: one logistic regression on the embedding; knn: the paper's k-nearest neighbours.",
    )
    k: int = Field(5, ge=1, description="Neighbours voting in the knn classifier.")
    out_of_scope: bool = Field(
        True, description="Learn a 'none' class from everyday requests the controller cannot act on."
    )
    out_of_scope_examples: Path | None = Field(
        None, description="More out-of-scope prompts, one per line (relative to the config file)."
    )
    min_similarity: float = Field(
        0.5, ge=-1, le=1,
        description="Reject a prompt whose cosine similarity to every example is below this.",
    )
    min_confidence: float = Field(
        0.5, ge=0, le=1, description="Reject when the chosen intent's probability is below this."
    )
    min_margin: float = Field(
        0.05, ge=0, le=1,
        description="Reject when the best and second-best intents' probabilities differ by less.",
    )
    cache: bool = Field(True, description="Keep the examples' embeddings on disk between runs.")
    cache_dir: Path | None = Field(
        None,
        description="Folder for that cache, relative to the config file "
        "(default: chatmpc/embeddings in the user's cache folder).",
    )


# --- the extractor ---------------------------------------------------------------------------------


def read_prompts(path: Path) -> list[str]:
    """One prompt per line; blank lines and ``#`` comments skipped."""
    lines = path.read_text(encoding="utf-8").splitlines()
    return [line.strip() for line in lines if line.strip() and not line.lstrip().startswith("#")]


def load_embedder(params: SbertKnnParams, context) -> SentenceEmbedder:
    """The sentence model the parameters name (the packaged default when ``model`` is unset)."""
    return embedding.load_embedder(params.model, context, params.device, field="model")



class SbertKnnExtractor(IntentExtractor):
    Params = SbertKnnParams

    NONE_OVERLAP = 0.5
    """Out-of-scope examples this similar to an intent's example are dropped."""

    def __init__(self, params: SbertKnnParams, context, embedder: Embedder | None = None) -> None:
        super().__init__(params, context)
        start = time.perf_counter()
        path = context.resolve(params.intents)
        if not path.exists():
            raise ComponentError(f"intents file not found: {path}", "intents")
        self.intents = load_intents(path, [p.name for p in context.parameters])
        missing = [i.name for i in self.intents if not i.examples]
        if missing:
            raise ComponentError(
                f"{path}: intent(s) {', '.join(missing)} have no examples to learn from", "intents"
            )
        none_texts = self._out_of_scope_texts(params, context)
        self.embedder = embedder or load_embedder(params, context)
        folder = context.resolve(params.cache_dir) if params.cache_dir else default_cache_dir()
        cache = EmbeddingCache(folder if params.cache else None)
        texts = [x for i in self.intents for x in i.examples]
        labels = np.array([n for n, i in enumerate(self.intents) for _ in i.examples])
        vectors = cache.get(self.embedder, texts + none_texts)
        embeddings, none_vectors = vectors[: len(texts)], vectors[len(texts):]
        if len(none_texts):
            # Everyday requests that an intent file covers (a speed intent, say) must not be
            # learned as out of scope.
            keep = (none_vectors @ embeddings.T).max(axis=1) < self.NONE_OVERLAP
            none_texts = [t for t, k in zip(none_texts, keep) if k]
            none_vectors = none_vectors[keep]
        self.examples = embeddings
        none_vectors = none_vectors.reshape(-1, embeddings.shape[1])
        data = TrainingSet(self.intents, texts, labels, embeddings, none_texts, none_vectors)
        if params.classifier == "knn":
            self.classifier: Classifier = Knn(data, params.k)
        elif params.classifier == "logreg":
            self.classifier = FlatLogReg(data)
        else:
            self.classifier = Factored(data)
        self.build_seconds = time.perf_counter() - start

    @staticmethod
    def _out_of_scope_texts(params: SbertKnnParams, context) -> list[str]:
        texts = read_prompts(DATA / "out_of_scope.txt") if params.out_of_scope else []
        if params.out_of_scope_examples is not None:
            path = context.resolve(params.out_of_scope_examples)
            try:
                texts += read_prompts(path)
            except OSError as exc:
                raise ComponentError(f"cannot read {path}: {exc.strerror}", "out_of_scope_examples") from None
        return texts

    def extract(self, prompt: str) -> Intent:
        if not prompt.strip():
            return Intent.not_understood(prompt)
        e = self.embedder.encode([prompt])[0]
        similarity = float((self.examples @ e).max())
        p, p_none = self.classifier.scores(prompt, e)
        order = np.argsort(-p)
        best = int(order[0])
        confidence = float(p[best])
        second = float(p[order[1]]) if len(p) > 1 else 0.0
        if (
            similarity < self.params.min_similarity
            or p_none >= confidence
            or confidence < self.params.min_confidence
            or confidence - second < self.params.min_margin
        ):
            return Intent.not_understood(prompt, confidence)
        return understood(self.intents[best], prompt, confidence)


@hookimpl
def register_extractors(register):
    register("sbert_knn", SbertKnnExtractor)
