"""The parameters of the ``sbert_knn`` extractor (its classifiers: ``sbert/classifiers.py``,
``aspect/``)."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field

from chatmpc_core import Params
from chatmpc_core.api.fields import ConfigPath
from chatmpc_plugins.extractors.embedding import DEFAULT_MODEL, INSTALL_HINT


class SbertKnnParams(Params):
    intents: ConfigPath = Field(description="Intents YAML file (relative to the config file).")
    model: str | None = Field(
        None,
        description="Folder of a sentence-transformers model (relative to the config file); "
        f"default: the packaged {DEFAULT_MODEL} ({INSTALL_HINT}).",
    )
    device: str = Field(
        "cpu",
        description="Device the model runs on: on cpu a BERT-family model (the default is one) runs "
        "in NumPy, without torch; other models, or another torch device (cuda, mps), run through "
        "sentence-transformers.",
    )
    classifier: Literal["aspect", "factored", "logreg", "knn"] = Field(
        "factored",
        description="aspect: one model, trained on labelled prompts, scores every parameter -1/0/+1 "
        "(docs/intents.md); factored: group (which parameters) then direction (negation-aware); "
        "logreg: one logistic regression on the embedding; knn: the paper's k-nearest neighbours.",
    )
    training_data: list[ConfigPath] = Field(
        default_factory=list,
        description="Aspect classifier: labelled prompts to learn from besides the intents' examples "
        "(relative to the config file): 'label<TAB>prompt' lines as for eval-intents, or a corpus "
        "file (writer, split, label, prompt) of which the splits in training_splits are read.",
    )
    training_splits: list[str] = Field(
        default_factory=lambda: ["train"], min_length=1,
        description="Aspect classifier: the writer splits of a corpus file in training_data that are "
        "learned from (the bundled configs: train and dev, the splits the settings were chosen on; "
        "never heldout, which measures writers the model never read).",
    )
    train_seed: int = Field(0, description="Aspect classifier: the seed of its training.")
    lexicon_features: int = Field(
        0, ge=0, description="Aspect classifier: also read the lexicon's signed words (sbert/lexicon.py), "
        "hashed into this many dimensions (0: the model reads the prompt alone; compared in docs/intents.md).",
    )
    train_epochs: int | None = Field(
        None, ge=1, description="Aspect classifier: epochs of training (default: the tuned schedule)."
    )
    k: int = Field(5, ge=1, description="Neighbours voting in the knn classifier.")
    out_of_scope: bool = Field(
        True,
        description="Learn a 'none' class from everyday requests the controller cannot act on: "
        "the built-in list and the intents file's own `out_of_scope` (false drops both; "
        "`out_of_scope_examples` still adds yours).",
    )
    out_of_scope_examples: ConfigPath | None = Field(
        None, description="More out-of-scope prompts, one per line (relative to the config file)."
    )
    min_similarity: float = Field(
        0.35, ge=-1, le=1,
        description="Reject a prompt whose cosine similarity to every example is below this.",
    )
    max_none: float = Field(
        0.7, ge=0, le=1,
        description="Factored classifier, intents that are no opposite pair (places): reject when "
        "the out-of-scope class's probability is at least this, else judge the intents' "
        "probabilities among themselves (0.7: the out-of-scope prompts of the evaluation sets "
        "sit above 0.9, the in-scope ones below 0.55).",
    )
    min_confidence: float = Field(
        0.5, ge=0, le=1, description="Reject when the chosen intent's probability is below this."
    )
    min_margin: float = Field(
        0.05, ge=0, le=1,
        description="Reject when the best and second-best intents' probabilities differ by less.",
    )
    parts: bool = Field(
        True,
        description="Cut a prompt that names the objects of several groups into parts and set "
        "every component it speaks of (factored classifier).",
    )
    ask_margin: float = Field(
        0.1, ge=0, le=1,
        description="Ask back instead of guessing when a parameter's two directions are closer "
        "than this (difference of their shares of the probability).",
    )
    in_scope_evidence: float = Field(
        2.0, ge=0,
        description="A prompt that names one object of a pair of opposite intents and whose words "
        "say a direction this strongly (the direction model's summed word weights) is in scope, "
        "whatever the none class says (\"you nearly squished my toy!!!\"); 0 turns this off.",
    )
    cache: bool = Field(
        True,
        description="Keep the examples' embeddings, and the classifiers fitted or trained on them, on "
        "disk between runs (a run on the same examples neither embeds, fits nor trains them again).",
    )
    cache_dir: Path | None = Field(
        None,
        description="Folder for that cache, relative to the config file "
        "(default: chatmpc/embeddings in the user's cache folder; the aspect classifier's trained "
        "models go to chatmpc/aspect there, or to aspect/ in this folder).",
    )
