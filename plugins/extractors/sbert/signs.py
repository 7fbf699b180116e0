"""The signs of a prompt's words: reports, verdicts, assurances and contact read clause by
clause (``signed_terms``), adjacent word pairs, and the index of the terms the examples use
(``Vocabulary``). The word lists, the stemmer, the speller and the clauses are in ``lexicon.py``.
"""

from __future__ import annotations

import functools
from typing import Sequence

import numpy as np

from chatmpc_plugins.extractors.sbert.lexicon import (  # noqa: F401
    APPROVALS,
    CLAUSE_NEGATIONS,
    CONTACT,
    DEFICIENCY_PAIRS,
    EXCESS_PAIRS,
    EXCESS_WORDS,
    FUNCTION_WORDS,
    INTENSIFIERS,
    LOCAL_NEGATIONS,
    LOCAL_SCOPE,
    PERMISSIONS,
    PERMIT,
    Speller,
    VERDICT_WORDS,
    WORD_CLASSES,
    _APPROVAL_FILLERS,
    _ASSURED,
    _CONTACT,
    _CONTACT_STEMS,
    _NARROW_TOKEN,
    _PERMIT,
    _classes,
    _clauses,
    _clauses_after,
    _qualifies,
    stem,
    tokens,
)


# A clause that tells what the robot did or does ("you went so near", "you left a whole metre",
# "you keep looping far out") is a complaint about it: the user wants the opposite. Its subject
# is "you", its verb a past or progressive form, and nothing in it asks ("can", "should", ...).
REPORT_SUBJECTS = frozenset("you you're youre you've robot bot machine unit".split())
REPORT_VERBS = frozenset(
    """went made gave left came got kept keep keeps took drove ran swung flew cut stayed passed treat
    treats treated treating
    did had were was are is always still didn't didnt wasn't weren't""".split()
)
REQUEST_WORDS = frozenset(
    """can could may might should must need needs have has will would shall ought please want
    wanted let you'll you'd i'd rather wish prefer if better""".split()
)
# The verbs of a report say that it is one, nothing about the direction.
REPORT_ONLY = frozenset("went made gave came got kept took drove ran swung flew had did".split())
_REPORT_SKIP = frozenset("really just always still totally completely so all actually literally like sort kind of kinda".split())
# An imperative contact verb permits the contact: "skim the vase", "brush past it".
_IMPERATIVE_LEAD = frozenset("please just go ahead and then ok okay".split())


_WISHES = frozenset("i'd rather prefer wish want wanted hope would better happier appreciate grateful".split())
_PACE = frozenset(stem(w) for w in "slow slows slowly tiptoe crawl crawls creep creeps".split())
_WITNESS = frozenset("watching watched seeing saw".split())
_VERDICTS = frozenset("fine ok okay alright good allowed safe acceptable cool great".split())
_HABITUAL = frozenset("always keep keeps kept constantly still never".split())
_COPULAS = frozenset("is are be it's its not isn't aren't that's thats was were".split())
_DEMONSTRATIVE = frozenset("that's that this it's it".split())


_PAST_LEAD = REPORT_ONLY | {"passed", "stayed", "kept", "swerved", "squashed"}


_IT_VERBS = REPORT_ONLY | frozenset(
    "keeps kept stays stayed goes makes gives takes leaves swings swung slows slowed circles cut passed".split())
# "closer to the vase than last time": a comparison with what was done before.
_BEFORE = frozenset({("than", "last"), ("than", "before"), ("than", "yesterday"), ("than", "usual"), ("than", "ever")})
_INTERJECTIONS = frozenset("ugh oh wow god jeez seriously man honestly argh hmm sigh".split())


_MODAL_VERBS = frozenset("can could may might should must need needs have has will would shall ought".split())


def _asks(clause: list[str]) -> bool:
    """A wish or a request: "please", "I'd rather", or a modal with "you" ("can you", "you should"),
    not any modal ("... and she will be mad")."""
    if (REQUEST_WORDS - _MODAL_VERBS) & set(clause):
        return True
    return any((a in _MODAL_VERBS and b == "you") or (a == "you" and b in _MODAL_VERBS)
               for a, b in zip(clause, clause[1:]))


