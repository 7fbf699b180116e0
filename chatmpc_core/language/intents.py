"""Intent sets: intent name → marker by parameter name, a reply, example prompts, patterns.

One YAML file serves every extractor: learned ones read ``examples``, the regex one ``patterns``.

    intents:
      away_from_vase:
        description: Keeping more distance from the vase
        marker: {vase: -1}
        examples: ["Please separate from the vase."]
        patterns: ['\\b(separate|away)\\b.*\\bvase\\b']
"""

from __future__ import annotations

import functools
import hashlib
import re
from pathlib import Path
from typing import Sequence

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from chatmpc_core.config.loading import RawConfig, problems_from, read_yaml
from chatmpc_core.config.yaml_reading import read_text
from chatmpc_core.api.errors import ConfigError, Problem
from chatmpc_core.api.interfaces import Clarification, Intent, Marker, Option


class IntentSpec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = ""
    description: str = Field("", description="What the controller will do, said to the user.")
    marker: dict[str, int] = Field(description="Parameter name → -1, 0 or +1.")
    examples: list[str] = Field(default_factory=list)
    patterns: list[str] = Field(default_factory=list)
    yields_to: list[str] = Field(
        default_factory=list,
        description="Intents that take this one's place when a prompt means both (\"ahead, on "
        "the left\" is the left front, not also the front).",
    )

    @field_validator("marker")
    @classmethod
    def _signs(cls, marker: dict[str, int]) -> dict[str, int]:
        bad = {k: v for k, v in marker.items() if v not in (-1, 0, 1)}
        if bad:
            raise ValueError(f"marker values must be -1, 0 or +1, got {bad}")
        if not any(marker.values()):
            raise ValueError("a marker must move at least one parameter")
        return marker


class IntentFile(BaseModel):
    model_config = ConfigDict(extra="forbid")
    intents: dict[str, IntentSpec]
    out_of_scope: list[str] = Field(
        default_factory=list,
        description="Things people say in this setting that move no parameter (\"what colour is "
        "the vase?\", \"turn left at the junction\"): learned extractors must reject them.",
    )


def _read_intent_file(path: Path) -> tuple[IntentFile, RawConfig]:
    # An extractor reads its file twice (intents, then out-of-scope prompts): the same bytes
    # are parsed once. They are read as every config file is (read_text: devices, pipes and
    # files over the size limit are refused before a byte is read).
    digest = hashlib.sha1(read_text(path).encode("utf-8")).hexdigest()
    return _parse_intent_file_cached(path, digest)


@functools.lru_cache(maxsize=16)
def _parse_intent_file_cached(path: Path, digest: str) -> tuple[IntentFile, RawConfig]:
    return _parse_intent_file(path)


def _parse_intent_file(path: Path) -> tuple[IntentFile, RawConfig]:
    data, locations = read_yaml(path)
    raw = RawConfig(data if isinstance(data, dict) else {}, locations, [path])
    if not isinstance(data, dict) or "intents" not in data:
        # Its keys are not listed: the file may be anything (a secret, another program's file).
        raise ConfigError(Problem("not an intents file (expected a mapping with 'intents')", str(path), 1))
    try:
        return IntentFile.model_validate(data), raw
    except ValidationError as exc:
        raise ConfigError(problems_from(exc, raw)) from None


def load_out_of_scope(path: Path) -> list[str]:
    """The intents file's ``out_of_scope`` prompts (empty when it lists none)."""
    return [t.strip() for t in _read_intent_file(path)[0].out_of_scope if t.strip()]


def load_intents(path: Path, parameters: Sequence[str] = ()) -> list[IntentSpec]:
    """Read and check an intents file; with ``parameters``, every marker must name only those."""
    parsed, raw = _read_intent_file(path)
    out = []
    problems = []
    for name, spec in parsed.intents.items():
        unknown = sorted(set(spec.marker) - set(parameters)) if parameters else []
        if unknown:
            problems.append(
                raw.problem(
                    ("intents", name, "marker"),
                    f"unknown parameter(s) {', '.join(unknown)}; the controller has "
                    f"{', '.join(parameters)}",
                )
            )
        strangers = [y for y in spec.yields_to if y not in parsed.intents]
        if strangers:
            problems.append(raw.problem(
                ("intents", name, "yields_to"),
                f"unknown intent(s) {', '.join(strangers)}; the file has {', '.join(parsed.intents)}",
            ))
        out.append(spec.model_copy(update={"name": name}))
    if problems:
        raise ConfigError(problems)
    if not out:
        raise ConfigError(Problem("no intents defined", str(path), 1, "intents"))
    return out


