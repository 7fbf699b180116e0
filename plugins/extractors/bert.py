"""A BERT sentence encoder in NumPy: a sentence-transformers folder read without torch.

A sentence-transformers model of the BERT family (``all-MiniLM-L6-v2``, the default, is one) is a
tokenizer, a transformer encoder and a pooling step. Loading it through sentence-transformers
imports torch, transformers and scikit-learn, seconds before the first prompt is read. This
module runs the same computation from the same files: ``tokenizer.json`` through ``tokenizers``,
the weights mapped from ``model.safetensors`` as NumPy arrays (only the pages a prompt needs are
read), the pooling that the folder's ``modules.json`` and pooling config name. It reproduces the
sentence-transformers embeddings to float32 rounding (the tests compare both on the packaged
model).

A folder this encoder cannot run exactly (another architecture, a Dense module, weights only in
PyTorch's format, ...) raises :class:`Unsupported` with the reason; the caller then falls back
to sentence-transformers (``embedding.py``).
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

POOLING_MODES = ("cls", "max", "mean", "mean_sqrt_len_tokens")
"""The pooling modes computed here (several are concatenated in the config's order)."""

_LEGACY_POOLING_KEYS = {
    "pooling_mode_cls_token": "cls",
    "pooling_mode_max_tokens": "max",
    "pooling_mode_mean_tokens": "mean",
    "pooling_mode_mean_sqrt_len_tokens": "mean_sqrt_len_tokens",
    "pooling_mode_weightedmean_tokens": "weightedmean",
    "pooling_mode_lasttoken": "lasttoken",
}


class Unsupported(Exception):
    """The folder holds a model this encoder does not run; the message says why."""


@dataclass(frozen=True)
class TokenStates:
    """The encoder's last layer for a batch of texts, padded to the longest."""

    hidden: np.ndarray
    """(batch, tokens, dim) float32: the last hidden state of every token."""
    mask: np.ndarray
    """(batch, tokens) int64: 1 for a real token (special tokens included), 0 for padding."""
    ids: np.ndarray
    """(batch, tokens) int64: the token ids (the padding id past each text's end)."""


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ValueError(f"cannot read {path.name}: {exc}") from None


_SAFETENSORS_DTYPES = {"F32": "<f4", "F16": "<f2", "F64": "<f8", "I64": "<i8", "I32": "<i4"}  # little-endian


def read_safetensors(path: Path) -> dict[str, np.ndarray]:
    """The tensors of a ``.safetensors`` file as read-only arrays mapped from it (nothing is
    read until used). The format: an 8-byte little-endian header length, a JSON header giving
    each tensor's dtype, shape and byte range, then the data."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            length = int.from_bytes(f.read(8), "little")
            if not 0 < length <= size - 8:
                raise ValueError("bad header length")
            header = json.loads(f.read(length))
        if not isinstance(header, dict):
            raise ValueError("the header is not a JSON object")
        data = np.memmap(path, dtype=np.uint8, mode="r", offset=8 + length) if size > 8 + length else None
        tensors: dict[str, np.ndarray] = {}
        for name, spec in header.items():
            if name == "__metadata__":
                continue
            dtype = _SAFETENSORS_DTYPES.get(spec["dtype"])
            start, end = spec["data_offsets"]
            shape = tuple(int(n) for n in spec["shape"])
            if dtype is None:
                raise Unsupported(f"tensors of type {spec['dtype']}")
            if not 0 <= start <= end <= size - 8 - length or end - start != np.dtype(dtype).itemsize * math.prod(shape):
                raise ValueError(f"tensor {name} lies outside the file")
            tensors[name] = (data[start:end] if end > start else np.zeros(0, np.uint8)).view(dtype).reshape(shape)
        return tensors
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"cannot read {path.name}: {exc}") from None


def _module_type(entry: dict) -> str:
    return str(entry.get("type", "")).rsplit(".", 1)[-1]


def _pooling_modes(config: dict) -> tuple[str, ...]:
    mode = config.get("pooling_mode")
    if mode is None:
        modes = tuple(m for key, m in _LEGACY_POOLING_KEYS.items() if config.get(key, False)) or ("mean",)
    else:
        modes = (mode,) if isinstance(mode, str) else tuple(mode)
    unknown = [m for m in modes if m not in POOLING_MODES]
    if unknown:
        raise Unsupported(f"pooling mode {unknown[0]!r}")
    if config.get("include_prompt", True) is False:
        raise Unsupported("pooling that leaves out a prompt")
    return modes


# --- the exact GELU ---------------------------------------------------------------------------------
# BERT's GELU is x·Φ(x) with the normal distribution's Φ, i.e. the error function, which NumPy
# lacks (and scipy's is a scalar loop, slower than the rest of the layer). Here
# erfc(a) = t·exp(P(t) - a²) with t = 1/(1 + a/2) for a = |z| ≤ 6 (past 6, erfc is below 2e-17),
# where P is a degree-10 polynomial fitted once, by least squares at Chebyshev nodes, to
# log(erfc(a)/t) + a² computed with math.erfc: its error is about 1e-9, far under float32's
# rounding, and it costs a few vectorised passes over the layer.

_ERFC_LIMIT = 6.0
_ERFC_DEGREE = 10


@functools.cache
def _erfc_coefficients() -> tuple[float, ...]:
    low = 1.0 / (1.0 + 0.5 * _ERFC_LIMIT)
    nodes = 400
    t = low + (1.0 - low) * 0.5 * (1.0 - np.cos(np.pi * (np.arange(nodes) + 0.5) / nodes))
    a = (1.0 / t - 1.0) / 0.5
    target = np.log(np.array([math.erfc(v) for v in a]) / t) + a * a
    return tuple(float(c) for c in np.polynomial.polynomial.polyfit(t, target, _ERFC_DEGREE))


def _erfc_abs(a: np.ndarray) -> np.ndarray:
    """erfc(a) for a ≥ 0, float64 (erfc is tiny past the limit: there it is erfc(6))."""
    a = np.minimum(a, _ERFC_LIMIT)
    t = 1.0 / (1.0 + 0.5 * a)
    coefficients = _erfc_coefficients()
    poly = np.full_like(t, coefficients[-1])
    for c in coefficients[-2::-1]:
        poly *= t
        poly += c
    poly -= a * a
    return t * np.exp(poly)


def erf(z: np.ndarray) -> np.ndarray:
    """The error function, elementwise, in float64 (absolute error about 1e-9)."""
    z = np.asarray(z, dtype=np.float64)
    return np.sign(z) * (1.0 - _erfc_abs(np.abs(z)))


_GELU_CHUNK = 1 << 16
"""Elements computed at a time: the dozen passes over a chunk stay in the CPU's cache (four
times faster than passes over a whole layer)."""


def gelu(x: np.ndarray) -> np.ndarray:
    """x·Φ(x), the exact GELU (not the tanh approximation), in x's dtype."""
    flat = np.ascontiguousarray(x).reshape(-1)
    out = np.empty_like(flat)
    for start in range(0, flat.size, _GELU_CHUNK):
        x64 = flat[start: start + _GELU_CHUNK].astype(np.float64)
        # Φ(x) = 1 - erfc(x/√2)/2 for x ≥ 0 and erfc(-x/√2)/2 below,
        # i.e. 1/2 + sign(x)·(1 - erfc(|x|/√2))/2.
        tail = _erfc_abs(np.abs(x64) * (1.0 / math.sqrt(2.0)))
        out[start: start + _GELU_CHUNK] = x64 * (0.5 + np.sign(x64) * (0.5 - 0.5 * tail))
    return out.reshape(np.shape(x))