def _is_report(clause: list[str]) -> bool:
    # Not a wish or a permission, and not of what the robot does to the speaker ("you're
    # frightening me").
    if _asks(clause) or PERMISSIONS & set(clause):
        return False
    if any(w in REPORT_SUBJECTS and {"me", "us"} & set(clause[n + 1:n + 4]) for n, w in enumerate(clause)):
        return False
    # "it made a giant loop", "it keeps this huge gap": the robot, by a verb of a report.
    if "why" in clause and any(w in REPORT_SUBJECTS for w in clause):  # "why are you scared of it?"
        return True
    if any(pair in _BEFORE for pair in zip(clause, clause[1:])):
        return True
    roomy = any("#room" in _classes(w) for w in clause)
    spatial = any({"#room", "#near", "#far"} & set(_classes(w)) or stem(w) in _PACE for w in clause)
    if spatial and any(w == "it" and n + 1 < len(clause) and clause[n + 1] in _IT_VERBS
                       for n, w in enumerate(clause)):
        return True
    rest = [w for w in clause if w not in _INTERJECTIONS]
    # "another massive detour", "what a detour"; "there was loads of room": a distance kept.
    if roomy and rest and (rest[0] in ("another", "what") or rest[:2] in (["there", "was"], ["there", "were"])
                           or rest[:1] == ["there's"] and "plenty" in rest):
        return True
    lead = [w for w in clause if w not in ("then", "and", "also", "just", "oh")][:1]
    if lead and (lead[0] in _PAST_LEAD or (lead[0].endswith("ed") and len(lead[0]) > 4)):
        return True  # "..., and then gave the vase a huge gap": the subject said before
    # "That's a huge detour", "that was a lot of space": a verdict on a distance kept.
    if clause[0] in _DEMONSTRATIVE and any("#room" in _classes(w) for w in clause) and (
            clause[0].endswith("'s") or (len(clause) > 1 and clause[1] in ("was", "is"))):
        return True
    for i, word in enumerate(clause):
        if word not in REPORT_SUBJECTS:
            continue
        if i > 0 and clause[i - 1] in _WITNESS:  # "watching you crawl the long way round"
            return True
        if i + 1 < len(clause) and clause[i + 1] in _HABITUAL:  # "you always take this massive swing"
            return True
        rest = [w for w in clause[i + 1:i + 5] if w not in _REPORT_SKIP]
        if word in ("you're", "youre"):  # "you're staying miles away", "you're scared of it"
            return bool(rest)
        if rest and (rest[0] in REPORT_VERBS or (rest[0].endswith("ed") and len(rest[0]) > 4)):
            return True
    return False


_MODALS = frozenset("can may could might".split())


def _you_may(clause: list[str]) -> bool:
    """ "you can brush past it", not "it could get caught"."""
    return any(a == "you" and b in _MODALS for a, b in zip(clause, clause[1:]))


def _imperative_contact(clause: list[str]) -> bool:
    for word in clause:
        if word in _IMPERATIVE_LEAD:
            continue
        return word in _CONTACT and not word.endswith(("ing", "ed"))  # the bare verb: "skim", "shave"
    return False


def _is_verdict(clause: list[str]) -> bool:
    """Nothing but a verdict on what came before: "kinda silly", "no need", "a bit much"."""
    words = [w for w in clause if w not in FUNCTION_WORDS]
    return bool(words) and all(w in VERDICT_WORDS or w in ("no", "not", "isn't", "wasn't") for w in words) \
        and any(w in VERDICT_WORDS for w in words)


