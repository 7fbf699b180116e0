"""What the aspect model learns from: the parameters (aspects) of an intents file and labelled
prompts, each with one sign per aspect.

A training set is the intents file's examples (each with its intent's marker), its
``out_of_scope`` prompts and the built-in everyday requests (every aspect 0), the labelled files
named in the extractor's ``training_data`` (``label<TAB>prompt``, or a corpus file with writer
and split columns, of which the splits named in ``training_splits`` are read, ``train`` by
default), and prompts joined from two of
those that speak of different aspects ("<one>, but <other>"), so that the model learns to tell
the parts of a prompt apart rather than give every aspect the direction of the whole; with
``Settings.typos``, some rows again with typing slips in their words (``misspelled``), since
people type fast, spell by ear and dictate.
"""

from __future__ import annotations

import random
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from chatmpc_core.api.errors import ComponentError, ConfigError
from chatmpc_core.language.evaluation import CORPUS_HEADER, read_dataset
from chatmpc_core.language.intents import IntentSpec

TRAIN_SPLIT = "train"
JOINERS = (". ", ", but ", " and ", "; ", ", while ", " but ", ", ", "! ", " - ", ", whereas ")
"""How two prompts are joined into one: the connectives people use between two requests."""


KEYBOARD_ROWS = ("qwertyuiop", "asdfghjkl", "zxcvbnm")
"""A QWERTY keyboard's letter rows: a slip of the finger lands on a neighbouring key."""


def _neighbours() -> dict[str, str]:
    near: dict[str, str] = {}
    for r, row in enumerate(KEYBOARD_ROWS):
        for c, key in enumerate(row):
            # Each row sits half a key right of the one above: up are keys c and c + 1, down c - 1 and c.
            around = [row[c + d] for d in (-1, 1) if 0 <= c + d < len(row)]
            for other, ks in ((r - 1, (c, c + 1)), (r + 1, (c - 1, c))):
                if 0 <= other < len(KEYBOARD_ROWS):
                    around += [KEYBOARD_ROWS[other][k] for k in ks if 0 <= k < len(KEYBOARD_ROWS[other])]
            near[key] = "".join(around)
    return near


NEIGHBOURS = _neighbours()


@dataclass(frozen=True)
class Aspect:
    name: str
    """The parameter."""
    phrase: str
    """The words the model reads for it: the name with spaces ("left front")."""
    signs: tuple[int, ...]
    """The non-zero signs its intents give it: (-1, 1) for a pair, (1,) for an obstacle place."""


@dataclass(frozen=True)
class Row:
    text: str
    signs: tuple[int, ...]
    """One sign per aspect, in the order of the aspects."""


def aspects_of(intents: Sequence[IntentSpec]) -> list[Aspect]:
    """The parameters the intents move, in the order they first appear."""
    signs: dict[str, set[int]] = {}
    for intent in intents:
        for name, sign in intent.marker.items():
            if sign:
                signs.setdefault(name, set()).add(int(sign))
    return [Aspect(name, name.replace("_", " ").strip(), tuple(sorted(s))) for name, s in signs.items()]


def _signs(marker: dict[str, int], aspects: Sequence[Aspect]) -> tuple[int, ...]:
    # Components for parameters these intents do not move say nothing about them: 0 here
    # ("keep away from the vase" asks nothing of the cat).
    return tuple(int(marker.get(a.name, 0)) for a in aspects)


def from_intents(intents: Sequence[IntentSpec], aspects: Sequence[Aspect]) -> list[Row]:
    return [Row(x, _signs(i.marker, aspects)) for i in intents for x in i.examples if x.strip()]


def out_of_scope_rows(texts: Sequence[str], aspects: Sequence[Aspect]) -> list[Row]:
    zero = tuple(0 for _ in aspects)
    return [Row(t, zero) for t in texts if t.strip()]


def without_aspect_words(texts: Sequence[str], aspects: Sequence[Aspect]) -> list[str]:
    """Built-in everyday requests that name none of the aspects: with a ``speed`` parameter,
    "speed it up" is no out-of-scope prompt."""
    words = {w for a in aspects for w in a.phrase.lower().split()}
    return [t for t in texts if not words & set(re.findall(r"[a-z]+", t.lower()))]


def is_corpus(path: Path) -> bool:
    try:
        with open(path, encoding="utf-8") as f:
            first = f.readline().rstrip("\r\n")
    except OSError:
        return False
    return tuple(first.lower().split("\t")) == CORPUS_HEADER


