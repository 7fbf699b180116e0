"""Distances in what people say: "at least 1.5 m from the vase", "within 30 cm of the toy".

One small parser shared by the bundled extractors. :func:`distances` finds the distance requests
of a text, :func:`targets` assigns each to the parameter whose object the sentence names, and
:func:`attach_targets` adds them to an extractor's :class:`Intent` (``Intent.targets``).

* Numbers: digits (``1.5``, ``1,5``, ``1/2``, ``½``) and words ("one and a half", "twenty-five",
  "half a", "a couple of", "a metre and a half", "three quarters of a metre").
* Units: metres, centimetres, millimetres, feet, inches (m, cm, mm, ft, in, ", ' ...); a number
  without a unit is no distance ("keep 2 from the vase" gives nothing).
* Relations: a lower limit ("at least", "no closer than", "a minimum of", "more than", or a
  bare distance to keep: "keep 1 m from the vase"), an upper limit ("within", "at most", "no
  further than", "as close as", or a distance to come to: "you can pass 30 cm from the toy"), a
  range ("between 1 and 2 m", "1 to 2 m", "1-2 m"), about ("around 1 m": ±10 %) and exactly (±5 %).
* Not targets: relative changes ("half a metre further", "30 cm closer") and negated ones
  ("no need to keep 2 m from the vase").

A distance from an object is its clearance: the distance to its edge (``min_clearance``).
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass, replace
from typing import Mapping, Sequence

from chatmpc_core.api.world import Intent, Target

UNITS = {
    "m": 1.0, "metre": 1.0, "metres": 1.0, "meter": 1.0, "meters": 1.0, "mtr": 1.0, "mtrs": 1.0,
    "cm": 0.01, "centimetre": 0.01, "centimetres": 0.01, "centimeter": 0.01, "centimeters": 0.01,
    "mm": 0.001, "millimetre": 0.001, "millimetres": 0.001, "millimeter": 0.001, "millimeters": 0.001,
    "ft": 0.3048, "foot": 0.3048, "feet": 0.3048, "'": 0.3048,
    "in": 0.0254, "inch": 0.0254, "inches": 0.0254, '"': 0.0254,
}
_ONES = {"zero": 0, "one": 1, "two": 2, "three": 3, "four": 4, "five": 5, "six": 6, "seven": 7,
         "eight": 8, "nine": 9, "ten": 10, "eleven": 11, "twelve": 12, "thirteen": 13,
         "fourteen": 14, "fifteen": 15, "sixteen": 16, "seventeen": 17, "eighteen": 18,
         "nineteen": 19}
_TENS = {"twenty": 20, "thirty": 30, "forty": 40, "fifty": 50, "sixty": 60, "seventy": 70,
         "eighty": 80, "ninety": 90}
_FRACTIONS = {"½": 0.5, "¼": 0.25, "¾": 0.75, "⅓": 1 / 3, "⅔": 2 / 3}
_PARTS = {"half": 0.5, "quarter": 0.25, "third": 1 / 3}

_TOKEN = re.compile(r"\d+(?:[.,]\d+)?(?:\s*/\s*\d+)?|[½¼¾⅓⅔]|[A-Za-z]+(?:-[A-Za-z]+)?|['\"]|[^\sA-Za-z\d]")
_SENTENCE_END = re.compile(r"(?<!\d)[.;!?\n]+|[.;!?]+(?=\s|$)")

_LOWER = ("at least", "no less than", "not less than", "no closer than", "not closer than",
          "never closer than", "no nearer than", "not nearer than", "a minimum of", "minimum of",
          "minimum", "min", "more than", "over", "a good", "a full", "clearance of", "at minimum")
_UPPER = ("at most", "no more than", "not more than", "no further than", "no farther than",
          "not further than", "not farther than", "within", "up to", "as close as", "as near as",
          "less than", "under", "a maximum of", "maximum of", "maximum", "max", "at maximum")
_ABOUT = ("about", "around", "roughly", "approximately", "approx", "circa", "nearly")
_EXACT = ("exactly", "precisely")
_APPROACH = {"come", "get", "go", "pass", "approach", "brush", "move", "drive", "cut", "run"}
_RELATIVE = {"more", "further", "farther", "extra", "closer", "nearer", "less", "additional"}
_REQUEST = {"keep", "stay", "give", "leave", "maintain", "hold", "remain", "pass", "come", "get", "go",
            "approach", "allow", "want", "need", "please", "distance", "clearance", "room", "space"}
_NEGATION = re.compile(r"\b(?:don'?t|do not|doesn'?t|no need|needn'?t|not necessary|never mind|stop)\b", re.I)
ABOUT_TOLERANCE = 0.10
EXACT_TOLERANCE = 0.05


@dataclass(frozen=True)
class Quantity:
    """A distance request found in a text: limits in metres (None: open) and where it was."""

    lower: float | None
    upper: float | None
    start: int
    end: int
    text: str
    explicit: bool = True
    """Said as a request: a relation ("at least", "within", a range) or a verb that asks
    ("keep", "stay", "pass"), and not in a question; "almost one metre tall" is not."""


@dataclass
class _Tok:
    text: str
    low: str
    start: int
    end: int


def _tokens(text: str) -> list[_Tok]:
    return [_Tok(m.group(), m.group().lower(), m.start(), m.end()) for m in _TOKEN.finditer(text)]


def _digits(tok: str) -> float | None:
    if tok in _FRACTIONS:
        return _FRACTIONS[tok]
    if "/" in tok:
        num, den = (float(x) for x in tok.replace(" ", "").split("/"))
        return num / den if den else None
    if re.fullmatch(r"\d+,\d{3}", tok):  # 1,000: thousands
        return float(tok.replace(",", ""))
    if re.fullmatch(r"\d+(?:[.,]\d+)?", tok):
        return float(tok.replace(",", "."))
    return None


def _number(toks: list[_Tok], i: int) -> tuple[float, int] | None:
    """A number starting at token i: (value, index after it)."""
    t = toks[i].low if i < len(toks) else ""
    value = _digits(t)
    if value is not None:
        j = i + 1
        if j < len(toks) and toks[j].low in _FRACTIONS:  # "1 ½"
            return value + _FRACTIONS[toks[j].low], j + 1
        if j < len(toks) and "/" in toks[j].low and "/" not in t:  # "1 1/2"
            return value + (_digits(toks[j].low) or 0.0), j + 1
        return value, j
    words = t.split("-")
    if words[0] in _TENS:
        value, j = _TENS[words[0]], i + 1
        unit = words[1] if len(words) > 1 else (toks[j].low if j < len(toks) else "")
        if unit in _ONES and 0 < _ONES[unit] < 10:
            value += _ONES[unit]
            j += 1 if len(words) == 1 else 0
        return _hundreds(toks, float(value), j)
    if t in _ONES:
        return _hundreds(toks, float(_ONES[t]), i + 1)
    if t in ("a", "an") and i + 1 < len(toks) and toks[i + 1].low == "hundred":
        return _hundreds(toks, 1.0, i + 1)
    if t in ("a", "an") and i + 2 < len(toks) and toks[i + 1].low == "couple" and toks[i + 2].low == "of":
        return 2.0, i + 3
    return None


def _hundreds(toks: list[_Tok], value: float, j: int) -> tuple[float, int]:
    if j < len(toks) and toks[j].low == "hundred":
        value, j = value * 100, j + 1
        if j + 1 < len(toks) and toks[j].low == "and":
            rest = _number(toks, j + 1)
            if rest is not None and rest[0] < 100 and _unit(toks, rest[1]) is not None:
                return value + rest[0], rest[1]
    return value, j


def _and_a_part(toks: list[_Tok], j: int) -> tuple[float, int]:
    """ " and a half" / " and three quarters" after a number or a unit: (added value, index)."""
    if j + 2 < len(toks) and toks[j].low == "and" and toks[j + 1].low in ("a", "an", "one"):
        part = toks[j + 2].low
        if part in _PARTS:
            return _PARTS[part], j + 3
    if j + 2 < len(toks) and toks[j].low == "and" and toks[j + 1].low in _ONES:
        part = toks[j + 2].low.rstrip("s")
        if part in _PARTS:
            return _ONES[toks[j + 1].low] * _PARTS[part], j + 3
    return 0.0, j


def _unit(toks: list[_Tok], j: int) -> tuple[float, int] | None:
    if j >= len(toks):
        return None
    t = toks[j].low
    if t == "in":
        # "30 in of the toy" but not "1 in front": only before words that end a distance.
        nxt = toks[j + 1].low if j + 1 < len(toks) else ""
        if nxt not in ("", "of", "from", "away", "between", ",", ".", ";", "!", "?", "to", "and"):
            return None
    if t in UNITS:
        return UNITS[t], j + 1
    return None


def _amount(toks: list[_Tok], i: int) -> tuple[float, int, int] | None:
    """A distance starting at token i: (metres, index after it, index of its number or 'half')."""
    t = toks[i].low
    # "half a metre", "a quarter of a metre", "three quarters of a metre"
    k = i + 1 if t in ("a", "an") and i + 1 < len(toks) and toks[i + 1].low in _PARTS else i
    count = 1.0
    if toks[k].low in _ONES and k + 1 < len(toks) and toks[k + 1].low.rstrip("s") in _PARTS:
        count, k = float(_ONES[toks[k].low]), k + 1
    part = toks[k].low.rstrip("s") if k < len(toks) else ""
    if part in _PARTS:
        j = k + 1
        if j < len(toks) and toks[j].low == "of":
            j += 1
        if j < len(toks) and toks[j].low in ("a", "an"):
            j += 1
        unit = _unit(toks, j)
        if unit is not None:
            return count * _PARTS[part] * unit[0], unit[1], i
        return None
    # "a metre (and a half)"
    if t in ("a", "an"):
        unit = _unit(toks, i + 1)
        if unit is not None and toks[i + 1].low not in ("in", "'", '"'):
            extra, j = _and_a_part(toks, unit[1])
            return (1.0 + extra) * unit[0], j, i
    number = _number(toks, i)
    if number is None:
        return None
    value, j = number
    extra, j2 = _and_a_part(toks, j)
    unit = _unit(toks, j2 if extra else j)
    if unit is not None:
        end = unit[1]
        if not extra:  # "one metre and a half"
            extra, end = _and_a_part(toks, end)
        return (value + extra) * unit[0], end, i
    return None


def _ends_with(words: Sequence[str], phrases: Sequence[str]) -> bool:
    return any(tuple(words[-len(p.split()):]) == tuple(p.split()) for p in phrases if len(words) >= len(p.split()))


def _relation(before: Sequence[str]) -> str | None:
    """The longest relation phrase the words before a number end with ("no more than" is an
    upper limit, not "more than")."""
    best, kind = 0, None
    for name, phrases in (("lower", _LOWER), ("upper", _UPPER), ("about", _ABOUT), ("exact", _EXACT)):
        for p in phrases:
            n = len(p.split())
            if n > best and _ends_with(before, (p,)):
                best, kind = n, name
    return kind


def _limits(value: float, before: list[str], after: str) -> tuple[float | None, float | None]:
    kind = _relation(before)
    if kind == "lower" or kind is None and after == "away":
        return value, None
    if kind == "upper":
        return None, value
    if kind == "about":
        return value * (1 - ABOUT_TOLERANCE), value * (1 + ABOUT_TOLERANCE)
    if kind == "exact":
        return value * (1 - EXACT_TOLERANCE), value * (1 + EXACT_TOLERANCE)
    if _APPROACH & set(before[-4:]) or (before[-1:] == ["to"] and _APPROACH & set(before[-5:])):
        return None, value
    return value, None


def _range(toks: list[_Tok], i: int) -> tuple[float, float, int] | None:
    """ "between 1 and 2 m", "from 1 to 2 m", "1 to 2 m", "1-2 m" starting at a number."""
    first = _number(toks, i)
    if first is None:
        return None
    a, j = first
    unit_a = _unit(toks, j)
    if unit_a is not None:
        j = unit_a[1]
    if j >= len(toks) or toks[j].low not in ("and", "to", "-", "–"):
        return None
    second = _number(toks, j + 1)
    unit_b = _unit(toks, second[1]) if second is not None else None
    if unit_b is None:
        return None
    lower, upper = sorted((a * (unit_a or unit_b)[0], second[0] * unit_b[0]))
    return (lower, upper, unit_b[1]) if lower < upper else None


def distances(text: str) -> list[Quantity]:
    """The distance requests of ``text``, in order."""
    toks = _tokens(text)
    out: list[Quantity] = []
    i = 0
    while i < len(toks):
        before = [t.low for t in toks[max(0, i - 6):i]]
        found = None
        span_start = i
        if i >= 1 and toks[i - 1].low in ("between", "from") or (i < len(toks) and _number(toks, i)):
            ranged = _range(toks, i)
            if ranged is not None:
                lower, upper, end = ranged
                found = (lower, upper, end)
                span_start = i - 1 if i >= 1 and toks[i - 1].low in ("between", "from") else i
        if found is None:
            amount = _amount(toks, i)
            if amount is not None:
                metres, end, _ = amount
                nxt = toks[end].low if end < len(toks) else ""
                found = (*_limits(metres, before, nxt), end)
        if found is None:
            i += 1
            continue
        lower, upper, end = found
        nxt = toks[end].low if end < len(toks) else ""
        clause = text[_clause_start(text, toks[span_start].start):toks[span_start].start]
        relative = nxt in _RELATIVE
        negated = bool(_NEGATION.search(clause)) and not _ends_with(before, _LOWER + _UPPER)
        if not relative and not negated:
            start, stop = toks[span_start].start, toks[end - 1].end
            lower, upper = (None if v is None else round(v, 9) for v in (lower, upper))
            words = set(re.findall(r"[a-z]+", clause.lower()))
            asked = any(a <= start <= b and text[b:b + 1] == "?" for a, b in _sentences(text))
            explicit = not asked and (lower is not None and upper is not None or nxt == "away"
                                      or _ends_with(before, _LOWER + _UPPER) or bool(words & _REQUEST))
            out.append(Quantity(lower, upper, start, stop, text[start:stop], explicit))
        i = end
    return out


def _clause_start(text: str, pos: int) -> int:
    cut = 0
    for m in re.finditer(r"[,;.!?\n]\s|\b(?:but|and then|while)\b", text[:pos]):
        cut = m.end()
    return cut


def _sentences(text: str) -> list[tuple[int, int]]:
    spans, start = [], 0
    for m in _SENTENCE_END.finditer(text):
        spans.append((start, m.start()))
        start = m.end()
    spans.append((start, len(text)))
    return spans


def targets(text: str, names: Sequence[str], explicit: bool = False) -> dict[str, Target]:
    """The distance requests of ``text`` by parameter: each goes to the parameter whose name the
    sentence mentions nearest after it ("1.5 m from the vase"), else nearest before it; two
    about one parameter combine ("at least 1 m and at most 2 m from the vase"). ``explicit``:
    only those said as requests (:attr:`Quantity.explicit`)."""
    found: dict[str, Target] = {}
    words = {n: re.compile(rf"\b{re.escape(n)}(?:e?s|'s)?\b", re.I) for n in names}
    for q in distances(text):
        if explicit and not q.explicit:
            continue
        lo, hi = next(((a, b) for a, b in _sentences(text) if a <= q.start <= b), (0, len(text)))
        after = {n: m.start() for n, w in words.items() if (m := w.search(text, q.end, hi))}
        before = {n: ms[-1].end() for n, w in words.items() if (ms := list(w.finditer(text, lo, q.start)))}
        name = (min(after, key=after.get) if after else max(before, key=before.get) if before else None)
        if name is None:
            continue
        lower, upper = q.lower, q.upper
        old = found.get(name)
        if old is not None:
            lower = lower if lower is not None else old.lower
            upper = upper if upper is not None else old.upper
            if lower is not None and upper is not None and lower > upper:
                lower, upper = q.lower, q.upper  # the later number replaces a contradicting one
        text_of = f"{old.text}; {q.text}" if old is not None else q.text
        found[name] = Target(lower=lower, upper=upper, object=name, text=text_of)
    return found


def attach_targets(intent: Intent, names: Sequence[str], aliases: Mapping[str, str] | None = None) -> Intent:
    """``intent`` with the targets of its prompt (those the extractor gave itself stay). A prompt
    the extractor did not understand but that names a distance and an object ("keep 1.5 m
    between you and the vase") becomes understood as a standing request with a zero marker, and
    so does a question about the direction of the parameters the numbers are about (a limit
    says which way); any other question stays. Only distances said as requests count ("Half a
    foot from the vase? No." and "you left two metres from the vase" give none). ``aliases``:
    other words for an object."""
    words = list(names) + list(aliases or {})
    found = targets(intent.prompt, words, explicit=True)
    if aliases:
        found = {aliases.get(k, k): v for k, v in found.items()}
    found = {k: v for k, v in found.items() if k in names and k not in intent.targets}
    if not found:
        return intent
    merged = {**found, **intent.targets}
    asked = intent.clarification
    if asked is not None and not all({k for k, v in o.marker.items() if v} <= set(merged) for o in asked.options):
        return intent
    if intent.understood and asked is None:
        return replace(intent, targets=merged)
    return Intent(prompt=intent.prompt, name="standing_request", marker={}, confidence=1.0,
                  understood=True, description="Standing request", targets=merged)


def reads_targets(cls):
    """Class decorator for an extractor: the intents its ``extract`` returns carry the prompt's
    targets for the controller's parameters (:func:`attach_targets`)."""
    extract = cls.extract

    @functools.wraps(extract)
    def with_targets(self, prompt: str) -> Intent:
        intent = extract(self, prompt)
        names = [p.name for p in (self.context.parameters if self.context is not None else ())]
        return attach_targets(intent, names) if isinstance(intent, Intent) and names else intent

    cls.extract = with_targets
    return cls
