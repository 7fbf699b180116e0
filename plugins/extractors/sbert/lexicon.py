"""The words of a prompt and their signs: English negation, diminishers, excess, clauses.

Nothing here knows a domain; the lists are English function words and a light stemmer.
"""

from __future__ import annotations

import functools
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
EXCESS_WORDS = frozenset(
    """too overly excessively waste wasting wasted wastes such excessive ridiculous ridiculously
    absurd absurdly crazy insane silly overkill pointless""".split()
)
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
    some any up as one then now next time really nearly almost practically basically""".split()
)
_TOKEN = re.compile(r"[a-z]+(?:'[a-z]+)?|[.,;:!?]")

# Chat spelling, before anything else: "u r 2 close 2 the vase".
_CHAT = {"u": "you", "r": "are", "ur": "you're", "pls": "please", "plz": "please", "thx": "thanks"}
_TWO = re.compile(r"\b2\b(?=\s+(\w+))")

# Words of contact: a complaint ("you nearly hit it", "I don't want you bumping it") asks for
# *more* distance whatever its grammar; only a permission ("you can brush past it") asks for less.
# Outside a permission they all read as one term, so what the examples teach about "knocked"
# holds for "clipped" too.
CONTACT = "#contact"
_CONTACT_WORDS = """hit hitting bump bumping knock knocking clip clipping graze grazing scrape scraping
    brush brushing touch touching crash crashing smash smashing ram ramming strike striking
    collide colliding nudge nudging topple toppling squish squishing squash squashing crush
    crushing flatten flattening skim skimming shave shaving scratch scratching tip tipping
    whack bash ding""".split()
PERMISSIONS = frozenset("can may could might ok okay fine alright allowed free safe welcome".split())
# Idioms of a narrow escape, read as contact: "that was a close shave", "you cut it fine".
_NARROW = re.compile(
    r"\b(near miss|near thing|close shave|close call|close one|cut it (really |very |a bit |too )?(fine|close)"
    r"|on top of|within an inch|(a |one )?hair(s|'s)? (away|breadth|width)|inches from|an inch from"
    # "whoa, that was really close to the vase": said of what just happened, a near miss.
    r"|(that|it|this) (was|is|'s|got|came|went)( really| very| so| pretty| way| super| awfully| quite"
    r"| a bit| a little| too)? (close|near|tight))\b"
)
_NARROW_TOKEN = "narrowescape"
# "Oh no, you nearly hit it": an exclamation, not a negation.
_INTERJECTION = re.compile(r"\b(oh|uh|ah) no\b")
# Word classes: a word the examples never use still counts through its class ("room" with
# "space", "gap", "berth"); the class term carries the word's sign.
WORD_CLASSES = {
    "#room": """room space gap berth clearance margin distance buffer detour circle loop swerve
        swing berth leeway spacing""",
    "#near": """close closer closely near nearer nearby beside tight tighter tightly hug
        tighten approach past alongside""",
    "#far": "far farther further away back clear off wide wider widely avoid dodge evade",
    "#caution": """careful carefully cautious caution care worry worried fuss nervous scared
        afraid anxious tiptoe wary timid gentle fear""",
}
# "so close", "so careful", "such a huge gap": excess when "so" qualifies a word of a class.
_SO_TARGET_SUFFIXES = ("ly", "ful", "ous")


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


_CONTACT = frozenset(_CONTACT_WORDS)
_CONTACT_STEMS = frozenset(stem(w) for w in _CONTACT_WORDS)
_CLASS_OF: dict[str, list[str]] = {}
for _name, _words in WORD_CLASSES.items():
    for _w in _words.split():
        for _key in {_w, stem(_w)}:
            if _name not in _CLASS_OF.setdefault(_key, []):
                _CLASS_OF[_key].append(_name)


def normalise(text: str) -> str:
    """Lower case, one apostrophe, chat spelling spelled out, narrow-escape idioms as one word."""
    text = text.lower().replace("\u2019", "'")
    text = _INTERJECTION.sub("oh", text)
    text = _TWO.sub(lambda m: "to" if m.group(1) in FUNCTION_WORDS else "too", text)
    text = " ".join(_CHAT.get(w, w) for w in text.split(" "))
    return _NARROW.sub(_NARROW_TOKEN, text)


def tokens(text: str) -> list[str]:
    return _TOKEN.findall(normalise(text))


class Speller:
    """Meets a misspelt word with the one known word one edit away ("carefull", "rigth").

    ``dictionary``: words that are spelt right whatever the examples know ("sticking" is not
    a misspelt "striking"); without one, every unknown word may be corrected."""

    MIN_LENGTH = 5

    def __init__(self, words, dictionary=frozenset()) -> None:
        self.known = set(words)
        self.dictionary = dictionary
        self.deletes: dict[str, set[str]] = {}
        for w in self.known:
            if len(w) >= self.MIN_LENGTH - 1:
                for d in self._deletes(w):
                    self.deletes.setdefault(d, set()).add(w)

    @staticmethod
    def _deletes(word: str) -> set[str]:
        return {word, *(word[:i] + word[i + 1:] for i in range(len(word)))}

    def __call__(self, word: str) -> str:
        if word in self.known or word in self.dictionary or len(word) < self.MIN_LENGTH or not word.isalpha():
            return word
        found = set().union(*(self.deletes.get(d, set()) for d in self._deletes(word)))
        return next(iter(found)) if len(found) == 1 else word


def _clauses(text: str, correct=None):
    clause: list[str] = []
    for token in tokens(text):
        if correct is not None and token not in FUNCTION_WORDS:
            token = correct(token)
        if token in ".,;:!?" or token in CLAUSE_BREAKS:
            if clause:
                yield clause
            clause = []
        else:
            clause.append(token)
    if clause:
        yield clause


def _classes(word: str) -> list[str]:
    if word in _CLASS_OF:
        return _CLASS_OF[word]
    root = stem(word)
    # Not through a dropped final "e" alone: "huge" is no form of "hug".
    return [] if word == root + "e" else _CLASS_OF.get(root, [])


def _qualifies(word: str) -> bool:
    return bool(_classes(word)) or word.endswith(_SO_TARGET_SUFFIXES)


def signed_terms(text: str, correct=None) -> list[tuple[str, int]]:
    """The prompt's content words (stemmed), each with +1, or -1 where a negation covers it;
    plus the word classes of those words, and ``#contact`` for a complaint about contact.
    ``correct`` maps a word to its known spelling (a :class:`Speller`)."""
    out: list[tuple[str, int]] = []
    for clause in _clauses(text, correct):
        terms: list[tuple[str, int]] = []
        sign, left, negated, excess = 1, None, False, False
        permitted = bool(PERMISSIONS & set(clause))
        complaint = False
        i = 0
        while i < len(clause):
            word = clause[i]
            if i + 1 < len(clause) and (word, clause[i + 1]) in EXCESS_PAIRS:
                excess = True
                i += 2
                continue
            if word == "too" and i == len(clause) - 1:
                pass  # "... and the toy too": also, not excess
            elif word == "so" and i + 1 < len(clause) and _qualifies(clause[i + 1]):
                excess = True
            elif word in EXCESS_WORDS:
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
            elif word == _NARROW_TOKEN or (stem(word) in _CONTACT_STEMS and not (permitted and sign > 0)):
                complaint = True
            elif stem(word) in _CONTACT_STEMS:  # permitted: "you can brush past it"
                terms += [(stem(word), sign), ("#near", sign)]
            elif word not in FUNCTION_WORDS:
                terms.append((stem(word), sign))
                terms += [(c, sign) for c in _classes(word)]
                if left is not None:
                    left -= 1
                    if left == 0:
                        sign, left = -sign, None
            i += 1
        if complaint:
            # The clause tells of contact that happened or must not: its other words describe
            # the event ("you cut it fine *near* the vase"), not the wish.
            terms = [(CONTACT, 1)]
        elif excess and not negated:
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

    def __init__(self, texts: Sequence[str], dictionary=frozenset()) -> None:
        self.index: dict[str, int] = {}
        self.pairs: dict[str, int] = {}
        words = {w for text in texts for w in tokens(text) if w.isalpha()}
        words |= {w for ws in WORD_CLASSES.values() for w in ws.split()} | _CONTACT
        self.speller = Speller(words, dictionary)
        # A prompt's terms are read by several models in turn: compute them once.
        self.terms = functools.lru_cache(maxsize=512)(self._terms)
        for text in texts:
            for term, _ in signed_terms(text, self.speller):
                self.index.setdefault(term, len(self.index))
            for pair in word_pairs(text):
                self.pairs.setdefault(pair, len(self.pairs))

    def __len__(self) -> int:
        return len(self.index)

    def _terms(self, text: str) -> tuple[tuple[str, int], ...]:
        return tuple(signed_terms(text, self.speller))

    def vector(self, text: str, signed: bool, terms=None) -> np.ndarray:
        v = np.zeros(len(self.index), dtype=np.float32)
        for term, sign in self.terms(text) if terms is None else terms:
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