def read_labelled(path: Path, intents: Sequence[IntentSpec], aspects: Sequence[Aspect], field: str,
                  splits: Sequence[str] = (TRAIN_SPLIT,)) -> list[Row]:
    """The labelled prompts of ``path`` (the rows of ``splits`` for a corpus file); intent labels
    count through their intent's marker, ``none`` as every aspect 0."""
    markers = {i.name: i.marker for i in intents}
    try:
        samples = read_dataset(path, set(markers), None, ",".join(splits) if is_corpus(path) else None)
    except ConfigError as exc:
        raise ComponentError("; ".join(str(p) for p in exc.problems), field) from None
    rows = []
    for s in samples:
        marker = s.marker if s.marker is not None else markers.get(s.intent, {})
        rows.append(Row(s.prompt, _signs(marker, aspects)))
    return rows


def _join(a: str, b: str, joiner: str) -> str:
    a, b = a.strip(), b.strip()
    if joiner.strip() in (".", "!"):
        if a[-1:] in ".!?":
            joiner = " "
        return a + joiner + b[:1].upper() + b[1:]
    a = a.rstrip(".!?").rstrip()
    if b[:1].isupper() and not b[1:2].isupper() and not b.startswith("I "):
        b = b[:1].lower() + b[1:]
    return a + joiner + b


def joined(rows: Sequence[Row], count: int, seed: int) -> list[Row]:
    """``count`` prompts made of two of ``rows`` that move different aspects (one may move
    none: "nothing behind us, but a dog on the right"), labelled with both."""
    rng = random.Random(seed)
    pool = [r for r in rows if sum(1 for s in r.signs if s) <= 1]
    moving = [r for r in pool if any(r.signs)]
    if len(pool) < 2 or not moving:
        return []
    out, seen, tries = [], {r.text for r in rows}, 0
    while len(out) < count and tries < 20 * count:
        tries += 1
        a, b = rng.choice(moving), rng.choice(pool)
        if rng.random() < 0.5:
            a, b = b, a
        if any(x and y for x, y in zip(a.signs, b.signs)):
            continue  # the same aspect twice: no clean label
        text = _join(a.text, b.text, rng.choice(JOINERS))
        if text in seen:
            continue
        seen.add(text)
        out.append(Row(text, tuple(x or y for x, y in zip(a.signs, b.signs))))
    return out


def _slip(word: str, rng: random.Random) -> str:
    """``word`` with one slip: a letter dropped, doubled, swapped with the next, or struck as a
    neighbouring key; the first letter is kept (people rarely miss it)."""
    i = rng.randrange(1, len(word))
    kind = rng.randrange(4)
    if kind == 0 and len(word) >= 4:
        return word[:i] + word[i + 1:]
    if kind == 1:
        return word[:i] + word[i] + word[i:]
    if kind == 2 and i < len(word) - 1:
        return word[:i] + word[i + 1] + word[i] + word[i + 2:]
    lower = word[i].lower()
    if lower in NEIGHBOURS:
        key = rng.choice(NEIGHBOURS[lower])
        return word[:i] + (key.upper() if word[i].isupper() else key) + word[i + 1:]
    return word


def misspelled(rows: Sequence[Row], share: float, seed: int, per_word: float = 0.2) -> list[Row]:
    """Copies of about ``share`` of ``rows`` (at most all) with slips in their words: each word of
    three letters or more slips with probability ``per_word``, at least one per prompt; labels as
    they were. Copies that come out as a prompt already there are left out."""
    rng = random.Random(seed)
    seen = {r.text for r in rows}
    out = []
    for r in rows:
        if rng.random() >= share:
            continue
        parts = re.split(r"([A-Za-z]{3,})", r.text)
        places = list(range(1, len(parts), 2))
        if not places:
            continue
        chosen = [k for k in places if rng.random() < per_word] or [rng.choice(places)]
        for k in chosen:
            parts[k] = _slip(parts[k], rng)
        text = "".join(parts)
        if text not in seen:
            seen.add(text)
            out.append(Row(text, r.signs))
    return out


def unique(rows: Sequence[Row]) -> list[Row]:
    """The rows with each text once (the first label given to it)."""
    seen: set[str] = set()
    out = []
    for r in rows:
        if r.text not in seen:
            seen.add(r.text)
            out.append(r)
    return out