def describe(intent: IntentSpec) -> str:
    """The reply's first words for an intent without a description."""
    if intent.description:
        return intent.description
    moves = [f"{'raising' if s > 0 else 'lowering'} {k}" for k, s in intent.marker.items() if s]
    return ", ".join(moves).capitalize()


def understood(intent: IntentSpec, prompt: str, confidence: float) -> Intent:
    """The extractor's answer when ``prompt`` means ``intent``."""
    return Intent(
        prompt=prompt,
        name=intent.name,
        marker=dict(intent.marker),
        confidence=float(confidence),
        understood=True,
        description=describe(intent),
    )


# --- several components, and questions asked back ------------------------------------------------

# Words that say which way a distance or an amount should go. An option whose wording uses a word
# of a group is chosen by any word of that group ("further" picks "Keeping more distance ...").
MORE_WORDS = ("more", "further", "farther", "away", "wider", "bigger", "larger", "distance", "back")
LESS_WORDS = ("less", "closer", "nearer", "near", "close", "tighter", "smaller", "fewer")
ORDINALS = (
    ("first", "1", "one", "former", "1st"),
    ("second", "2", "two", "latter", "2nd"),
    ("third", "3", "three", "3rd"),
    ("fourth", "4", "four", "4th"),
)
_NEGATIONS = {"not", "don't", "dont", "never", "neither", "nor", "isn't", "no-one"}
_STOP = {
    "the", "a", "an", "to", "of", "from", "on", "in", "at", "by", "for", "and", "or", "it",
    "robot", "keeping", "allowing", "with", "its", "into", "that", "this", "is",
}
MAX_ANSWER_WORDS = 8
"""Longer replies to a question are read as sentences (by the extractor), not as answer words."""


def _words(text: str) -> list[str]:
    return re.findall(r"[a-z0-9][a-z0-9'_-]*", text.lower())


def _lower_first(text: str) -> str:
    return text[:1].lower() + text[1:] if text[:2] != text[:2].upper() else text


def _sentence(text: str) -> str:
    return text[:1].upper() + text[1:]


def _find(intents: Sequence[IntentSpec], param: str, sign: int) -> IntentSpec | None:
    """The intent that moves ``param`` by ``sign``, preferring one that moves nothing else."""
    found = [i for i in intents if i.marker.get(param) == sign]
    return min(found, key=lambda i: sum(1 for v in i.marker.values() if v), default=None)


def _options(labels: Sequence[str], markers: Sequence[dict[str, int]], extra: Sequence[Sequence[str]]) -> tuple[Option, ...]:
    """Options with their answer words: ordinals, the given words, and words of the label that no
    other label has ('vase' when the other option speaks of the toy)."""
    words = [set(_words(label)) - _STOP for label in labels]
    out = []
    for i, (label, marker) in enumerate(zip(labels, markers)):
        mine = set(extra[i])
        for group in (MORE_WORDS, LESS_WORDS):
            if words[i] & set(group):
                mine |= set(group)
        mine |= {w for w in words[i] if len(w) > 2 and all(w not in o for j, o in enumerate(words) if j != i)}
        out.append([label, marker, mine | set(ORDINALS[i] if i < len(ORDINALS) else ())])
    # A word that would pick two options picks neither.
    chosen = [set(row[2]) for row in out]
    for i, row in enumerate(out):
        row[2] = chosen[i] - set().union(*(c for j, c in enumerate(chosen) if j != i))
    return tuple(Option(label, dict(marker), tuple(sorted(ans))) for label, marker, ans in out)


