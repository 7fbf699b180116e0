"""The aspect model in NumPy: the sentence model with its top layers tuned, and one attention
head that scores every aspect of a prompt as −1, 0 or +1.

The prompt is read once: the packaged encoder's lower layers as they are, its top
``tuned_layers`` replaced by the tuned ones. For each aspect, ``heads`` attention queries, made
from the aspect's own words as the untuned model reads them (their mean state), pick out the
tokens that speak of it; each query's score of a token is its dot product with the token's
state plus a learned multiple of the token's cosine similarity to the aspect's words (where
the prompt names it). The pooled states of every query, the prompt's mean state and the
aspect's vector go through a one-hidden-layer MLP to three logits (−1, 0, +1). Every aspect
shares the head, so what the examples of one teach carries over to the others.
"""

from __future__ import annotations

import copy
import io
import json
import math
import zlib
from pathlib import Path
from typing import Sequence

import numpy as np

from chatmpc_plugins.extractors.bert import BertEncoder, gelu
from chatmpc_plugins.extractors.bert import _Layer as Layer

FORMAT = 2
"""Version of the saved file's layout (part of every cache key)."""
LAYER_FIELDS = ("qkv", "qkv_bias", "out", "out_bias", "norm1_weight", "norm1_bias", "up", "up_bias",
                "down", "down_bias", "norm2_weight", "norm2_bias")
HEAD_FIELDS = ("query_weight", "query_bias", "similarity", "hidden_weight", "hidden_bias",
               "output_weight", "output_bias")
SIGNS = (-1, 0, 1)
"""The order of the three logits."""


def _quantised(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A matrix as int8 codes and one float16 scale per column (its largest magnitude / 127)."""
    scale = (np.abs(w).max(axis=0) / 127.0).astype(np.float16)
    safe = np.where(scale > 0, scale.astype(np.float32), 1.0)
    return np.clip(np.rint(w / safe), -127, 127).astype(np.int8), scale


def _dequantised(codes: np.ndarray, scale: np.ndarray) -> np.ndarray:
    return codes.astype(np.float32) * scale.astype(np.float32)


def _read(saved, name: str) -> np.ndarray:
    if f"{name}.int8" in saved:
        return _dequantised(saved[f"{name}.int8"], saved[f"{name}.scale"])
    return saved[name]


def lexicon_vector(text: str, size: int) -> np.ndarray:
    """The lexicon's signed words of ``text`` (``sbert/lexicon.py``: negation, excess, contact,
    reports), each hashed to one of ``size`` dimensions with its sign."""
    from chatmpc_plugins.extractors.sbert.signs import signed_terms

    v = np.zeros(size, dtype=np.float32)
    for term, sign in signed_terms(text):
        v[zlib.crc32(term.encode()) % size] += sign
    return v


def layer_arrays(layer: Layer) -> dict[str, np.ndarray]:
    """A BERT layer's weights by the names this file keeps them under."""
    return {
        "qkv": layer.qkv, "qkv_bias": layer.qkv_bias, "out": layer.out, "out_bias": layer.out_bias,
        "norm1_weight": layer.norm1[0], "norm1_bias": layer.norm1[1], "up": layer.up,
        "up_bias": layer.up_bias, "down": layer.down, "down_bias": layer.down_bias,
        "norm2_weight": layer.norm2[0], "norm2_bias": layer.norm2[1],
    }


def _layer(arrays: dict[str, np.ndarray]) -> Layer:
    a = {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in arrays.items()}
    return Layer(qkv=a["qkv"], qkv_bias=a["qkv_bias"], out=a["out"], out_bias=a["out_bias"],
                 norm1=(a["norm1_weight"], a["norm1_bias"]), up=a["up"], up_bias=a["up_bias"],
                 down=a["down"], down_bias=a["down_bias"], norm2=(a["norm2_weight"], a["norm2_bias"]))


def lower(encoder: BertEncoder, tuned_layers: int) -> BertEncoder:
    """The encoder without its top ``tuned_layers``: the states the tuned layers read."""
    out = copy.copy(encoder)
    out.layers = list(encoder.layers[: len(encoder.layers) - tuned_layers])
    return out


def aspect_vectors(encoder: BertEncoder, phrases: Sequence[str]) -> tuple[np.ndarray, list[np.ndarray]]:
    """Each aspect's words as the untuned model reads them: the mean state of the phrase's
    tokens (special tokens included), and the unit-length states of its words alone."""
    means, words = [], []
    for phrase in phrases:
        states = encoder.token_states([phrase])
        n = int(states.mask[0].sum())
        hidden = states.hidden[0, :n].astype(np.float32)
        means.append(hidden.mean(axis=0))
        inner = hidden[1:-1] if n > 2 else hidden
        words.append(inner / np.maximum(np.linalg.norm(inner, axis=1, keepdims=True), 1e-12))
    return np.stack(means).astype(np.float32), words


