"""Training the aspect model (torch, CPU): the top layers of the sentence model and the head,
on the rows of a training set, deterministically for a given seed.

The lower layers stay as they are, so every prompt is read through them once, before the first
epoch; the tuned layers start from the packaged model's own. Torch runs on ``Settings.threads``
threads while training, whatever the machine has (the same split of the work, so the same result
on any machine with the same libraries), and is restored after.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from typing import Callable, Sequence

import numpy as np

from chatmpc_plugins.extractors.aspect.data import Row
from chatmpc_plugins.extractors.aspect.model import (
    FORMAT, HEAD_FIELDS, AspectModel, aspect_vectors, layer_arrays, lexicon_vector, lower,
)
from chatmpc_plugins.extractors.bert import BertEncoder

Progress = Callable[[str, float], None]
"""Called with what is being done and the share of the work done (0 to 1)."""


@dataclass(frozen=True)
class Settings:
    """Chosen on the corpus's dev writers (docs/intents.md); every field is part of the cache key."""

    tuned_layers: int = 4
    heads: int = 4
    hidden: int = 256
    epochs: int = 8
    min_steps: int = 300
    """Small training sets get more epochs, so that the head takes at least this many steps."""
    max_steps: int = 1600
    """Large training sets stop after this many steps, the last epoch cut short (0: no limit), so
    that training stays within 10 minutes on two cores as the corpus grows (about 0.2-0.3 s a
    step there)."""
    batch: int = 32
    learning_rate: float = 2e-3
    layer_learning_rate: float = 2e-4
    weight_decay: float = 0.01
    dropout: float = 0.1
    label_smoothing: float = 0.1
    lexicon_features: int = 0
    """Also give the head the lexicon's signed words (``sbert/lexicon.py``), hashed into this
    many dimensions (0: the model reads the prompt alone)."""
    joined: int = 1000
    """Prompts joined from two rows (at most half the rows' number)."""
    typos: float = 0.0
    """The share of rows learned again with typing slips in their words (``data.misspelled``)."""
    seed: int = 0
    threads: int = 2
    """Torch threads while training (part of the key: another number sums in another order)."""

    def steps_per_epoch(self, rows: int) -> int:
        return max(1, math.ceil(rows / self.batch))

    def epochs_for(self, rows: int) -> int:
        return max(self.epochs, math.ceil(self.min_steps / self.steps_per_epoch(rows)))

    def total_steps(self, rows: int) -> int:
        steps = self.epochs_for(rows) * self.steps_per_epoch(rows)
        return min(steps, self.max_steps) if self.max_steps else steps

    def to_dict(self) -> dict:
        return asdict(self)


def _torch():
    try:
        import torch
    except ImportError:
        raise ImportError("training the aspect model needs torch: pip install 'chatmpc[all]' "
                          "(or pip install torch)") from None
    return torch


def encode_lower(encoder: BertEncoder, texts: Sequence[str], tuned_layers: int, progress: Progress | None,
                 batch: int = 32) -> dict[str, np.ndarray]:
    """Each text's token states below the tuned layers (texts of like length batched)."""
    low = lower(encoder, tuned_layers)
    order = sorted(set(texts), key=lambda t: (len(t), t))
    out: dict[str, np.ndarray] = {}
    for start in range(0, len(order), batch):
        chunk = order[start: start + batch]
        states = low.token_states(chunk)
        for row, text in enumerate(chunk):
            out[text] = states.hidden[row, : int(states.mask[row].sum())].copy()
        if progress:
            progress("reading the prompts", (start + len(chunk)) / len(order))
    return out


