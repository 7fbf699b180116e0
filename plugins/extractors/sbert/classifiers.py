"""The classifiers behind sbert_knn: factored (group × direction), a flat logistic regression,
and the paper's k nearest neighbours. Each scores a prompt from its text and its embedding."""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from chatmpc_core.language.intents import IntentSpec
from chatmpc_plugins.extractors.sbert.lexicon import stem, tokens
from chatmpc_plugins.extractors.sbert.signs import Vocabulary
from chatmpc_plugins.extractors.sbert.parts import mention_words


@dataclass(frozen=True)
class Linear:
    """A fitted logistic regression kept as matrices: a prompt costs one product, no sklearn call."""

    coef: np.ndarray
    intercept: np.ndarray

    MAX_ITER = 2000

    @classmethod
    def fit(cls, X: np.ndarray, y: np.ndarray, C: float, cache: "FitCache | None" = None) -> "Linear":
        """Logistic regression (scikit-learn's, L2 penalty ``C``); with ``cache``, a fit of the
        very same data is read back instead (no scikit-learn import, no fitting)."""
        if cache is not None:
            return cache.fit(X, y, C)
        from sklearn.linear_model import LogisticRegression

        model = LogisticRegression(C=C, max_iter=cls.MAX_ITER).fit(X, y)
        return cls(model.coef_.astype(np.float32), model.intercept_.astype(np.float32))

    def logits(self, x: np.ndarray) -> np.ndarray:
        return self.coef @ x + self.intercept

    def proba(self, x: np.ndarray) -> np.ndarray:
        z = self.logits(x)
        if z.shape[0] == 1:  # binary: the probability of the second class
            p = 1.0 / (1.0 + np.exp(-z[0]))
            return np.array([1.0 - p, p])
        z = np.exp(z - z.max())
        return z / z.sum()