class AspectModel:
    """Tuned layers, head weights and what they were trained on (``meta``)."""

    def __init__(self, layers: list[dict[str, np.ndarray]], head: dict[str, np.ndarray], meta: dict) -> None:
        self.layers = [{k: np.asarray(v, dtype=np.float32) for k, v in layer.items()} for layer in layers]
        self.head = {k: np.asarray(v, dtype=np.float32) for k, v in head.items()}
        self.meta = meta
        self.heads = int(self.head["similarity"].shape[0])

    # --- files ---------------------------------------------------------------------------------

    def save(self, path: Path) -> None:
        """The tuned layers' matrices as int8 with a float16 scale per output column, every other
        weight as float16 (a quarter and a half of the size; the model is evaluated on these, see
        :meth:`rounded`), meta as JSON."""
        arrays = {}
        for n, layer in enumerate(self.layers):
            for k, v in layer.items():
                if v.ndim == 2:
                    codes, scale = _quantised(v)
                    arrays[f"layer{n}.{k}.int8"], arrays[f"layer{n}.{k}.scale"] = codes, scale
                else:
                    arrays[f"layer{n}.{k}"] = v.astype(np.float16)
        arrays.update({f"head.{k}": v.astype(np.float16) for k, v in self.head.items()})
        arrays["meta"] = np.frombuffer(json.dumps(self.meta, sort_keys=True).encode(), dtype=np.uint8)
        buffer = io.BytesIO()
        np.savez_compressed(buffer, **arrays)
        path.write_bytes(buffer.getvalue())

    @classmethod
    def load(cls, path: Path) -> "AspectModel":
        """The model saved at ``path``; ValueError when the file is not one."""
        try:
            with np.load(path, allow_pickle=False) as saved:
                meta = json.loads(bytes(saved["meta"]).decode())
                if meta.get("format") != FORMAT:
                    raise ValueError(f"format {meta.get('format')!r}, expected {FORMAT}")
                layers = [{k: _read(saved, f"layer{n}.{k}") for k in LAYER_FIELDS} for n in range(int(meta["tuned_layers"]))]
                head = {k: saved[f"head.{k}"] for k in HEAD_FIELDS}
        except (OSError, KeyError, TypeError, json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise ValueError(f"{path.name}: not an aspect model ({type(exc).__name__}: {exc})") from None
        return cls(layers, head, meta)

    def rounded(self) -> "AspectModel":
        """The model as :meth:`save` keeps it (int8 and float16 weights)."""
        half = lambda v: v.astype(np.float16).astype(np.float32)  # noqa: E731
        layers = [{k: _dequantised(*_quantised(v)) if v.ndim == 2 else half(v) for k, v in layer.items()}
                  for layer in self.layers]
        return AspectModel(layers, {k: half(v) for k, v in self.head.items()}, dict(self.meta))

    # --- scoring -------------------------------------------------------------------------------

    def reader(self, encoder: BertEncoder, phrases: Sequence[str]) -> "Reader":
        return Reader(self, encoder, phrases)

    def scores(self, hidden: np.ndarray, mask: np.ndarray, means: np.ndarray, words: list[np.ndarray],
               lexicon: np.ndarray | None = None) -> np.ndarray:
        """Logits (batch, aspects, 3) from the tuned top layer's token states (and, for a model
        trained with them, the prompts' lexicon vectors)."""
        h = self.head
        batch, length, dim = hidden.shape
        m = mask.astype(np.float32)
        unit = hidden / np.maximum(np.linalg.norm(hidden, axis=-1, keepdims=True), 1e-12)
        # Each token's similarity to the aspect's closest word: (batch, aspects, tokens).
        near = np.stack([(unit @ w.T).max(axis=-1) for w in words], axis=1)
        mean = (hidden * m[..., None]).sum(axis=1) / np.maximum(m.sum(axis=1, keepdims=True), 1.0)
        queries = (means @ h["query_weight"].T + h["query_bias"]).reshape(len(words), self.heads, dim)
        logits = np.einsum("qkd,btd->bqkt", queries, hidden) / math.sqrt(dim)
        logits = logits + h["similarity"][None, None, :, None] * near[:, :, None, :]
        logits = np.where(m[:, None, None, :] > 0, logits, -np.inf)
        logits = np.exp(logits - logits.max(axis=-1, keepdims=True))
        weights = logits / logits.sum(axis=-1, keepdims=True)
        pooled = np.einsum("bqkt,btd->bqkd", weights, hidden).reshape(batch, len(words), self.heads * dim)
        features = np.concatenate([pooled, np.broadcast_to(mean[:, None, :], (batch, len(words), dim)),
                                   np.broadcast_to(means[None], (batch, len(words), dim))], axis=-1)
        if lexicon is not None:
            features = np.concatenate([features, np.broadcast_to(lexicon[:, None, :], (batch, len(words), lexicon.shape[1]))], axis=-1)
        inner = gelu(features @ h["hidden_weight"].T + h["hidden_bias"])
        return (inner @ h["output_weight"].T + h["output_bias"]).astype(np.float32)


class Reader:
    """A model bound to the encoder and the aspects it scores: prompt → probabilities."""

    def __init__(self, model: AspectModel, encoder: BertEncoder, phrases: Sequence[str]) -> None:
        self.model = model
        self.means, self.words = aspect_vectors(encoder, phrases)
        self.encoder = copy.copy(encoder)
        tuned = [_layer(layer) for layer in model.layers]
        self.encoder.layers = list(encoder.layers[: len(encoder.layers) - len(tuned)]) + tuned

    def probabilities(self, texts: Sequence[str]) -> np.ndarray:
        """(texts, aspects, 3): P(−1), P(0), P(+1) of every aspect, one forward pass for all."""
        states = self.encoder.token_states(list(texts))
        size = int(self.model.meta.get("lexicon_features", 0))
        lexicon = np.stack([lexicon_vector(t, size) for t in texts]) if size else None
        z = self.model.scores(states.hidden, states.mask, self.means, self.words, lexicon)
        z = np.exp(z - z.max(axis=-1, keepdims=True))
        return z / z.sum(axis=-1, keepdims=True)
