"""``sbert_knn`` with ``classifier: aspect``: the training set of an intents file, the model for
it (shipped, cached or trained on first use), and the answer to each prompt."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from chatmpc_core import Intent
from chatmpc_core.api.errors import ComponentError
from chatmpc_core.language.intents import IntentSpec, load_out_of_scope
from chatmpc_plugins.extractors.aspect import data
from chatmpc_plugins.extractors.aspect.decide import answer
from chatmpc_plugins.extractors.aspect.store import Obtained, TrainingOff, model_identity, obtain
from chatmpc_plugins.extractors.aspect.training import Settings
from chatmpc_plugins.extractors.bert import BertEncoder, Unsupported

def encoder_of(embedder) -> BertEncoder:
    """The NumPy BERT encoder behind a sentence embedder (the aspect model tunes its layers)."""
    inner = getattr(embedder, "_encoder", None)
    if isinstance(inner, BertEncoder):
        return inner
    folder = getattr(embedder, "folder", None)
    try:
        if folder is None:
            raise Unsupported(f"a sentence model without a folder ({type(embedder).__name__})")
        return BertEncoder(Path(folder))
    except (Unsupported, OSError, ValueError) as exc:
        raise ComponentError(
            f"classifier 'aspect' needs a BERT-family sentence model run in NumPy on the cpu device ({exc})",
            "classifier") from None


def training_rows(intents: Sequence[IntentSpec], aspects: Sequence[data.Aspect], intents_path: Path,
                  builtin_none: Sequence[str], extra_none: Sequence[str], labelled: Sequence[Path],
                  out_of_scope: bool, settings: Settings, splits: Sequence[str] = (data.TRAIN_SPLIT,)) -> list[data.Row]:
    rows = data.from_intents(intents, aspects)
    none = list(data.without_aspect_words(builtin_none, aspects)) if out_of_scope else []
    none += load_out_of_scope(intents_path) if out_of_scope else []
    rows += data.out_of_scope_rows([*none, *extra_none], aspects)
    for path in labelled:
        rows += data.read_labelled(path, intents, aspects, "training_data", splits)
    rows = data.unique(rows)
    rows = rows + data.joined(rows, min(settings.joined, len(rows) // 2), settings.seed)
    return rows + data.misspelled(rows, settings.typos, settings.seed) if settings.typos else rows


class AspectClassifier:
    """Scores every parameter of a prompt at once and answers (``decide.answer``)."""

    def __init__(self, intents: Sequence[IntentSpec], intents_path: Path, embedder, params,
                 builtin_none: Sequence[str], extra_none: Sequence[str], labelled: Sequence[Path],
                 cache: Path | None) -> None:
        self.intents = list(intents)
        self.params = params
        self.aspects = data.aspects_of(intents)
        self.settings = Settings(seed=params.train_seed, lexicon_features=params.lexicon_features,
                                 **({"epochs": params.train_epochs, "min_steps": 0} if params.train_epochs else {}))
        self.encoder = encoder_of(embedder)
        for path in labelled:
            if not path.is_file():
                raise ComponentError(f"training data not found: {path}", "training_data")
        self.rows = training_rows(intents, self.aspects, intents_path, builtin_none, extra_none, labelled,
                                  params.out_of_scope, self.settings, params.training_splits)
        self.label = intents_path.stem
        self.cache = cache
        self.identity = model_identity(self.encoder.folder)
        self.trained_now = False
        self._use(self._obtain(force=False))

    def _obtain(self, force: bool) -> Obtained:
        try:
            got = obtain(self.encoder, self.aspects, self.rows, self.settings, self.label, self.cache,
                         self.identity, force)
        except ImportError as exc:
            raise ComponentError(f"the intents of {self.label} have no trained model yet, and {exc}",
                                 "classifier") from None
        except TrainingOff as exc:
            raise ComponentError(f"{exc}; run chatmpc train-intents on this config", "classifier") from None
        self.trained_now = self.trained_now or got.source == "trained"
        return got

    def _use(self, got: Obtained) -> None:
        self.obtained = got
        self.reader = got.model.reader(self.encoder, [a.phrase for a in self.aspects])

    def train(self, force: bool = False) -> dict:
        """Train anew with ``force`` (unless this build just did); say where the model is from."""
        if force and not self.trained_now:
            self._use(self._obtain(force=True))
        got = self.obtained
        return {"source": got.source, "path": str(got.path) if got.path else None,
                "seconds": round(got.seconds, 2), "rows": len(self.rows),
                "aspects": [a.name for a in self.aspects], "key": got.model.meta.get("key"),
                "training_seconds": got.model.meta.get("seconds")}

    def probabilities(self, prompts: Sequence[str]):
        return self.reader.probabilities(prompts)

    def extract(self, prompt: str) -> Intent:
        probs = self.reader.probabilities([prompt])[0]
        return answer(prompt, probs, self.aspects, self.intents, self.params.min_confidence,
                      self.params.ask_margin)