class FitCache:
    """Fitted regressions on disk, keyed by their training data (features, labels, C) and the
    scikit-learn version: building an extractor on the same examples again reads them back.
    Any trouble reading or writing means fitting anew."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder

    @staticmethod
    def _version() -> str:
        from importlib import metadata

        try:
            return metadata.version("scikit-learn")
        except metadata.PackageNotFoundError:
            return "none"

    def key(self, X: np.ndarray, y: np.ndarray, C: float) -> str:
        h = hashlib.sha1(repr((X.shape, X.dtype.str, y.shape, float(C), Linear.MAX_ITER, self._version())).encode())
        h.update(np.ascontiguousarray(X).tobytes())
        h.update(np.ascontiguousarray(y, dtype=np.int64).tobytes())
        return h.hexdigest()

    def fit(self, X: np.ndarray, y: np.ndarray, C: float) -> Linear:
        path = self.folder / f"{self.key(X, y, C)}.npz"
        try:
            with np.load(path) as saved:
                return Linear(saved["coef"], saved["intercept"])
        except (OSError, ValueError, KeyError):
            pass
        fitted = Linear.fit(X, y, C)
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
            np.savez(tmp, coef=fitted.coef, intercept=fitted.intercept)
            tmp.replace(path)
        except OSError:
            pass  # a read-only or full disk costs build time, nothing else
        return fitted


@dataclass
class TrainingSet:
    intents: list[IntentSpec]
    texts: list[str]
    labels: np.ndarray
    """Index into ``intents`` per example."""
    embeddings: np.ndarray
    none_texts: list[str]
    none_embeddings: np.ndarray
    dictionary: frozenset[str] = frozenset()
    """Words known to be spelt right (the sentence model's word list), for the speller."""
    fits: FitCache | None = None
    """Where fitted regressions are kept between builds (None: fit every time)."""


class Classifier(Protocol):
    def scores(self, text: str, e: np.ndarray) -> tuple[np.ndarray, float]:
        """Probability of each intent, and of 'none' (out of scope)."""


def _support(intent: IntentSpec) -> tuple[str, ...]:
    return tuple(sorted(p for p, sign in intent.marker.items() if sign))


def _opposite(a: IntentSpec, b: IntentSpec) -> bool:
    return _support(a) == _support(b) and all(a.marker[p] == -b.marker[p] for p in _support(a))


class Factored:
    """Group (which parameters) × direction (which sign), both logistic regressions.

    The constants were chosen on the development sets and by cross-validation over the
    examples (docs/intents.md)."""

    EMBEDDING_WEIGHT = 3.0  # the embedding block's scale next to the 0/1 word features
    C_GROUP = 10.0
    C_DIRECTION = 10.0
    C_DIRECTION_EMBEDDING = 10.0
    EMBEDDING_VOTE = 0.3  # share of the embedding model in the direction's log-odds
    GROUP_WORD_PAIRS = True
    DROP_OBJECT_WORDS = True
    MIN_EVIDENCE = 0.2  # below this the words name no direction: ask rather than guess

    def __init__(self, data: TrainingSet) -> None:
        self.n = len(data.intents)
        self.vocab = Vocabulary(data.texts, data.dictionary)
        supports = [_support(i) for i in data.intents]
        self.groups = list(dict.fromkeys(supports))
        self.group_of = np.array([self.groups.index(s) for s in supports])
        example_group = self.group_of[data.labels]
        self.example_group = example_group
        # The words naming a group's object say which object, not which way: left out of the
        # direction, so a part of a prompt is judged by what it says about its object.
        self.mentions = mention_words(data.texts, example_group.tolist())
        mention_stems = frozenset().union(*self.mentions.values())
        # Words that say where, in any group: in at least a fifth of its examples ("left",
        # "front", "ahead"). A clause of nothing else reports no thing of its own.
        words_of = [{w for w in tokens(t) if w.isalpha()} for t in data.texts]  # each example's words, once
        self.place_words = frozenset(
            w for g in set(example_group.tolist())
            for mine in [[ws for ws, h in zip(words_of, example_group) if h == g]]
            for w in set().union(*mine)
            if sum(w in ws for ws in mine) >= 0.2 * len(mine)
        )
        self.vocab.speller.anchors = frozenset(w for ws in words_of for w in ws if stem(w) in mention_stems)
        self._object_words = frozenset().union(*self.mentions.values()) if self.DROP_OBJECT_WORDS else frozenset()

        X = np.vstack([
            self._group_features(t, e)
            for t, e in zip([*data.texts, *data.none_texts], np.vstack([data.embeddings, data.none_embeddings]))
        ])
        y = np.r_[example_group, np.full(len(data.none_texts), len(self.groups))]
        self.group_model = Linear.fit(X, y, self.C_GROUP, data.fits) if len(set(y.tolist())) > 1 else None
        self.has_none = bool(data.none_texts)

        # Two intents that move the same parameters in opposite ways form a pair, its "up" side
        # the one raising the first parameter; all pairs share one direction model. Any other
        # group of several intents gets a classifier of its own.
        self.pairs: dict[int, tuple[int, int]] = {}
        self.within: dict[int, tuple[np.ndarray, Linear]] = {}
        texts = np.array(data.texts, dtype=object)
        for g, support in enumerate(self.groups):
            members = np.flatnonzero(self.group_of == g)
            if len(members) == 2 and _opposite(*(data.intents[m] for m in members)):
                up = members[0] if data.intents[members[0]].marker[support[0]] > 0 else members[1]
                self.pairs[g] = (int(up), int(members[0] + members[1] - up))
            elif len(members) > 1:
                sel = example_group == g
                X = np.vstack([self._within_features(t, e) for t, e in zip(texts[sel], data.embeddings[sel])])
                self.within[g] = (members, Linear.fit(X, data.labels[sel], self.C_DIRECTION, data.fits))
        self.pair_slot = {g: j for j, g in enumerate(self.pairs)}
        self.centres = {g: data.embeddings[example_group == g].mean(axis=0) for g in self.pairs}
        if self.pairs:
            sel = np.isin(example_group, list(self.pairs))
            groups, labels = example_group[sel], data.labels[sel]
            y = np.array([int(label == self.pairs[g][0]) for g, label in zip(groups, labels)])
            words = np.vstack([self._direction_features(t, g) for t, g in zip(texts[sel], groups)])
            centred = data.embeddings[sel] - np.vstack([self.centres[g] for g in groups])
            self.direction_words = Linear.fit(words, y, self.C_DIRECTION, data.fits)
            self.direction_embedding = Linear.fit(centred, y, self.C_DIRECTION_EMBEDDING, data.fits)

    def _group_features(self, text: str, e: np.ndarray) -> np.ndarray:
        parts = [self.EMBEDDING_WEIGHT * e, self.vocab.vector(text, signed=False, terms=self.vocab.plain_terms(text))]
        if self.GROUP_WORD_PAIRS:
            parts.append(self.vocab.pair_vector(text))
        return np.concatenate(parts)

    def _direction_features(self, text: str, group: int) -> np.ndarray:
        # A block shared by all pairs for what their words have in common, and one per pair for
        # what a word means only there.
        terms = [(t, s) for t, s in self.vocab.terms(text) if t not in self._object_words]
        words = self.vocab.vector(text, signed=True, terms=terms)
        blocks = [np.zeros_like(words)] * len(self.pairs)
        blocks[self.pair_slot[group]] = words
        return np.concatenate([words, *blocks])

    def _within_features(self, text: str, e: np.ndarray) -> np.ndarray:
        return np.concatenate([self.vocab.vector(text, signed=True), e])

    def _up(self, text: str, e: np.ndarray | None, group: int) -> float:
        """P(the pair's "up" side | prompt); ``e`` None: from the words alone."""
        z = self.direction_words.logits(self._direction_features(text, group))[0]
        if e is not None:
            z = (1 - self.EMBEDDING_VOTE) * z + self.EMBEDDING_VOTE * self.direction_embedding.logits(e - self.centres[group])[0]
        return float(1.0 / (1.0 + np.exp(-np.clip(float(z), -50.0, 50.0))))  # no overflow on odd prompts

    up = _up

    def says_nothing(self, text: str) -> bool:
        """True when ``text`` has no word but its object's ("the vase.")."""
        return all(t in self._object_words for t, _ in self.vocab.terms(text))

    def evidence(self, text: str, group: int) -> float:
        """How much the words of ``text`` say about the direction in ``group`` (sum of their
        weights' magnitudes, the object's words left out): near 0 for "the vase."."""
        x = self._direction_features(text, group)
        return float(np.abs(self.direction_words.coef[0] * x).sum())

    def scores(self, text: str, e: np.ndarray) -> tuple[np.ndarray, float]:
        if self.group_model is None:
            group_p = np.ones(1)
        else:
            group_p = self.group_model.proba(self._group_features(text, e))
        p = np.zeros(self.n)
        for g in range(len(self.groups)):
            if g in self.pairs:
                up, down = self.pairs[g]
                p_up = self._up(text, e, g)
                p[up], p[down] = group_p[g] * p_up, group_p[g] * (1 - p_up)
            elif g in self.within:
                members, model = self.within[g]
                p[members] = group_p[g] * model.proba(self._within_features(text, e))
            else:
                p[self.group_of == g] = group_p[g]
        p_none = float(group_p[-1]) if self.has_none and self.group_model is not None else 0.0
        return p, p_none


class FlatLogReg:
    """One logistic regression over the intents (and 'none') on the embedding alone."""

    C = 10.0

    def __init__(self, data: TrainingSet) -> None:
        self.n = len(data.intents)
        X = np.vstack([data.embeddings, data.none_embeddings])
        y = np.r_[data.labels, np.full(len(data.none_texts), self.n)]
        self.classes = sorted(set(y.tolist()))
        self.model = Linear.fit(X, y, self.C, data.fits) if len(self.classes) > 1 else None

    def scores(self, text: str, e: np.ndarray) -> tuple[np.ndarray, float]:
        full = np.zeros(self.n + 1)
        full[self.classes] = self.model.proba(e) if self.model else 1.0
        return full[: self.n], float(full[self.n])


class Knn:
    """The paper's classifier: the k nearest examples by cosine vote, weighted by similarity."""

    def __init__(self, data: TrainingSet, k: int) -> None:
        self.n = len(data.intents)
        self.vectors = np.vstack([data.embeddings, data.none_embeddings])
        self.labels = np.r_[data.labels, np.full(len(data.none_texts), self.n)]
        self.k = min(k, len(self.labels))

    def scores(self, text: str, e: np.ndarray) -> tuple[np.ndarray, float]:
        sims = self.vectors @ e
        near = np.argsort(-sims)[: self.k]
        votes = np.bincount(self.labels[near], weights=np.maximum(sims[near], 1e-6), minlength=self.n + 1)
        votes = votes / votes.sum()
        return votes[: self.n], float(votes[self.n])