def _layer_norm(x: np.ndarray, weight: np.ndarray, bias: np.ndarray, eps: float) -> np.ndarray:
    centred = x - x.mean(axis=-1, keepdims=True)
    variance = (centred * centred).mean(axis=-1, keepdims=True)
    return centred / np.sqrt(variance + np.float32(eps)) * weight + bias


@dataclass(frozen=True)
class _Layer:
    qkv: np.ndarray  # (dim, 3·dim): query, key and value projections side by side
    qkv_bias: np.ndarray
    out: np.ndarray
    out_bias: np.ndarray
    norm1: tuple[np.ndarray, np.ndarray]
    up: np.ndarray
    up_bias: np.ndarray
    down: np.ndarray
    down_bias: np.ndarray
    norm2: tuple[np.ndarray, np.ndarray]


class BertEncoder:
    """Tokenizer, BERT encoder and pooling of a sentence-transformers folder, in NumPy."""

    def __init__(self, folder: Path) -> None:
        folder = Path(folder)
        self.folder = folder
        modules_file = folder / "modules.json"
        modules = _read_json(modules_file) if modules_file.exists() else [
            {"type": "Transformer", "path": ""}, {"type": "Pooling", "path": "1_Pooling"}]
        if not isinstance(modules, list) or not modules or not all(isinstance(m, dict) for m in modules):
            raise ValueError("modules.json lists no modules")
        types = [_module_type(m) for m in modules]
        if types[:2] != ["Transformer", "Pooling"] or any(t != "Normalize" for t in types[2:]):
            raise Unsupported(f"modules {types} (this encoder runs Transformer, Pooling, Normalize)")
        root = folder / modules[0].get("path", "")
        pooling_file = folder / modules[1].get("path", "1_Pooling") / "config.json"
        self.pooling = _pooling_modes(_read_json(pooling_file) if pooling_file.exists() else {})

        config = _read_json(root / "config.json")
        if config.get("model_type") != "bert":
            raise Unsupported(f"model type {config.get('model_type')!r} (this encoder runs BERT)")
        if config.get("hidden_act", "gelu") != "gelu":
            raise Unsupported(f"activation {config.get('hidden_act')!r}")
        if config.get("position_embedding_type", "absolute") != "absolute":
            raise Unsupported(f"position embeddings {config.get('position_embedding_type')!r}")
        try:
            self.heads = int(config["num_attention_heads"])
            layers = int(config["num_hidden_layers"])
            positions = int(config.get("max_position_embeddings", 512))
            self.eps = float(config.get("layer_norm_eps", 1e-12))
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"config.json: no usable {exc}") from None
        st_config_file = root / "sentence_bert_config.json"
        st_config = _read_json(st_config_file) if st_config_file.exists() else {}
        self.tokenizer = self._tokenizer(root, st_config)
        self.max_length = self._max_length(root, st_config, positions)
        self.tokenizer.enable_truncation(self.max_length)
        self._load_weights(root, layers)

    @staticmethod
    def _tokenizer(root: Path, st_config: dict):
        try:
            from tokenizers import Tokenizer, normalizers
        except ImportError:
            raise Unsupported("without the tokenizers package") from None

        path = root / "tokenizer.json"
        if not path.exists():
            raise Unsupported("no tokenizer.json")
        try:
            tokenizer = Tokenizer.from_file(str(path))
        except Exception as exc:  # the library's own error types are not exported
            raise ValueError(f"cannot read tokenizer.json: {exc}") from None
        # A tokenizer.json keeps the padding and truncation it was exported with; the model's
        # own settings (below) apply instead, as in transformers.
        tokenizer.no_padding()
        tokenizer.no_truncation()
        settings_file = root / "tokenizer_config.json"
        settings = _read_json(settings_file) if settings_file.exists() else {}
        normalizer = tokenizer.normalizer
        lowercase = False
        if isinstance(normalizer, normalizers.BertNormalizer):
            # transformers makes the BERT normalizer agree with tokenizer_config.json.
            normalizer.lowercase = lowercase = bool(settings.get("do_lower_case", normalizer.lowercase))
            normalizer.strip_accents = settings.get("strip_accents", normalizer.strip_accents)
            normalizer.handle_chinese_chars = bool(
                settings.get("tokenize_chinese_chars", normalizer.handle_chinese_chars))
        elif isinstance(normalizer, normalizers.Lowercase):
            lowercase = True
        if st_config.get("do_lower_case") and not lowercase:
            raise Unsupported("lower-casing that the tokenizer does not do")
        return tokenizer

    @staticmethod
    def _max_length(root: Path, st_config: dict, positions: int) -> int:
        limit = st_config.get("max_seq_length")
        if limit is None:
            settings_file = root / "tokenizer_config.json"
            settings = _read_json(settings_file) if settings_file.exists() else {}
            limit = settings.get("model_max_length", positions)
        return int(min(int(limit), positions))

    def _load_weights(self, root: Path, layers: int) -> None:
        path = root / "model.safetensors"
        if not path.exists():
            raise Unsupported("no model.safetensors")
        w = {k.removeprefix("bert."): v for k, v in read_safetensors(path).items()}
        try:
            if any(v.dtype != np.float32 for k, v in w.items() if k.endswith((".weight", ".bias"))):
                raise Unsupported("weights that are not float32")
            self.words = w["embeddings.word_embeddings.weight"]
            self.positions = w["embeddings.position_embeddings.weight"]
            self.types = w["embeddings.token_type_embeddings.weight"]
            self.embedding_norm = (w["embeddings.LayerNorm.weight"], w["embeddings.LayerNorm.bias"])
            self.layers = [self._layer(w, f"encoder.layer.{n}.") for n in range(layers)]
        except KeyError as exc:
            raise ValueError(f"model.safetensors lacks the weight {exc.args[0]}") from None
        self.dim = self.words.shape[1]
        if self.dim % self.heads:
            raise ValueError(f"hidden size {self.dim} is not a multiple of {self.heads} heads")

    @staticmethod
    def _layer(w: dict, p: str) -> _Layer:
        # (out, in) matrices used as their transposes: BLAS reads those without a copy.
        attention = p + "attention."
        return _Layer(
            qkv=np.concatenate([w[f"{attention}self.{n}.weight"] for n in ("query", "key", "value")]).T,
            qkv_bias=np.concatenate([w[f"{attention}self.{n}.bias"] for n in ("query", "key", "value")]),
            out=w[attention + "output.dense.weight"].T,
            out_bias=w[attention + "output.dense.bias"],
            norm1=(w[attention + "output.LayerNorm.weight"], w[attention + "output.LayerNorm.bias"]),
            up=w[p + "intermediate.dense.weight"].T,
            up_bias=w[p + "intermediate.dense.bias"],
            down=w[p + "output.dense.weight"].T,
            down_bias=w[p + "output.dense.bias"],
            norm2=(w[p + "output.LayerNorm.weight"], w[p + "output.LayerNorm.bias"]),
        )

    def vocabulary(self) -> dict[str, int]:
        return self.tokenizer.get_vocab()

    def tokenize(self, texts: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
        """Token ids and attention mask, (batch, tokens) each, padded to the longest text."""
        encodings = self.tokenizer.encode_batch([str(t) for t in texts])
        longest = max(len(e.ids) for e in encodings)
        pad = self.tokenizer.token_to_id("[PAD]") or 0
        ids = np.full((len(encodings), longest), pad, dtype=np.int64)
        mask = np.zeros((len(encodings), longest), dtype=np.int64)
        for row, e in enumerate(encodings):
            ids[row, : len(e.ids)] = e.ids
            mask[row, : len(e.ids)] = 1
        return ids, mask

    def token_states(self, texts: Sequence[str]) -> TokenStates:
        """The last hidden state of every token of ``texts``, one batch (see :class:`TokenStates`)."""
        if not texts:
            raise ValueError("token_states needs at least one text")
        ids, mask = self.tokenize(texts)
        return TokenStates(self._forward(ids, mask), mask, ids)

    def _forward(self, ids: np.ndarray, mask: np.ndarray) -> np.ndarray:
        batch, length = ids.shape
        dim, heads = self.dim, self.heads
        size = dim // heads
        x = self.words[ids] + self.positions[:length] + self.types[0]
        x = _layer_norm(x, *self.embedding_norm, self.eps).reshape(batch * length, dim)
        # Padding gets no attention: its scores are -inf before the softmax (each text has at
        # least its [CLS] token, so no row is all -inf).
        blocked = np.where(mask[:, None, None, :] > 0, np.float32(0.0), np.float32(-np.inf))
        scale = np.float32(1.0 / math.sqrt(size))
        for layer in self.layers:
            qkv = (x @ layer.qkv + layer.qkv_bias).reshape(batch, length, 3, heads, size)
            q = qkv[:, :, 0].transpose(0, 2, 1, 3)
            k = qkv[:, :, 1].transpose(0, 2, 3, 1)
            v = qkv[:, :, 2].transpose(0, 2, 1, 3)
            scores = (q @ k) * scale + blocked
            scores = np.exp(scores - scores.max(axis=-1, keepdims=True))
            scores /= scores.sum(axis=-1, keepdims=True)
            context = (scores @ v).transpose(0, 2, 1, 3).reshape(batch * length, dim)
            x = _layer_norm(context @ layer.out + layer.out_bias + x, *layer.norm1, self.eps)
            inner = gelu(x @ layer.up + layer.up_bias)
            x = _layer_norm(inner @ layer.down + layer.down_bias + x, *layer.norm2, self.eps)
        return x.reshape(batch, length, dim)

    def pool(self, states: TokenStates) -> np.ndarray:
        """The sentence embedding of each text from its token states, as the folder's pooling
        config says (not normalised)."""
        hidden, mask = states.hidden, states.mask[:, :, None].astype(np.float32)
        out = []
        count = np.maximum(mask.sum(axis=1), np.float32(1e-9))
        for mode in self.pooling:
            if mode == "cls":
                out.append(hidden[:, 0])
            elif mode == "max":
                out.append(np.where(mask > 0, hidden, -np.inf).max(axis=1).astype(np.float32))
            elif mode == "mean":
                out.append((hidden * mask).sum(axis=1) / count)
            else:  # mean_sqrt_len_tokens
                out.append((hidden * mask).sum(axis=1) / np.sqrt(count))
        return np.concatenate(out, axis=1) if len(out) > 1 else out[0]

    def embed(self, texts: Sequence[str], batch_size: int = 64, normalize: bool = True) -> np.ndarray:
        """One embedding row per text (unit length with ``normalize``); texts of like length
        are batched together so little is padding."""
        texts = [str(t) for t in texts]
        if not texts:
            return np.zeros((0, self.dim * len(self.pooling)), dtype=np.float32)
        lengths = [len(e.ids) for e in self.tokenizer.encode_batch(texts)] if len(texts) > batch_size else [0] * len(texts)
        order = np.argsort(lengths, kind="stable")
        rows = np.empty((len(texts), self.dim * len(self.pooling)), dtype=np.float32)
        for start in range(0, len(texts), batch_size):
            chosen = order[start: start + batch_size]
            rows[chosen] = self.pool(self.token_states([texts[i] for i in chosen]))
        if normalize:
            rows /= np.maximum(np.linalg.norm(rows, axis=1, keepdims=True), np.float32(1e-12))
        return rows
