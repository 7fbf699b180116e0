"""The words of a prompt and their signs: English negation, diminishers, excess, clauses.

Nothing here knows a domain; the lists are English function words and a light stemmer.
"""

from __future__ import annotations

import re
from typing import Sequence

import numpy as np

# A negation flips the sign of the content words after it, to the end of the clause ...
CLAUSE_NEGATIONS = frozenset(
    """not no never nothing none nobody without stop quit neither nor cannot dont doesnt didnt
    isnt arent wasnt cant wont neednt shouldnt wouldnt couldnt havent hasnt""".split()
)
# ... a diminisher only that of the next two ("less careful about the toy", "reduce the margin").
LOCAL_NEGATIONS = frozenset("less fewer reduce lower unnecessary unnecessarily needless needlessly".split())
LOCAL_SCOPE = 2
# Excess says the whole clause is overdone, the words before it too ("you keep too big a gap",
# "you avoid the vase so much"), unless the clause is negated already ("don't get too close",
# "don't worry so much"), where it only intensifies.
EXCESS_WORDS = frozenset("too overly excessively".split())
EXCESS_PAIRS = frozenset({("so", "much"), ("that", "much"), ("more", "than")})
# "No problem getting close", "not an issue": the negation is spent on the noun, and says the
# rest is fine.
APPROVALS = frozenset("problem problems issue issues worries harm trouble deal danger".split())
_APPROVAL_FILLERS = frozenset("a an any the big real".split())
CLAUSE_BREAKS = frozenset(
    "but because since when while if though although however otherwise".split()
)
# Words that carry neither an object nor a direction; dropping them keeps the few examples'
# weight on the words that do.
FUNCTION_WORDS = frozenset(
    """the a an to of it its you your you're yours i me my we us our is are am be being been
    was were that this these those please can could would will with about for from by on in at
    and so or there there's it's i'm do does did have has had get go just bit little very much
    some any up as one then now next time really""".split()
)
_TOKEN = re.compile(r"[a-z]+(?:'[a-z]+)?|[.,;:!?]")


def stem(word: str) -> str:
    """A light suffix stripper: enough to meet "closer" with "close", "carefully" with "careful"."""
    if word.endswith("ly") and len(word) >= 6:
        word = word[:-2]
    for suffix in ("iest", "ier", "est", "ing", "ers", "er", "ed", "es", "s"):
        rest = word[: -len(suffix)]
        # Not "across" → "acros", "cautious" → "cautiou", "steer" → "ste".
        if not word.endswith(suffix) or len(rest) < 3 or word.endswith(("ss", "us", "is")) or rest.endswith("e"):
            continue
        if len(rest) >= 4 and rest[-1] == rest[-2] and rest[-1] in "bdgmnpt":  # getting, bigger
            rest = rest[:-1]
        word = rest
        break
    if word.endswith("e") and len(word) >= 4:
        word = word[:-1]
    return word


def _clauses(text: str):
    clause: list[str] = []
    for token in _TOKEN.findall(text.lower().replace("\u2019", "'")):
        if token in ".,;:!?" or token in CLAUSE_BREAKS:
            if clause:
                yield clause
            clause = []
        else:
            clause.append(token)
    if clause:
        yield clause


def signed_terms(text: str) -> list[tuple[str, int]]:
    """The prompt's content words (stemmed), each with +1, or -1 where a negation covers it."""
    out: list[tuple[str, int]] = []
    for clause in _clauses(text):
        terms: list[tuple[str, int]] = []
        sign, left, negated, excess = 1, None, False, False
        i = 0
        while i < len(clause):
            word = clause[i]
            if i + 1 < len(clause) and (word, clause[i + 1]) in EXCESS_PAIRS:
                excess = True
                i += 2
                continue
            if word in EXCESS_WORDS:
                excess = True
            elif word in CLAUSE_NEGATIONS or word.endswith("n't"):
                j = i + 1
                while j < len(clause) and clause[j] in _APPROVAL_FILLERS:
                    j += 1
                if j < len(clause) and clause[j] in APPROVALS:
                    terms.append((f"no {stem(clause[j])}", sign))
                    i = j + 1
                    continue
                sign, left, negated = -sign, None, True
            elif word in LOCAL_NEGATIONS:
                sign, left, negated = -sign, LOCAL_SCOPE, True
            elif word not in FUNCTION_WORDS:
                terms.append((stem(word), sign))
                if left is not None:
                    left -= 1
                    if left == 0:
                        sign, left = -sign, None
            i += 1
        if excess and not negated:
            terms = [(t, -s) for t, s in terms]
        out += terms
    return out


def word_pairs(text: str) -> list[str]:
    """Adjacent words, function words included: "right in front" is not "right front"."""
    pairs = []
    for clause in _clauses(text):
        words = [stem(w) for w in clause]
        pairs += [f"{a} {b}" for a, b in zip(words, words[1:])]
    return pairs


class Vocabulary:
    """Index of the stems seen in the training examples; unseen stems are ignored."""

    def __init__(self, texts: Sequence[str]) -> None:
        self.index: dict[str, int] = {}
        self.pairs: dict[str, int] = {}
        for text in texts:
            for term, _ in signed_terms(text):
                self.index.setdefault(term, len(self.index))
            for pair in word_pairs(text):
                self.pairs.setdefault(pair, len(self.pairs))

    def __len__(self) -> int:
        return len(self.index)

    def vector(self, text: str, signed: bool) -> np.ndarray:
        v = np.zeros(len(self.index), dtype=np.float32)
        for term, sign in signed_terms(text):
            j = self.index.get(term)
            if j is not None:
                v[j] = v[j] + sign if signed else 1.0
        return v

    def pair_vector(self, text: str) -> np.ndarray:
        v = np.zeros(len(self.pairs), dtype=np.float32)
        for pair in word_pairs(text):
            j = self.pairs.get(pair)
            if j is not None:
                v[j] = 1.0
        return v