def direction_question(
    param: str, intents: Sequence[IntentSpec], known: Marker | None = None
) -> Clarification:
    """The question for a parameter whose direction the prompt leaves open, worded from the
    intents that move it: "More distance from the vase, or less?" when an intent says "more
    ...", else "<one intent>, or <the other>?"; an option without an intent reads
    "<the other intent>: more, or less?". ``known``: the components the prompt did settle,
    kept in both options' markers."""
    base = {k: int(v) for k, v in (known or {}).items() if v and k != param}
    found = {s: _find(intents, param, s) for s in (1, -1)}
    text = {s: (describe(i) if i is not None else "") for s, i in found.items()}
    # The option worded with "more ..." first, so the question can say "more ..., or less?".
    order = sorted((1, -1), key=lambda s: (not (set(_words(text[s])) & set(MORE_WORDS)), -s))
    first, second = order
    markers = [{**base, param: first}, {**base, param: second}]
    if text[first] and text[second]:
        lowered = text[first].lower()
        at = re.search(r"\bmore\b", lowered)
        if at:
            phrase = _sentence(text[first][at.start():])
            question = f"{phrase}, or less?"
            labels = [phrase, _sentence(text[second])]
            extra = [("more",), ("less",)]
        else:
            question = f"{_sentence(text[first])}, or {_lower_first(text[second])}?"
            labels = [_sentence(text[first]), _sentence(text[second])]
            extra = [(), ()]
    else:
        said = text[first] or text[second] or f"changing {param}"
        question = f"{_sentence(said)}: more, or less?"
        more, less = (1, -1) if found[1] is not None or not found[-1] else (-1, 1)
        markers = [{**base, param: more}, {**base, param: less}]
        labels = [f"More: {_lower_first(said)}", f"Less: {_lower_first(said)}"]
        extra = [("more", "yes"), ("less",)]
    return Clarification(question, _options(labels, markers, extra))


def which_question(candidates: Sequence[IntentSpec]) -> Clarification:
    """The question when two (or more) intents fit a prompt about equally well:
    "Keeping more distance from the vase, or keeping more distance from the toy?"."""
    labels = [_sentence(describe(i)) for i in candidates]
    if len(labels) == 2:
        question = f"{labels[0]}, or {_lower_first(labels[1])}?"
    else:
        question = ", ".join(labels[:-1]) + f", or {_lower_first(labels[-1])}?"
    return Clarification(question, _options(labels, [dict(i.marker) for i in candidates], [() for _ in labels]))


def pick_option(clarification: Clarification, reply: str) -> Option | None:
    """The option a short reply chooses ("more", "further", "the second", "2"), or None when
    the reply is long, negated, or fits no option or several."""
    words = _words(reply)
    if not words or len(words) > MAX_ANSWER_WORDS or _NEGATIONS & set(words):
        return None
    hits = [o for o in clarification.options if set(words) & {a.lower() for a in o.answers}]
    return hits[0] if len(hits) == 1 else None


def combine(
    prompt: str, matched: Sequence[IntentSpec], intents: Sequence[IntentSpec], confidence: float,
    yielding: bool = True,
) -> Intent:
    """The answer for a prompt that means every one of ``matched`` (one per clause or object):
    their markers together, or a question when two of them move one parameter both ways.
    ``yielding``: an intent gives way to those in its ``yields_to`` (one clause meaning both, "ahead,
    on the left"); False where each was found in a clause of its own ("a bus ahead, and a bike
    on the left")."""
    unique = list({i.name: i for i in matched}.values())
    names = {i.name for i in unique}
    if yielding:
        unique = [i for i in unique if not names & set(i.yields_to)]
    if not unique:
        return Intent.not_understood(prompt, confidence)
    if len(unique) == 1:
        return understood(unique[0], prompt, confidence)
    signs: dict[str, set[int]] = {}
    for intent in unique:
        for k, v in intent.marker.items():
            if v:
                signs.setdefault(k, set()).add(v)
    torn = [k for k, s in signs.items() if len(s) > 1]
    settled = {k: next(iter(s)) for k, s in signs.items() if len(s) == 1}
    if torn:
        return Intent.asking(prompt, direction_question(torn[0], intents, settled), confidence)
    parts = [describe(i) for i in unique]
    return Intent(
        prompt=prompt,
        name="+".join(i.name for i in unique),
        marker=settled,
        confidence=float(confidence),
        understood=True,
        description=", ".join([parts[0], *(_lower_first(p) for p in parts[1:])]),
    )


_REQUEST_BREAKS = re.compile(
    r"[.;!?\n\r]+|\s*(?:,\s*)?\b(?:but|while|whereas|however|although|though|on the other hand)\b\s*,?",
    re.IGNORECASE,
)


def split_requests(text: str, max_parts: int = 3, max_chars: int = 2000) -> list[str]:
    """The parts of a prompt that may each ask for something (split at sentence ends and
    contrasting connectives: "but", "while", "however", ...), at most ``max_parts`` (the rest
    stays with the last part), each with some words; ``text`` beyond ``max_chars`` is ignored."""
    pieces = [p.strip(" ,") for p in _REQUEST_BREAKS.split(text[:max_chars])]
    pieces = [p for p in pieces if re.search(r"\w", p)]
    if len(pieces) > max_parts:
        pieces = pieces[: max_parts - 1] + [", ".join(pieces[max_parts - 1:])]
    return pieces
