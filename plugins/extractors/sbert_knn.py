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

``aspect`` (the bundled configs' choice) learns the direction from data instead: one model,
the sentence model's top layers tuned on labelled prompts, scores every parameter of a prompt
(``aspect/``). ``knn`` (the paper's) and ``logreg`` (one classifier over the embedding) remain
selectable, for comparison. Everything about the domain comes from the intents file; the negation cues are
English function words (``sbert/lexicon.py``), the classifiers are in ``sbert/classifiers.py``,
the built-in out-of-scope prompts in ``sbert/data/out_of_scope.txt``, the sentence model in
``embedding.py`` (shared with ``fewshot_llm``).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from chatmpc_core import Intent, IntentExtractor, hookimpl
from chatmpc_core.api.errors import ComponentError
from chatmpc_core.language.quantities import reads_targets
from chatmpc_core.language.intents import combine, direction_question, load_intents, load_out_of_scope, understood
from chatmpc_plugins.extractors import embedding
from chatmpc_plugins.extractors.embedding import (  # noqa: F401  (the plugin's public names)
    DEFAULT_MODEL,
    INSTALL_HINT,
    Embedder,
    EmbeddingCache,
    SentenceEmbedder,
    default_cache_dir,
)
from chatmpc_plugins.extractors.sbert.classifiers import Classifier, Factored, FitCache, FlatLogReg, Knn, TrainingSet
from chatmpc_plugins.extractors.sbert.signs import signed_terms, word_pairs  # noqa: F401
from chatmpc_plugins.extractors.sbert.lexicon import FUNCTION_WORDS, stem, tokens
from chatmpc_plugins.extractors.sbert.params import SbertKnnParams
from chatmpc_plugins.extractors.sbert.parts import naming_clauses, report_clauses, split

DATA = Path(__file__).parent / "sbert" / "data"
_ASKING_ABOUT = frozenset("is are was were does do did what where which who whose when how".split())
_SAME_THING = frozenset("it it's he he's she she's they they're which that who one".split())


# --- the extractor ---------------------------------------------------------------------------------


def read_prompts(path: Path) -> list[str]:
    """One prompt per line; blank lines and ``#`` comments skipped."""
    lines = path.read_text(encoding="utf-8").splitlines()
    return [line.strip() for line in lines if line.strip() and not line.lstrip().startswith("#")]


def load_embedder(params: SbertKnnParams, context) -> SentenceEmbedder:
    """The sentence model the parameters name (the packaged default when ``model`` is unset)."""
    return embedding.load_embedder(params.model, context, params.device, field="model")



@reads_targets  # numbers in a prompt become targets (chatmpc_core.language.quantities)
class SbertKnnExtractor(IntentExtractor):
    Params = SbertKnnParams

    PART_EMBEDDING = False
    """Give each part's own embedding a vote in its direction (costs a forward pass)."""

    CLAUSE_CONFIDENCE = 0.75
    """A clause found to report a place of its own, besides the prompt's, is this sure of it: a
    second obstacle that is not there is worse than one that is missed."""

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
        self.embedder = embedder or load_embedder(params, context)
        folder = context.resolve(params.cache_dir) if params.cache_dir else default_cache_dir()
        self.aspect = None
        if params.classifier == "aspect":  # aspect/: one learned model scores every parameter
            from chatmpc_plugins.extractors.aspect.classifier import AspectClassifier

            builtin = read_prompts(DATA / "out_of_scope.txt")
            self.aspect = AspectClassifier(
                self.intents, path, self.embedder, params, builtin, self._out_of_scope_texts(params, context, False),
                [context.resolve(p) for p in params.training_data],
                (folder / "aspect" if params.cache_dir else folder.parent / "aspect") if params.cache else None)
            self.build_seconds = time.perf_counter() - start
            return
        none_texts = self._out_of_scope_texts(params, context)
        own_none = load_out_of_scope(path) if params.out_of_scope else []  # never dropped below
        cache = EmbeddingCache(folder if params.cache else None)
        texts = [x for i in self.intents for x in i.examples]
        labels = np.array([n for n, i in enumerate(self.intents) for _ in i.examples])
        vectors = cache.get(self.embedder, texts + none_texts + own_none)
        embeddings = vectors[: len(texts)]
        none_vectors = vectors[len(texts): len(texts) + len(none_texts)]
        own_vectors = vectors[len(texts) + len(none_texts):]
        if len(none_texts):
            # Everyday requests that an intent file covers (a speed intent, say) must not be
            # learned as out of scope.
            keep = (none_vectors @ embeddings.T).max(axis=1) < self.NONE_OVERLAP
            none_texts = [t for t, k in zip(none_texts, keep) if k]
            none_vectors = none_vectors[keep]
        if own_none:
            none_texts = none_texts + own_none
            none_vectors = np.vstack([none_vectors.reshape(-1, embeddings.shape[1]), own_vectors])
        self.examples = embeddings
        none_vectors = none_vectors.reshape(-1, embeddings.shape[1])
        words = getattr(self.embedder, "dictionary", None)  # a test's stand-in may have none
        data = TrainingSet(self.intents, texts, labels, embeddings, none_texts, none_vectors,
                           words() if callable(words) else frozenset(),
                           FitCache(folder / "fits") if params.cache else None)
        self.mentions = None
        if params.classifier == "knn":
            self.classifier: Classifier = Knn(data, params.k)
        elif params.classifier == "logreg":
            self.classifier = FlatLogReg(data)
        else:
            self.classifier = Factored(data)
            if params.parts:
                self.mentions = self.classifier.mentions
        self.build_seconds = time.perf_counter() - start

    @property
    def trainable(self) -> bool:
        return self.aspect is not None

    def train(self, force: bool = False) -> dict:
        """The aspect model: trained anew with ``force``; where it comes from (shipped, cache,
        trained)."""
        if self.aspect is None:
            return super().train(force)
        return self.aspect.train(force)

    @staticmethod
    def _out_of_scope_texts(params: SbertKnnParams, context, builtin: bool = True) -> list[str]:
        texts = read_prompts(DATA / "out_of_scope.txt") if params.out_of_scope and builtin else []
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
        if self.aspect is not None:
            return self.aspect.extract(prompt)
        e = self.embedder.encode([prompt])[0]
        similarity = float((self.examples @ e).max())
        p, p_none = self.classifier.scores(prompt, e)
        if similarity < self.params.min_similarity:
            return Intent.not_understood(prompt, float(p.max(initial=0.0)))
        if self.mentions is not None:
            parts = split(prompt, self.mentions, self.classifier.vocab.speller)
            if parts:
                return self._several(prompt, parts, p, p_none)
            # The clauses that name each group's object, read once for the three checks below.
            named = naming_clauses(prompt, self.mentions, self.classifier.vocab.speller)
            torn = self._contradiction(named)
            if torn is not None:
                return self._ask(prompt, torn, {}, float(p.max()))
            one = next(iter(named)) if len(named) == 1 else None
            if (one in self.classifier.pairs and self.classifier.says_nothing(prompt)
                    and (p_none < 0.5 or self._only_names(prompt))):
                return self._ask(prompt, self.intents[self.classifier.pairs[one][0]], {}, float(p.max()))  # "The vase."
            p, p_none = self._speaks_of_one(prompt, e, p, p_none, one)
        order = np.argsort(-p)
        best = int(order[0])
        confidence = float(p[best])
        second = float(p[order[1]]) if len(p) > 1 else 0.0
        pair = self._pair_of(best)
        if pair is not None and len(p) > 1 and int(order[1]) in pair:
            # The two directions of one parameter: decide on their shares, or ask.
            group_p = float(p[pair[0]] + p[pair[1]])
            if p_none < group_p and group_p >= self.params.min_confidence:
                if (abs(p[pair[0]] - p[pair[1]]) / group_p < self.params.ask_margin
                        or self.classifier.says_nothing(prompt)):
                    return self._ask(prompt, self.intents[best], {}, group_p)
        if pair is None and isinstance(self.classifier, Factored):
            # Intents that are no opposite pair (places of an obstacle): in scope or not first,
            # then which intent among those in scope; a report may share out its probability
            # between two places and still be no everyday request.
            if p_none >= self.params.max_none:
                return Intent.not_understood(prompt, confidence)
            confidence, second = confidence / (1.0 - p_none), second / (1.0 - p_none)
            # Torn between places, it may report both ("a ladder straight in front and a chap on
            # a bike up ahead to the left").
            several = self._several_reports(prompt) if self.mentions is not None else None
            if several is not None:
                return several
        elif p_none >= confidence:
            return Intent.not_understood(prompt, confidence)
        if confidence < self.params.min_confidence or confidence - second < self.params.min_margin:
            return Intent.not_understood(prompt, confidence)
        return understood(self.intents[best], prompt, confidence)

    def _several_reports(self, prompt: str) -> Intent | None:
        """Reports of things at several places in one prompt ("a truck dead ahead, and a jogger
        on the left"), for intents that are no opposite pair: each clause that tells of
        something of its own (a word besides the places the examples name) is classified alone;
        two or more places found → all of them (one forward pass for the clauses)."""
        clf = self.classifier
        # A clause of its own thing (a word besides the places), not one about the same thing
        # ("..., and it is reversing", "he is stepping off the kerb").
        clauses = [c for c in report_clauses(prompt) if set(c.split()) - clf.place_words - FUNCTION_WORDS
                   and c.split()[0] not in _SAME_THING]
        if len(clauses) < 2:
            return None
        found: dict[int, tuple[int, float]] = {}
        for text, v in zip(clauses, self.embedder.encode(clauses)):
            if float((self.examples @ v).max()) < self.params.min_similarity:
                continue
            q, q_none = clf.scores(text, v)
            i = int(np.argmax(q))
            if q[i] >= self.CLAUSE_CONFIDENCE and q_none < q[i] and self._pair_of(i) is None:
                found.setdefault(int(clf.group_of[i]), (i, float(q[i])))
        if len(found) < 2:
            return None
        matched = [self.intents[i] for i, _ in found.values()]
        return combine(prompt, matched, self.intents, min(c for _, c in found.values()), yielding=False)

    def _only_names(self, prompt: str) -> bool:
        """ "The vase.", "my toy!": an object and nothing else, not even a question about it."""
        words = [w for w in tokens(prompt) if w.isalpha() and w not in ("the", "a", "an", "my", "our", "that", "this", "your")]
        objects = frozenset().union(*self.mentions.values())
        return bool(words) and all(stem(w) in objects for w in words)

    def _speaks_of_one(self, prompt: str, e: np.ndarray, p: np.ndarray, p_none: float, group: int | None):
        """The scores, with the prompt given to the one pair it names when its words say a
        direction clearly (``in_scope_evidence``): the none class knows "what colour is the
        vase?", not every complaint ("you nearly squished my toy!!!"). ``group``: the one group the
        prompt names, or None."""
        clf, threshold = self.classifier, self.params.in_scope_evidence
        if threshold <= 0 or group not in clf.pairs or clf.evidence(prompt, group) < threshold:
            return p, p_none
        words = tokens(prompt)
        if words and words[0] in _ASKING_ABOUT and words[-1] == "?":
            return p, p_none  # "Is the vase real porcelain?": a question about it, the none class decides
        up, down = clf.pairs[group]
        p_up = clf.up(prompt, e, group)
        p = np.zeros_like(p)
        p[up], p[down] = p_up, 1.0 - p_up
        return p, 0.0

    def _contradiction(self, named: dict[int, list[str]]):
        """The intent of a parameter that two clauses move both ways ("keep away from the vase,
        but you can go closer to the vase"), or None; ``named``: the clauses naming each group."""
        clf = self.classifier
        for g, clauses in named.items():
            if g not in clf.pairs or len(clauses) < 2:
                continue
            ups = [clf.up(c, None, g) for c in clauses if clf.evidence(c, g) >= clf.MIN_EVIDENCE]
            m = 0.5 + self.params.ask_margin / 2
            if ups and max(ups) > m and min(ups) < 1 - m:
                return self.intents[clf.pairs[g][0]]
        return None

    def _pair_of(self, intent: int) -> tuple[int, int] | None:
        if not isinstance(self.classifier, Factored):
            return None
        return self.classifier.pairs.get(int(self.classifier.group_of[intent]))

    def _ask(self, prompt: str, intent, known: dict[str, int], confidence: float) -> Intent:
        param = next(k for k, v in intent.marker.items() if v)
        return Intent.asking(prompt, direction_question(param, self.intents, known), confidence)

    def _several(self, prompt: str, parts, p: np.ndarray, p_none: float) -> Intent:
        """A prompt about the objects of several groups: a direction per part, then one marker."""
        clf = self.classifier
        mentioned = sorted({g for part in parts for g in part.groups})
        group_p = {g: float(p[clf.group_of == g].sum()) for g in mentioned}
        speaks = self.params.in_scope_evidence > 0 and all(
            g in clf.pairs and clf.evidence(part.text, g) >= self.params.in_scope_evidence
            for part in parts if not part.bare and part.relation is None for g in part.groups)
        if not speaks and (p_none >= sum(group_p.values()) or p_none >= 0.5):
            return Intent.not_understood(prompt, float(max(group_p.values())))
        # The direction of each part about a pair; a bare part ("... and the toy") takes that of
        # the nearest part before it that says something, else after it.
        ups: list[float | None] = [None] * len(parts)
        plain = [n for n, part in enumerate(parts) if not part.bare and part.relation is None]
        vectors = self.embedder.encode([parts[n].text for n in plain]) if self.PART_EMBEDDING and plain else None
        for k, n in enumerate(plain):
            g = next(iter(parts[n].groups))
            if g in clf.pairs and clf.evidence(parts[n].text, g) >= clf.MIN_EVIDENCE:
                ups[n] = clf.up(parts[n].text, None if vectors is None else vectors[k], g)
        for n, part in enumerate(parts):
            said = [m for m in plain if m != n and ups[m] is not None]
            if (part.bare or (part.echo and ups[n] is None)) and said:
                # "... and the toy", "also the toy, my mum is angry": the direction of the
                # nearest part before it that says one, else after it.
                before = [m for m in said if m < n]
                ups[n] = ups[before[-1] if before else said[0]]
            elif part.relation and ups[n - 1] is not None:  # "more room for the toy, less for the vase"
                ups[n] = ups[n - 1] if part.relation > 0 else 1 - ups[n - 1]
        matched, torn, confidence = [], None, 1.0
        for n, part in enumerate(parts):
            for g in sorted(part.groups):
                members = np.flatnonzero(clf.group_of == g)
                if g in clf.pairs:
                    up_i, down_i = clf.pairs[g]
                    up = ups[n]
                    if up is None or abs(2 * up - 1) < self.params.ask_margin:
                        torn = torn or self.intents[up_i]
                        continue
                    matched.append(self.intents[up_i if up > 0.5 else down_i])
                    confidence = min(confidence, max(up, 1 - up))
                else:
                    matched.append(self.intents[int(members[np.argmax(p[members])])])
        if torn is not None:
            known = {k: v for i in matched for k, v in i.marker.items() if v}
            return self._ask(prompt, torn, known, confidence)
        return combine(prompt, matched, self.intents, confidence)


@hookimpl
def register_extractors(register):
    register("sbert_knn", SbertKnnExtractor)
