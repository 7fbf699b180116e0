"""The few-shot LLM extractor's demonstrations: examples as (text, label), and how the ones
nearest a prompt are found (word overlap, or the sentence embedding)."""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from chatmpc_plugins.extractors.embedding import load_embedder


@dataclass(frozen=True)
class Demo:
    text: str
    label: str


class _Lexical:
    """TF-IDF cosine over lower-cased words: retrieval with no model at all."""

    def __init__(self, texts: Sequence[str]) -> None:
        docs = [self._words(t) for t in texts]
        vocab = sorted({w for d in docs for w in d})
        self.index = {w: i for i, w in enumerate(vocab)}
        df = np.zeros(len(vocab))
        for d in docs:
            for w in set(d):
                df[self.index[w]] += 1
        self.idf = np.log((1 + len(docs)) / (1 + df)) + 1.0
        self.matrix = np.stack([self._vector(d) for d in docs]) if docs else np.zeros((0, len(vocab)))

    @staticmethod
    def _words(text: str) -> list[str]:
        return re.findall(r"[a-z']+", text.lower())

    def _vector(self, words: Sequence[str]) -> np.ndarray:
        v = np.zeros(len(self.index))
        for w in words:
            if w in self.index:
                v[self.index[w]] += 1.0
        v *= self.idf
        n = np.linalg.norm(v)
        return v / n if n else v

    def similarities(self, text: str) -> np.ndarray:
        return self.matrix @ self._vector(self._words(text))


class _Embedding:
    """Cosine similarity of sentence embeddings."""

    def __init__(self, texts: Sequence[str], model_ref: str, context) -> None:
        self.model = load_embedder(model_ref, context, field="embedder", packages=True)
        self.matrix = self.model.encode(list(texts))

    def similarities(self, text: str) -> np.ndarray:
        q = self.model.encode([text])[0]
        return self.matrix @ q


def _one_line(text: str) -> str:
    """A prompt on one line, so a user's line break cannot forge an 'Intent:' line."""
    return " ".join(text.split())
