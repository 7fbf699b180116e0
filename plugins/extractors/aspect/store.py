"""Where trained aspect models are kept: shipped with the package for the bundled intents, and
in the user's cache for any other, each under the hash of what it was learned from.

The key covers the sentence model (its files' names and sizes and its configuration, not where
it is installed), the aspects, every training row (text and signs, in order), the training
settings and seed, and the file format: change any of them and the model is trained anew, on
first use. A missing, stale or unreadable file only costs the time to train.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from chatmpc_plugins.extractors.aspect.data import Aspect, Row
from chatmpc_plugins.extractors.aspect.model import FORMAT, AspectModel
from chatmpc_plugins.extractors.aspect.training import Progress, Settings, train
from chatmpc_plugins.extractors.bert import BertEncoder

SHIPPED = Path(__file__).parent / "trained"
"""The models of the bundled intents files, installed with the package."""
NO_TRAINING = "CHATMPC_NO_TRAINING"
"""Set (to anything but 0), a model that is not kept is an error instead of being trained (CI,
checks of the shipped models)."""
_SMALL_FILE = 4 << 20
_identities: dict[str, str] = {}


def model_identity(folder: Path) -> str:
    """The sentence model's identity, the same wherever it is installed: every file's name and
    size, and the content of the small ones (configuration, vocabulary, tokenizer)."""
    folder = Path(folder)
    if str(folder) not in _identities:
        h = hashlib.sha256()
        for path in sorted(p for p in folder.rglob("*") if p.is_file()):
            relative = path.relative_to(folder).as_posix()
            if relative.startswith(".") or "/." in relative or "__pycache__" in relative:
                continue
            size = path.stat().st_size
            h.update(f"{relative}\0{size}\0".encode())
            if size <= _SMALL_FILE:
                h.update(path.read_bytes())
        _identities[str(folder)] = h.hexdigest()
    return _identities[str(folder)]


def training_key(identity: str, aspects: Sequence[Aspect], rows: Sequence[Row], settings: Settings) -> str:
    h = hashlib.sha256()
    h.update(json.dumps({"format": FORMAT, "model": identity, "settings": settings.to_dict(),
                         "aspects": [[a.name, a.phrase, list(a.signs)] for a in aspects]}, sort_keys=True).encode())
    for r in rows:
        h.update(json.dumps([r.text, list(r.signs)]).encode())
        h.update(b"\n")
    return h.hexdigest()


def file_name(label: str, key: str) -> str:
    return f"{label}-{key[:24]}.npz"


def find(key: str, folders: Sequence[Path]) -> Path | None:
    for folder in folders:
        for path in sorted(folder.glob(f"*-{key[:24]}.npz")) if folder.is_dir() else ():
            return path
    return None


class TrainingOff(RuntimeError):
    """No model is kept for these rows and training is switched off."""


@dataclass
class Obtained:
    model: AspectModel
    source: str
    """``shipped``, ``cache`` or ``trained``."""
    path: Path | None
    seconds: float


def obtain(encoder: BertEncoder, aspects: Sequence[Aspect], rows: Sequence[Row], settings: Settings,
           label: str, cache: Path | None, identity: str, force: bool = False,
           progress: Progress | None = None) -> Obtained:
    """The model for these rows: read back when one was kept under their key (not with
    ``force``), else trained and kept in ``cache`` (None: not kept)."""
    start = time.perf_counter()
    key = training_key(identity, aspects, rows, settings)
    if not force:
        for source, folder in (("shipped", SHIPPED), ("cache", cache)):
            path = find(key, [folder]) if folder is not None else None
            if path is None:
                continue
            try:
                model = AspectModel.load(path)
            except ValueError:
                continue
            if model.meta.get("key") == key:
                return Obtained(model, source, path, time.perf_counter() - start)
    if os.environ.get(NO_TRAINING, "") not in ("", "0"):
        raise TrainingOff(f"no kept model for the intents of {label} and training is off ({NO_TRAINING} is set)")
    model = train(encoder, [a.phrase for a in aspects], rows, settings, progress or terminal_progress(label),
                  meta={"key": key, "label": label})
    path = None
    if cache is not None:
        path = cache / file_name(label, key)
        try:
            cache.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            model.save(tmp)
            tmp.replace(path)
        except OSError:
            path = None  # a read-only or full disk costs the training next time, nothing else
    return Obtained(model, "trained", path, time.perf_counter() - start)


def terminal_progress(label: str) -> Progress | None:
    """A progress bar on stderr when it is a terminal; nothing otherwise (logs, tests, pipes)."""
    if not sys.stderr.isatty():
        return None
    from rich.console import Console
    from rich.progress import BarColumn, Progress as Bar, TextColumn, TimeElapsedColumn

    bar = Bar(TextColumn(f"{label}: {{task.description}}"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"),
              TimeElapsedColumn(), console=Console(stderr=True), transient=True)
    task = None

    def update(what: str, done: float) -> None:
        nonlocal task
        if task is None:
            bar.start()
            task = bar.add_task(what, total=1.0)
        bar.update(task, description=what, completed=done)
        if what.startswith("training") and done >= 1.0:
            bar.stop()

    return update
