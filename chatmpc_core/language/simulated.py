"""What simulated users say: shared by the user plugins and the sweep's vectorised engine.

A simulated user *wants* each parameter moved one way (+1, -1) or left alone (0). Each round it
speaks about some of the parameters it wants moved (``choose``), may stay silent by mistake
(``p_missing``) or say the opposite of what it wants (``p_wrong``), and words each marker it means
as a sentence drawn from templates.

Randomness. A user draws from two generators of its context: ``behaviour`` (three uniforms per
round, drawn whenever it has any randomness, and used as: missing, wrong, which parameter) and
``wording`` (which phrasing). The behaviour stream is the same with or without the language path,
so the vectorised engine (:func:`batch_marker`) reproduces the plugins' markers exactly.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Annotated, Literal, Mapping, Sequence

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, StringConstraints, ValidationError

from chatmpc_core.api.fields import ConfigPath
from chatmpc_core.config.loading import RawConfig, problems_from, read_yaml
from chatmpc_core.api.errors import ComponentError, ConfigError, Problem
from chatmpc_core.api.interfaces import Context, Params

Choose = Literal["all", "first", "random", "cycle"]
CHOOSE_HELP = (
    "Which parameters a prompt is about: 'all' it wants moved (one marker, one sentence per "
    "parameter), or one of them (one-hot): the 'first' in θ's order, a 'random' one, or the next "
    "after the last one spoken about ('cycle', so prompts about different parameters interleave)."
)
BEHAVIOUR_SALT = "simulated_user.behaviour"
WORDING_SALT = "simulated_user.wording"
PhraseTable = dict[str, dict[int, list[str]]]
_CERTAIN = np.array([1.0, 1.0, 0.0])  # never missing, never wrong: what a noiseless user "draws"


class SpeakerParams(Params):
    """What every simulated user shares: how it picks what to say, its noise, its wording."""

    choose: Choose = Field("first", description=CHOOSE_HELP)
    p_missing: float = Field(
        0.0, ge=0, le=1, description="Probability of staying silent in a round it should speak."
    )
    p_wrong: float = Field(
        0.0, ge=0, le=1, description="Probability that a prompt says the opposite of what it wants."
    )
    templates: ConfigPath | PhraseTable | None = Field(
        None,
        description="Phrasings by parameter and marker direction: a YAML file (relative to the "
        "config) with a 'templates' mapping, or that mapping inline. Default: 'Please raise/lower "
        "θ_NAME.' (understood only by a perfect extractor).",
    )


Sentence = Annotated[str, StringConstraints(strip_whitespace=True, min_length=1)]
Phrasings = dict[Literal[-1, 1], Annotated[list[Sentence], Field(min_length=1)]]


class TemplateFile(BaseModel):
    model_config = ConfigDict(extra="forbid")
    templates: dict[str, Phrasings]


@functools.lru_cache(maxsize=32)
def _read_templates(path: Path, mtime: float) -> PhraseTable:
    data, locations = read_yaml(path)
    raw = RawConfig(data if isinstance(data, dict) else {}, locations, [path])
    if not isinstance(data, dict) or "templates" not in data:
        # Its keys are not listed: the file may be anything.
        raise ConfigError(Problem("not a templates file (expected a mapping with 'templates')", str(path), 1))
    try:
        return TemplateFile.model_validate(data).templates
    except ValidationError as exc:
        raise ConfigError(problems_from(exc, raw)) from None


def load_templates(path: Path) -> PhraseTable:
    """Read a templates file (cached while it is unchanged): every run of a sweep reuses it."""
    if not path.exists():
        raise ComponentError(f"templates file not found: {path}", "templates")
    return _read_templates(path.resolve(), path.stat().st_mtime)


class Templates:
    """Sentences for a marker direction of a parameter."""

    def __init__(self, source: Path | Mapping | None, context: Context, needed: Sequence[str]) -> None:
        if source is None:
            self.table: PhraseTable = {}
        elif isinstance(source, Mapping):
            try:
                self.table = TemplateFile.model_validate({"templates": source}).templates
            except ValidationError as exc:
                raise ComponentError(str(exc.errors(include_url=False)[0]["msg"]), "templates") from None
        else:
            self.table = load_templates(context.resolve(source))
        self.generic = source is None
        missing = [
            f"θ_{name} {sign:+d}" for name in needed for sign in (-1, 1)
            if not self.generic and not self.table.get(name, {}).get(sign)
        ]
        if missing:
            raise ComponentError(f"templates have no sentence for {', '.join(missing)}", "templates")

    def phrasings(self, name: str, sign: int) -> list[str]:
        if self.generic:
            return [f"Please {'raise' if sign > 0 else 'lower'} θ_{name}."]
        return self.table[name][sign]


def per_parameter(value: float | Mapping[str, float], names: Sequence[str], field: str) -> dict[str, float]:
    """One value for every parameter, or a mapping that names each exactly once."""
    if not isinstance(value, Mapping):
        return {n: float(value) for n in names}
    unknown, missing = sorted(set(value) - set(names)), sorted(set(names) - set(value))
    if unknown or missing:
        what = [f"unknown parameter(s) {', '.join(unknown)}"] if unknown else []
        what += [f"no value for {', '.join(missing)}"] if missing else []
        raise ComponentError(f"{'; '.join(what)} (parameters: {', '.join(names)})", field)
    return {n: float(value[n]) for n in names}


def pick(wanted: Sequence[int], choose: str, u_choice: float, last: int, q: int) -> list[int]:
    """Indices (of q parameters) one prompt is about; ``wanted`` is non-empty and ascending."""
    if choose == "all":
        return list(wanted)
    if choose == "first":
        return [wanted[0]]
    if choose == "random":
        return [wanted[min(int(u_choice * len(wanted)), len(wanted) - 1)]]
    return [min(wanted, key=lambda i: (i - last - 1) % q)]


class Speaker:
    """Turns what a user wants into the marker it means this round, and that marker into words."""

    def __init__(self, names: Sequence[str], params: SpeakerParams, context: Context, needed=None) -> None:
        self.names = list(names)
        self.params = params
        self.noisy = has_randomness(params.choose, params.p_missing, params.p_wrong)
        self.behaviour = context.rng(BEHAVIOUR_SALT)
        self.wording = context.rng(WORDING_SALT)
        self.templates = Templates(params.templates, context, self.names if needed is None else needed)
        self.last = -1

    def marker(self, wants: Sequence[int]) -> dict[str, int] | None:
        """The marker meant this round (only the parameters spoken about), or None: silence."""
        u = self.behaviour.random(3) if self.noisy else _CERTAIN
        wanted = [i for i, w in enumerate(wants) if w]
        if not wanted or u[0] < self.params.p_missing:
            return None
        chosen = pick(wanted, self.params.choose, float(u[2]), self.last, len(self.names))
        self.last = chosen[-1]
        sign = -1 if u[1] < self.params.p_wrong else 1
        return {self.names[i]: sign * int(wants[i]) for i in chosen}

    def sentences(self, marker: Mapping[str, int]) -> list[tuple[str, dict[str, int]]]:
        """One sentence per parameter in the marker, with the one-hot marker it means."""
        out = []
        for name in self.names:
            sign = marker.get(name, 0)
            if sign:
                options = self.templates.phrasings(name, sign)
                out.append((options[int(self.wording.integers(len(options)))], {name: sign}))
        return out


def has_randomness(choose: str, p_missing: float, p_wrong: float) -> bool:
    return choose == "random" or p_missing > 0 or p_wrong > 0


def batch_marker(
    wants: np.ndarray, choose: str, u: np.ndarray, p_missing: np.ndarray, p_wrong: np.ndarray, last: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """:meth:`Speaker.marker` for N users at once: ``wants`` (N, q) in {-1, 0, 1}, ``u`` (N, 3).

    Returns the markers (N, q; zero rows are silences) and the updated ``last`` (N,)."""
    n, q = wants.shape
    want = wants != 0
    count = want.sum(axis=1)
    speak = (count > 0) & ~(u[:, 0] < p_missing)
    if choose == "all":
        chosen = want
        index = np.where(want.any(axis=1), q - 1 - np.argmax(want[:, ::-1], axis=1), -1)
    else:
        if choose == "first":
            index = np.argmax(want, axis=1)
        elif choose == "random":
            k = np.minimum((u[:, 2] * count).astype(np.int64), np.maximum(count - 1, 0))
            index = np.argmax(np.cumsum(want, axis=1) > k[:, None], axis=1)
        else:
            order = (last[:, None] + 1 + np.arange(q)[None, :]) % q
            index = order[np.arange(n), np.argmax(np.take_along_axis(want, order, axis=1), axis=1)]
        chosen = np.zeros_like(want)
        chosen[np.arange(n), index] = True
    sign = np.where(u[:, 1] < p_wrong, -1, 1)
    markers = np.where(chosen & speak[:, None], wants * sign[:, None], 0).astype(np.int64)
    return markers, np.where(speak, index, last)


def uniforms(rngs: list[np.random.Generator], rounds: int) -> np.ndarray:
    """The next ``rounds`` rounds of behaviour draws of each user: (N, rounds, 3)."""
    return np.stack([rng.random((rounds, 3)) for rng in rngs]) if rngs else np.zeros((0, rounds, 3))


__all__ = [
    "BEHAVIOUR_SALT", "WORDING_SALT", "Choose", "Speaker", "SpeakerParams", "Templates",
    "batch_marker", "has_randomness", "load_templates", "per_parameter", "pick", "uniforms",
]
