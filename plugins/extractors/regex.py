"""Regex extractor: each clause of a prompt is matched against the intents' patterns.

A prompt is cut into sentences (at . ; and line breaks) and each sentence into clauses (at
commas, ! and ?, and connectives: "but", "and", "while", ...). In a clause the first intent (in
file order) with a matching pattern wins; a clause that matches nothing is read again together
with the next one ("Careful!! The vase!"). Where a clause means one thing alone and the opposite
read with what came before ("you don't have to be so careful, and cautious about the vase"),
both readings stand, which makes a question. The prompt's marker is the union of its clauses'
intents ("Give the vase more room, but you can go closer to the toy" → {vase: -1, toy: +1});
an intent listed in another's ``yields_to`` gives way to it. Two clauses that move one
parameter both ways make the extractor ask back which way is meant. A short trailing clause that
only names another parameter ("..., and the toy") moves it the same way as the clause before.

Patterns only ever see a piece of at most ``max_clause_chars`` characters, so the time is
linear in the prompt's length whatever the patterns (a pattern's own cost grows with the
length of the text it searches, up to the cube for the nested ``[^.]*`` of the bundled files).

Deterministic and dependency-free; a baseline and a fallback for the learned extractors.
"""

from __future__ import annotations

import re
from pathlib import Path

from pydantic import Field

from chatmpc_core.api.fields import ConfigPath
from chatmpc_core import Intent, IntentExtractor, Params, hookimpl
from chatmpc_core.config.loading import RawConfig, read_yaml
from chatmpc_core.api.errors import ConfigError, ComponentError
from chatmpc_core.language.quantities import reads_targets
from chatmpc_core.language.intents import IntentSpec, combine, load_intents

# Sentences end where the bundled patterns' ``[^.]*`` stops; "!" and "?" only end a clause, so
# "Careful!! The vase!" is still read as one request.
_SENTENCES = re.compile(r"[.;\n\r]+")
_CONNECTIVES = re.compile(
    r"\s*(?:[,!?]+|\b(?:but|and|while|whereas|although|though|however|yet|also|plus|and then)\b)\s*",
    re.IGNORECASE,
)
_WORDS = re.compile(r"[a-z0-9_']+", re.IGNORECASE)
_FILLERS = {"the", "a", "my", "your", "that", "this", "and", "or", "too", "also", "as", "well", "both", "either", "with"}


class RegexParams(Params):
    intents: ConfigPath = Field(description="Intents YAML file (relative to the config file).")
    case_sensitive: bool = Field(False, description="Match letter case exactly.")
    max_clause_chars: int = Field(
        160, ge=20, le=2000,
        description="Longest piece of text a pattern is tried on; longer clauses are cut at "
        "spaces. Keeps the time linear in the prompt's length.",
    )
    split_clauses: bool = Field(
        True,
        description="Match clause by clause, so one prompt may set several parameters (false: "
        "the first match in the whole prompt wins, as in the paper).",
    )


@reads_targets  # numbers in a prompt become targets (chatmpc_core.language.quantities)
class RegexExtractor(IntentExtractor):
    Params = RegexParams

    def __init__(self, params: RegexParams, context) -> None:
        super().__init__(params, context)
        path = context.resolve(params.intents)
        if not path.exists():
            raise ComponentError(f"intents file not found: {path}", "intents")
        self.intents = load_intents(path, [p.name for p in context.parameters])
        flags = 0 if params.case_sensitive else re.IGNORECASE
        self.compiled = []
        for intent in self.intents:
            for i, pattern in enumerate(intent.patterns):
                try:
                    self.compiled.append((intent, re.compile(pattern, flags)))
                except re.error as exc:
                    raw = RawConfig(*read_yaml(path), files=[path])
                    where = ("intents", intent.name, "patterns", i)
                    raise ConfigError(raw.problem(where, f"bad regex: {exc}")) from None
        if not self.compiled:
            raise ComponentError(f"{path} has no patterns for the regex extractor", "intents")
        self._single = {
            (k, v): i for i in reversed(self.intents) for k, v in i.marker.items()
            if v and sum(1 for s in i.marker.values() if s) == 1
        }

    def match(self, text: str) -> IntentSpec | None:
        """The first intent (in file order) with a pattern that matches ``text``."""
        for intent, pattern in self.compiled:
            if pattern.search(text):
                return intent
        return None

    def clauses(self, prompt: str) -> list[list[str]]:
        """The prompt's sentences, each a list of clauses of at most ``max_clause_chars``."""
        cap = self.params.max_clause_chars
        out = []
        for sentence in _SENTENCES.split(prompt):
            pieces = []
            for clause in _CONNECTIVES.split(sentence) if self.params.split_clauses else [sentence]:
                clause = clause.strip()
                while len(clause) > cap:
                    cut = clause.rfind(" ", 0, cap)
                    cut = cut if cut > 0 else cap
                    pieces.append(clause[:cut])
                    clause = clause[cut:].strip()
                if clause:
                    pieces.append(clause)
            if pieces:
                out.append(pieces)
        return out

    def extract(self, prompt: str) -> Intent:
        if not self.params.split_clauses:
            for sentence in self.clauses(prompt):
                for piece in sentence:
                    found = self.match(piece)
                    if found is not None:
                        return combine(prompt, [found], self.intents, 1.0)
            return Intent.not_understood(prompt)
        cap = self.params.max_clause_chars
        matched: list[IntentSpec] = []
        for sentence in self.clauses(prompt):
            pending = ""
            for clause in sentence:
                alone = self.match(clause)
                found = alone
                # Words left over wait for the object they speak of ("Careful!! The vase!"); words
                # that name an object of their own are not lent to the next one.
                if pending and self._names(pending):
                    pending = ""
                if pending and len(pending) + len(clause) + 2 <= cap:
                    merged = f"{pending}, {clause}"
                    together = self.match(merged)
                    if together is not None and alone is not None and together is not alone:
                        # Read with what came before, the clause may mean the opposite ("don't
                        # have to be so careful, and cautious about the vase"): let both stand,
                        # so opposite signs become a question instead of a guess.
                        if set(together.marker) & set(alone.marker):
                            matched.append(together)
                    elif together is not None:
                        found = together
                else:
                    merged = clause
                if found is not None:
                    matched.append(found)
                    pending = ""
                    continue
                pending = merged
            if pending and matched:
                same = self._same_way(pending, matched[-1])
                if same is not None:
                    matched.append(same)
        return combine(prompt, matched, self.intents, 1.0)

    def _names(self, text: str) -> set[str]:
        words = {w.lower() for w in _WORDS.findall(text)}
        return {k for (k, _) in self._single if k.lower() in words}

    def _same_way(self, clause: str, previous: IntentSpec) -> IntentSpec | None:
        """For a sentence's last words that only name another parameter ("..., and the toy
        too"), the intent that moves it the way ``previous`` moved its own."""
        words = [w.lower() for w in _WORDS.findall(clause)]
        if len(previous.marker) != 1 or not words:
            return None
        (_, sign), = previous.marker.items()
        named = [k for (k, s) in self._single if s == sign and k.lower() in words]
        if len(named) != 1 or set(words) - _FILLERS - {named[0].lower()}:
            return None
        return self._single[(named[0], sign)]


@hookimpl
def register_extractors(register):
    register("regex", RegexExtractor)