def signed_terms(text: str, correct=None, collapse: bool = True) -> list[tuple[str, int]]:
    """The prompt's content words (stemmed), each with +1, or -1 where a negation covers it;
    plus the word classes of those words, and ``#contact`` for a complaint about contact.
    ``correct`` maps a word to its known spelling (a :class:`Speller`).

    Per clause: a complaint about contact is one term; excess ("too", "so close", "wasting")
    flips what is overdone; a report of what the robot did ("you went so near", "you left a
    whole metre") flips once, as a complaint; a clause that is only a verdict ("..., kinda
    silly", "..., no need") marks the clause before it as overdone. ``collapse=False`` keeps a
    complaint's own words beside ``#contact`` (which object, which place: "a broken-down car
    front left" still names the left)."""
    clauses = []  # [terms, mode] with mode "contact", "excess", "report" or ""
    wished = False  # "I'd prefer it | if you stayed further": the wish covers the next clause
    for clause, after in _clauses_after(text, correct):
        wished = wished and after == "if"
        if clauses and _is_verdict(clause):
            if clauses[-1][1] in ("", "report"):
                clauses[-1][1] = "excess"
            continue
        if clauses and LOCAL_NEGATIONS & set(clause) and all(w in LOCAL_NEGATIONS or w in FUNCTION_WORDS for w in clause):
            # "Vase margin: smaller."; after a complaint of excess ("... was too big, reduce
            # please") it says the same as the complaint
            if clauses[-1][1] not in ("excess", "contact"):
                clauses[-1][0] = [(t, -s) for t, s in clauses[-1][0]]
            continue
        terms: list[tuple[str, int]] = []
        sign, left, negated, excess = 1, None, False, False
        # "you can brush past it", "skim the vase", "even if you touch it nothing happens"
        permitted = (bool(PERMISSIONS & set(clause) - _MODALS) or _you_may(clause) or _imperative_contact(clause)
                     or _ASSURED in clause)
        complaint = judged = assured = False
        i = 0
        while i < len(clause):
            word = clause[i]
            if i + 1 < len(clause) and (word, clause[i + 1]) in EXCESS_PAIRS:
                excess = True
                i += 2
                continue
            if i + 1 < len(clause) and (word, clause[i + 1]) in DEFICIENCY_PAIRS:
                i += 2
                continue
            if word == "too" and i == len(clause) - 1:
                pass  # "... and the toy too": also, not excess
            elif word in INTENSIFIERS and i + 1 < len(clause) and _qualifies(clause[i + 1]):
                excess = True
            elif word in EXCESS_WORDS:
                excess = True
            elif (word in CLAUSE_NEGATIONS or word.endswith("n't")) and clause[i + 1:] and all(
                    w in _VERDICTS or w in FUNCTION_WORDS for w in clause[i + 1:]) and terms:
                # "near the toy is not fine": the verdict is on all that came before it
                terms = [(t, -s) for t, s in terms] + [("#fine", -1)]
                negated = True
                break
            elif word in CLAUSE_NEGATIONS or word.endswith("n't"):
                j = i + 1
                while j < len(clause) and clause[j] in _APPROVAL_FILLERS:
                    j += 1
                if j < len(clause) and clause[j] in APPROVALS:
                    terms += [(f"no {stem(clause[j])}", sign), ("#fine", sign)]
                    i = j + 1
                    continue
                sign, left, negated = -sign, None, True
            elif word in LOCAL_NEGATIONS and not any(w not in FUNCTION_WORDS for w in clause[i + 1:]):
                # "vase margin -> smaller", "that detour was completely unnecessary": all before it
                terms = [(t, -s) for t, s in terms]
                negated = True
            elif word in LOCAL_NEGATIONS:
                sign, left, negated = -sign, LOCAL_SCOPE, True
                judged = judged or word.startswith(("unnecessar", "needless"))
            elif (stem(word) == stem(_NARROW_TOKEN) and not (permitted and sign > 0)) or (stem(word) in _CONTACT_STEMS and not (permitted and sign > 0)):
                complaint = True
            elif stem(word) in _CONTACT_STEMS or stem(word) == stem(_NARROW_TOKEN):  # permitted: "you can brush past it"
                terms += [(stem(word), sign), ("#near", sign)]
            elif word == _ASSURED:
                assured = True
            elif word in REPORT_ONLY or (word in ("ok", "okay") and i == len(clause) - 1 and i > 0
                                         and clause[i - 1] not in _COPULAS):
                pass  # "you went ...", "... ok": says nothing of the direction
            elif word not in FUNCTION_WORDS:
                terms.append((stem(word), sign))
                terms += [(c, sign) for c in _classes(word)]
                if left is not None:
                    left -= 1
                    if left == 0:
                        sign, left = -sign, None
            i += 1
        permit = _PERMIT.search(" ".join(clause))
        if permit is not None and not complaint:
            before = " ".join(clause)[: permit.start()].split()
            permit_sign = -1 if any(w in CLAUSE_NEGATIONS or w.endswith("n't") for w in before) else 1
        if complaint:
            # The clause tells of contact that happened or must not: its other words describe
            # the event ("you cut it fine *near* the vase"), not the wish.
            clauses.append([[(CONTACT, 1)] + ([] if collapse else terms), "contact"])
        elif excess and not negated:
            clauses.append([terms, "excess"])
        elif not excess and not judged and not wished and after != "if" and _is_report(clause):
            clauses.append([terms, "report"])
        else:
            clauses.append([terms, ""])
        # "I'd prefer it | if you ...", "I wouldn't mind at all | if you got closer"; not "I'd
        # prefer you didn't ..., | it slows everything down"
        wished = bool(_WISHES & set(clause[-2:]) or (PERMISSIONS | {_ASSURED}) & set(clause[-3:]))
        if permit is not None and not complaint:  # after the flips: "you can stop being so careful"
            clauses.append([[(PERMIT, permit_sign)], ""])
        if assured:  # "it won't break": said of the object, whatever the clause says of the robot
            clauses.append([[("#fine", 1)], ""])
    out: list[tuple[str, int]] = []
    for terms, mode in clauses:
        out += [(t, -s) for t, s in terms] if mode in ("excess", "report") else terms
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
        self.plain_terms = functools.lru_cache(maxsize=512)(self._plain_terms)
        for text in texts:
            for term, _ in (*signed_terms(text, self.speller), *signed_terms(text, self.speller, collapse=False)):
                self.index.setdefault(term, len(self.index))
            for pair in word_pairs(text):
                self.pairs.setdefault(pair, len(self.pairs))

    def __len__(self) -> int:
        return len(self.index)

    def _terms(self, text: str) -> tuple[tuple[str, int], ...]:
        return tuple(signed_terms(text, self.speller))

    def _plain_terms(self, text: str) -> tuple[tuple[str, int], ...]:
        """Every word, a complaint's too: what the prompt speaks of, for the group."""
        return tuple(signed_terms(text, self.speller, collapse=False))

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