def _modules(torch, encoder: BertEncoder, settings: Settings, means: np.ndarray, words: list[np.ndarray]):
    nn, F = torch.nn, torch.nn.functional
    dim, eps, heads_att = encoder.dim, encoder.eps, encoder.heads

    class TunedLayer(nn.Module):
        """One BERT layer, as ``bert.BertEncoder`` computes it (plus dropout while training)."""

        def __init__(self, arrays: dict[str, np.ndarray]) -> None:
            super().__init__()
            self.w = nn.ParameterDict({k: nn.Parameter(torch.tensor(np.array(v, dtype=np.float32)))
                                       for k, v in arrays.items()})

        def forward(self, x, mask):
            w, (b, t, d) = self.w, x.shape
            size = d // heads_att
            qkv = (x @ w["qkv"] + w["qkv_bias"]).view(b, t, 3, heads_att, size)
            q, k, v = (qkv[:, :, i].transpose(1, 2) for i in range(3))
            scores = q @ k.transpose(-1, -2) / math.sqrt(size) + (mask[:, None, None, :] - 1.0) * 1e9
            context = (scores.softmax(-1) @ v).transpose(1, 2).reshape(b, t, d)
            drop = settings.dropout if self.training else 0.0
            x = F.layer_norm(F.dropout(context @ w["out"] + w["out_bias"], drop) + x, (d,),
                             w["norm1_weight"], w["norm1_bias"], eps)
            inner = F.gelu(x @ w["up"] + w["up_bias"])
            return F.layer_norm(F.dropout(inner @ w["down"] + w["down_bias"], drop) + x, (d,),
                                w["norm2_weight"], w["norm2_bias"], eps)

    class Head(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            k = settings.heads
            self.query = nn.Linear(dim, k * dim)
            self.similarity = nn.Parameter(torch.full((k,), 2.0))
            self.hidden = nn.Linear(k * dim + 2 * dim + settings.lexicon_features, settings.hidden)
            self.output = nn.Linear(settings.hidden, 3)
            self.means = torch.tensor(means)
            self.words = [torch.tensor(w) for w in words]

        def forward(self, x, mask, lexicon=None):
            b, t, d = x.shape
            q, k = len(self.words), settings.heads
            unit = F.normalize(x, dim=-1)
            near = torch.stack([(unit @ w.T).max(-1).values for w in self.words], 1)
            mean = (x * mask[..., None]).sum(1) / mask.sum(1, keepdim=True).clamp(min=1.0)
            queries = self.query(self.means).view(q, k, d)
            logits = torch.einsum("qkd,btd->bqkt", queries, x) / math.sqrt(d)
            logits = logits + self.similarity[None, None, :, None] * near[:, :, None, :]
            logits = logits.masked_fill(mask[:, None, None, :] == 0, float("-inf"))
            pooled = torch.einsum("bqkt,btd->bqkd", logits.softmax(-1), x).reshape(b, q, k * d)
            features = torch.cat([pooled, mean[:, None, :].expand(b, q, d), self.means[None].expand(b, q, d)], -1)
            if lexicon is not None:
                features = torch.cat([features, lexicon[:, None, :].expand(b, q, lexicon.shape[1])], -1)
            drop = settings.dropout if self.training else 0.0
            return self.output(F.dropout(F.gelu(self.hidden(F.dropout(features, drop))), drop))

    top = encoder.layers[len(encoder.layers) - settings.tuned_layers:]
    return nn.ModuleList([TunedLayer(layer_arrays(layer)) for layer in top]), Head()


def train(encoder: BertEncoder, phrases: Sequence[str], rows: Sequence[Row], settings: Settings,
          progress: Progress | None = None, meta: dict | None = None) -> AspectModel:
    """The aspect model for ``phrases`` (one per aspect) learned from ``rows``."""
    torch = _torch()
    started = time.perf_counter()
    states = encode_lower(encoder, [r.text for r in rows], settings.tuned_layers, progress)
    means, words = aspect_vectors(encoder, phrases)
    threads = torch.get_num_threads()
    torch.set_num_threads(settings.threads)
    try:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(settings.seed)
            layers, head = _modules(torch, encoder, settings, means, words)
            loss = _fit(torch, layers, head, states, rows, settings, progress)
    finally:
        torch.set_num_threads(threads)
    tuned = [{k: p.detach().numpy().copy() for k, p in layer.w.items()} for layer in layers]
    weights = {
        "query_weight": head.query.weight, "query_bias": head.query.bias, "similarity": head.similarity,
        "hidden_weight": head.hidden.weight, "hidden_bias": head.hidden.bias,
        "output_weight": head.output.weight, "output_bias": head.output.bias,
    }
    assert set(weights) == set(HEAD_FIELDS)
    info = {
        "format": FORMAT, "tuned_layers": settings.tuned_layers, "settings": settings.to_dict(),
        "lexicon_features": settings.lexicon_features,
        "aspects": list(phrases), "rows": len(rows), "seconds": round(time.perf_counter() - started, 1),
        "final_loss": loss, **(meta or {}),
    }
    return AspectModel(tuned, {k: v.detach().numpy().copy() for k, v in weights.items()}, info).rounded()


def _fit(torch, layers, head, states: dict[str, np.ndarray], rows: Sequence[Row], settings: Settings,
         progress: Progress | None) -> float:
    rng = np.random.default_rng(settings.seed)
    lexicon = ({r.text: lexicon_vector(r.text, settings.lexicon_features) for r in rows}
               if settings.lexicon_features else None)
    params_layers = [p for layer in layers for p in layer.parameters()]
    optimiser = torch.optim.AdamW(
        [{"params": params_layers, "lr": settings.layer_learning_rate},
         {"params": list(head.parameters()), "lr": settings.learning_rate}],
        weight_decay=settings.weight_decay)
    total = settings.total_steps(len(rows))
    epochs = math.ceil(total / settings.steps_per_epoch(len(rows)))
    schedule = torch.optim.lr_scheduler.OneCycleLR(
        optimiser, max_lr=[settings.layer_learning_rate, settings.learning_rate], total_steps=total, pct_start=0.1)
    layers.train()
    head.train()
    step, loss_sum, seen = 0, 0.0, 0
    for epoch in range(epochs):
        # Batches of prompts of like length (little padding), in a new random order each epoch.
        order = rng.permutation(len(rows))
        order = sorted(order, key=lambda i: len(states[rows[i].text]) + rng.random())
        batches = [order[i: i + settings.batch] for i in range(0, len(order), settings.batch)]
        loss_sum, seen = 0.0, 0
        for n in rng.permutation(len(batches)):
            if step == total:
                break
            chosen = [rows[i] for i in batches[n]]
            x, mask = _padded(torch, [states[r.text] for r in chosen])
            y = torch.tensor([[s + 1 for s in r.signs] for r in chosen])
            for layer in layers:
                x = layer(x, mask)
            words = torch.tensor(np.stack([lexicon[r.text] for r in chosen])) if lexicon else None
            loss = torch.nn.functional.cross_entropy(head(x, mask, words).reshape(-1, 3), y.reshape(-1),
                                                     label_smoothing=settings.label_smoothing)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            schedule.step()
            step += 1
            loss_sum, seen = loss_sum + loss.item() * len(chosen), seen + len(chosen)
            if progress:
                progress(f"training, epoch {epoch + 1}/{epochs}", step / total)
    layers.eval()
    head.eval()
    return round(loss_sum / max(seen, 1), 5)


def _padded(torch, arrays: list[np.ndarray]):
    longest = max(len(a) for a in arrays)
    x = np.zeros((len(arrays), longest, arrays[0].shape[1]), dtype=np.float32)
    mask = np.zeros((len(arrays), longest), dtype=np.float32)
    for i, a in enumerate(arrays):
        x[i, : len(a)] = a
        mask[i, : len(a)] = 1.0
    return torch.tensor(x), torch.tensor(mask)
