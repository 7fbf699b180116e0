"""A prompt's parts: which groups of intents it mentions, and the words about each.

"Give the vase more room, but you can go closer to the toy" speaks of two parameters. The words
that name a group's object are learned from the intents file: the stems found in most of the
group's examples and in few of the other groups' ("vase", "toy", "left"). A prompt that names
objects of two or more groups is cut into clauses (at punctuation and connectives); each clause
goes to the group it names, a clause naming none to the part before it (or after it, at the
start). A part that says nothing but the object ("... and the toy") takes the direction of the
part before it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Callable, Sequence

from chatmpc_plugins.extractors.sbert.lexicon import FUNCTION_WORDS, spell_out, stem, tokens
from chatmpc_plugins.extractors.sbert.signs import REPORT_ONLY

CONNECTIVES = frozenset(
    "but and while whereas though although however yet plus nor except instead when because since".split()
)
MENTION_SHARE = 0.6
"""A mention word is in at least this share of its group's examples ..."""
MENTION_ELSEWHERE = 0.15
"""... and in at most this share of any other group's."""


def mention_words(texts: Sequence[str], groups: Sequence[int], speller=None) -> dict[int, frozenset[str]]:
    """The stems that name each group's object, learned from its examples."""
    stems_of = [{stem(w) for w in tokens(t) if w.isalpha() and w not in FUNCTION_WORDS} for t in texts]
    out = {}
    for g in sorted(set(groups)):
        mine = [s for s, h in zip(stems_of, groups) if h == g]
        others = {h: [s for s, k in zip(stems_of, groups) if k == h] for h in set(groups) if h != g}
        words = set()
        for w in set().union(*mine):
            if sum(w in s for s in mine) < MENTION_SHARE * len(mine):
                continue
            if all(sum(w in s for s in rows) <= MENTION_ELSEWHERE * len(rows) for rows in others.values()):
                words.add(w)
        out[g] = frozenset(words)
    return out


COMPARATIVES = {"more": 1, "less": -1, "fewer": -1}
ECHOES = frozenset("both too either neither nor same goes likewise ditto also applies".split())
"""Words of a part that only says "the same for this one" ("the toy too", "same goes for the
vase", "and neither does the toy")."""
ALL_OF_THEM = frozenset("both them all each either two".split())
"""A clause with one of these and no object of its own speaks of every part ("..., go wider
round both of them")."""
"""A part that says only one of these (besides the words of the part before it) is elliptic:
"the toy needs more room; the vase needs less"."""


_DEGREE = {("too", "much"): "more", ("too", "little"): "less", ("not", "enough"): "less", ("too", "few"): "less",
           ("barely", "any"): "less", ("hardly", "any"): "less", ("loads", "of"): "more", ("lots", "of"): "more",
           ("plenty", "of"): "more"}
_SAME_AS_MORE = {"grow": "more", "increase": "more", "widen": "more", "enlarge": "more", "expand": "more",
                 "shrink": "less", "reduce": "less", "decrease": "less", "narrow": "less"}


# Verbs that say nothing of a direction by themselves ("you're giving the vase | and the toy way too
# much room"): a part of only these says nothing of its own.
_NO_DIRECTION = frozenset("giving give gives leaving leave leaves keeping making taking".split())
_SIMILES = frozenset({("like", "it's"), ("like", "its"), ("like", "they're"), ("like", "theyre"), ("like", "it"),
                      ("like", "they"), ("as", "if"), ("as", "though")})


def _degrees(words: list[str]) -> list[str]:
    """ "too much" read as "more", "too little" as "less", for parts that say only that ("too
    much margin on the toy, too little on the vase")."""
    out, i = [], 0
    while i < len(words):
        pair = tuple(words[i:i + 2])
        if pair in _DEGREE:
            out.append(_DEGREE[pair])
            i += 2
        elif pair in _SIMILES:
            break  # a simile describes the object: "... the toy like they're landmines"
        else:
            out.append(_SAME_AS_MORE.get(words[i], words[i]))
            i += 1
    return out


@dataclass(frozen=True)
class Part:
    groups: frozenset[int]
    text: str
    bare: bool
    """It says nothing but the object ("... and the toy")."""
    echo: bool = False
    """It says "the same" of its object ("also the toy, ...", "same goes for the vase"): where its
    own words name no direction, it takes its neighbour's."""
    relation: int | None = None
    """For an elliptic part: +1 when it says what the part before it said, -1 the opposite
    ("less" after "more"), 0 when it cannot be told."""


def _clauses(text: str, correct) -> list[list[str]]:
    clauses: list[list[str]] = [[]]
    for token in tokens(text):
        if token in ".,;:!?" or token in CONNECTIVES:
            if clauses[-1]:
                clauses.append([])
        else:
            clauses[-1].append(correct(token) if correct and token not in FUNCTION_WORDS else token)
    return [c for c in clauses if c]


def naming_clauses(text: str, mentions: dict[int, frozenset[str]], correct=None) -> dict[int, list[str]]:
    """Per group, the clauses of ``text`` that name its object: "keep away from the vase, but
    you can go closer to the vase" has two about the vase (which may contradict each other)."""
    word_group = {w: g for g, ws in mentions.items() for w in ws}
    out: dict[int, list[str]] = {}
    for clause in _clauses(text, correct):
        for g in {word_group[stem(w)] for w in clause if stem(w) in word_group}:
            out.setdefault(g, []).append(" ".join(clause))
    return out


def split(text: str, mentions: dict[int, frozenset[str]], correct: Callable[[str], str] | None = None) -> list[Part]:
    """The parts of ``text``, one per run of clauses about one group; a single part (or none)
    when the text names fewer than two groups."""
    word_group = {w: g for g, ws in mentions.items() for w in ws}
    clauses = _clauses(text, correct)
    named = [frozenset(word_group[stem(w)] for w in c if stem(w) in word_group) for c in clauses]
    if len(set().union(*named)) < 2:
        return []
    runs: list[tuple[frozenset[int], list[list[str]]]] = []
    pending: list[list[str]] = []  # clauses before the first named object
    shared: list[list[str]] = []  # clauses about all of them
    for clause, groups in zip(clauses, named):
        if not groups and ALL_OF_THEM & set(clause):
            shared.append(clause)
        elif not groups:
            if runs:
                runs[-1][1].append(clause)
            else:
                pending.append(clause)
        elif runs and runs[-1][0] == groups:
            runs[-1][1].append(clause)
        else:
            runs.append((groups, [*pending, clause]))
            pending = []
    parts: list[Part] = []
    previous: set[str] = set()
    for groups, run in runs:
        own = [w for w in _degrees([w for c in run for w in c])
               if w not in FUNCTION_WORDS and stem(w) not in word_group and w not in ECHOES and w not in ("well", "then")
               and w not in REPORT_ONLY and w not in _NO_DIRECTION]
        run = run + shared
        words = _degrees([w for c in run for w in c])
        content = [w for w in words if w not in FUNCTION_WORDS and stem(w) not in word_group
                   and w not in ECHOES and w not in ("well", "then") and w not in REPORT_ONLY and w not in _NO_DIRECTION]
        relation = None
        said = [w for w in content if w not in previous]
        if parts and own and not [w for w in own if w not in previous]:
            # it repeats the part before: "less room for the toy, less for the vase", "... way
            # out around the vase and way out around the toy"
            relation = 1
        elif parts and said and all(w in COMPARATIVES for w in said):
            before = {COMPARATIVES[w] for w in previous if w in COMPARATIVES}
            mine = {COMPARATIVES[w] for w in said}
            relation = (1 if before == mine else -1) if len(before) == 1 and len(mine) == 1 else 0
        # Clauses stay clauses: a negation in one does not reach into the next.
        echo = bool(ECHOES & set(words)) and not shared
        parts.append(Part(groups, ", ".join(" ".join(c) for c in run), bare=not content, echo=echo,
                          relation=relation))
        previous = set(own)
    return parts


_REPORT_BREAK = re.compile(r"[;.!?]+|\b(?:and|plus|while|whilst|whereas|also|but|as well as)\b|,?\s*(?=\banother\b)")


def report_clauses(text: str) -> list[str]:
    """A prompt cut where a second report may begin ("... dead ahead, and a jogger on the left",
    "deer in front, another deer front right"): its clauses, lower case, in normal spelling."""
    pieces = _REPORT_BREAK.split(spell_out(text))
    return [" ".join(p.split()) for p in pieces if p and p.strip(" ,")]
