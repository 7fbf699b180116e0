"""The words of a prompt and their signs: English negation, diminishers, excess, clauses.

Nothing here knows a domain; the lists are English function words and a light stemmer.
"""

from __future__ import annotations

import functools
import re

# A negation flips the sign of the content words after it, to the end of the clause ...
CLAUSE_NEGATIONS = frozenset(
    """not no never nothing none nobody without stop quit neither nor cannot dont doesnt didnt
    isnt arent wasnt cant wont neednt shouldnt wouldnt couldnt havent hasnt""".split()
)
# ... a diminisher only that of the next two ("less careful about the toy", "reduce the margin").
LOCAL_NEGATIONS = frozenset(
    """less fewer reduce reduced reducing decrease decreased lower lowered smaller shorter narrower
    minimal minimum shrink shrinks trim unnecessary unnecessarily needless needlessly""".split()
)
LOCAL_SCOPE = 2
# Excess says the whole clause is overdone, the words before it too ("you keep too big a gap",
# "you avoid the vase so much"), unless the clause is negated already ("don't get too close",
# "don't worry so much"), where it only intensifies.
EXCESS_WORDS = frozenset(
    """too overly excessively waste wasting wasted wastes such excessive ridiculous ridiculously
    absurd absurdly crazy insane silly overkill pointless stupid stupidly daft ages forever
    eternity""".split()
)
EXCESS_PAIRS = frozenset({("so", "much"), ("that", "much"), ("more", "than"), ("bit", "much"),
                          ("no", "reason"), ("for", "nothing"), ("to", "spare")})
# "too little room", "not enough space": a lack, asked to be made good; no excess, no negation.
DEFICIENCY_PAIRS = frozenset({("too", "little"), ("too", "few"), ("not", "enough"), ("isn't", "enough"),
                              ("wasn't", "enough")})
# "so close", "that careful": excess when the next word is one of nearness, distance or caution.
INTENSIFIERS = frozenset({"so", "that"})
# A clause of nothing but a verdict ("..., kinda silly", "..., no need", "haha why") says the
# clause before it was overdone.
VERDICT_WORDS = frozenset(
    """why need necessary unnecessary needless pointless overkill silly stupid ridiculous absurd
    crazy insane daft much bit honestly haha lol lmao seriously man dude mate reason what""".split()
)
# A permission ("you can go by it", "feel free to pass", "it's fine to ...") leans towards letting
# the robot closer; the term "#permit" carries it, so a plain "you may go by it" is not a shrug.
PERMIT = "#permit"
_PERMIT = re.compile(
    r"(?<!if )\b(you (can|may|could|might)(?!'t|not)|feel free|(you're|you are) (allowed|free|welcome)|allowed to"
    r"|(ok|okay|fine|alright|safe) (to|if))\b"
)
# "No problem getting close", "not an issue": the negation is spent on the noun, and says the
# rest is fine.
APPROVALS = frozenset("problem problems issue issues worries harm trouble deal danger stress".split())
_APPROVAL_FILLERS = frozenset("a an any the big real".split())
CLAUSE_BREAKS = frozenset(
    "but because since when while if though although however otherwise lol haha hahaha lmao".split()
)
# Words that carry neither an object nor a direction; dropping them keeps the few examples'
# weight on the words that do.
FUNCTION_WORDS = frozenset(
    """the a an to of it its you your you're yours i me my we us our is are am be being been
    was were that this these those please can could would will with about for from by on in at
    and so or there there's it's i'm do does did have has had get go just bit little very much
    some any up as one then now next time really nearly almost practically basically kinda sorta
    like literally honestly actually way around round by um uh er erm hmm yeah yep ah oh""".split()
)
_TOKEN = re.compile(r"[a-z]+(?:'[a-z]+)?|[.,;:!?]")

# Chat spelling, before anything else: "u r 2 close 2 the vase".
_CHAT = {
    "u": "you", "r": "are", "ur": "you're", "ya": "you", "yr": "your", "pls": "please", "plz": "please",
    "thx": "thanks", "soo": "so", "noo": "no", "rite": "right", "infront": "in front", "theres": "there's",
    "thats": "that's", "im": "i'm", "gonna": "going to", "wanna": "want to", "n": "and", "&": "and",
    "cuz": "because", "coz": "because", "bc": "because", "thru": "through", "abt": "about",
}
# "your way to careful": "you're way too careful".
_YOU_ARE = re.compile(r"\byour ((way|so|really|very) (?=too |to )|(too|being|always|still|scared|afraid|going)\b)")
_TOO = re.compile(
    r"\b(way|are|is|was|were|be|being|you're|youre|it's|its|so) to (?=(close|closer|near|far|careful|carefull"
    r"|cautious|tight|wide|big|much|slow|nervous|scared|timid|\w+(ly|ful|full|ous))\b)"
)
_OWNED = frozenset("path route line way own car robot toy vase".split())
_REPEATS = re.compile(r"([a-z])\1{2,}")  # "sooo", "tooooo", "pleeease"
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
    whack bash ding break breaking broke broken shatter shattering shattered crack cracked
    damage damaged dent dented wreck wrecked destroy destroyed ruin ruined wobble wobbled wobbling
    fell fall falling falls pieces smashed chipped trample trampled contact collision impact bonk
    bonked shove shoved scuff scuffed nick nicked clobber clobbered whacked""".split()
PERMISSIONS = frozenset("can may could might ok okay fine alright allowed free safe welcome".split())
# Idioms of a narrow escape, read as contact: "that was a close shave", "you cut it fine".
_NARROW = re.compile(
    r"\b(near miss|near thing|close shave|close call|close one|cut it (really |very |a bit |too )?(fine|close)"
    r"|on top of|within an inch|(a |one )?hair(s|'s)? (away|breadth|width)|inches from|an inch from"
    r"|(millimet\w*|centimet\w*|mm|cm) (from|away from|off)"
    # "whoa, that was really close to the vase": said of what just happened, a near miss.
    r"|(that|it|this) (was|is|'s|got|came|went)( really| very| so| pretty| way| super| awfully| quite"
    r"| a bit| a little| too)? (close|near|tight)"
    r"|(barely|hardly|only|just|like|about|maybe) (a |an |one |two |a few )?(finger's|fingers|finger|inches|inch|hair's|hairs|hair"
    r"|centimet\w*|millimet\w*|cm|mm|whisker)\b|by a (whisker|hair|nose|finger|inch)"
    r"|(a )?goner|heart attack|for comfort"
    r")\b"
)
# Running into or over something reads as a word of contact: a complaint ("you practically ran
# into the toy", "went right over it"), unless permitted ("you can go right over it").
_CONTACT_PHRASE = re.compile(
    r"\b((ran|run|runs|running|drove|drive|drives|driving|crashed|crash|bumped|banged|slammed|smashed"
    r"|knocked|plowed|ploughed|rolled|roll|rolling)( right| straight| smack| almost| nearly)? (into|over|through)"
    r"(?! (to|there|here)\b)"
    r"|(went|go|goes|going)( right| straight)? over(?! (to|there|here)\b)"
    r"|(step|steps|stepped|stepping|trod|tread|treading|stood|stand|standing|stomp|stomped|sat|sit) (on|onto)"
    r")\b"
)
# Assurances that nothing can happen to the object: "it won't break", "it doesn't bite", "it's
# only a plastic toy". They read as "fine".
_ASSURANCE = re.compile(
    r"\b((is|are|it's|its|'s) not (breaking|cracking|tipping over|falling over|falling|going to break)"
    r"|nothing('s| is)? (will|going to|is going to|can|could|would) (break|happen|get hurt|get damaged)"
    r"|nothing (will happen|happens|would happen)"
    r"|(don't|dont|do not) matter"
    r"|(won't|wont|will not|isn't going to|is not going to|not going to|doesn't|doesnt|does not|never"
    r"|couldn't|could not|wouldn't|would not|(?<!you )(can't|cant|cannot|can not))( ever)? (break|crack|shatter|chip|smash|tip over|tip"
    r"|fall over|fall|topple|get hurt|get damaged|get broken|be hurt|be damaged|be broken|mind|bite|matter)"
    r"|(it's|its|it is|that's|that is|they're|theyre|they are|is|'s)( only| just| merely)( a| an| some)?"
    r"|can take (a |the )?(hit|bump|knock|knocks|bumps|nudge|nudges|bash|bashing|beating))\b"
)
# "neither the vase nor the toy will break": an assurance about both.
_NONE_OF_THEM = re.compile(r"\b(neither|none) of (them|the two|those)( will| can| could| would| is going to)?"
                           r" (break|crack|shatter|fall over|fall|tip over|topple|get hurt|get damaged|mind)\b")
_NEITHER_NOR = re.compile(
    # Bounded gaps inside one clause: time stays linear in the prompt's length.
    r"\bneither\b([^.,;:!?]{0,80}?)\bnor\b([^.,;:!?]{0,80}?)\b(will|would|is going to|can|could)( ever)? (break|crack|shatter|fall over"
    r"|fall|tip over|topple|get hurt|get damaged|mind)\b"
)
# "way more room than it needed": excess.
_MORE_THAN_NEEDED = re.compile(
    r"\b(?P<degree>more|bigger|wider|larger|longer|further|farther) (?P<what>(\w+ ){0,2})than (it |you |was |is |we |i |they )?"
    r"(needed|needs|need|necessary|required|wanted)( to be)?\b")
# "in the room" is a place, not space.
_ROOM_PLACE = re.compile(r"(?<!half )(?<!all )(?<!of )\b(the|this|that|my|our|your|living|dining|whole|same|next) room\b")
# "went way round", "all the way round the houses": a detour.
_DETOUR = re.compile(r"\b(?<!wrong )(?<!other )(way out|way|wide|long way|all the way|miles) (a)?round( the houses)?\b")
# "I don't care how long it takes": take care, whatever the time.
_TAKES_LONG = re.compile(r"\b(i )?(don't|do not|dont) (care|mind) (how long|if it takes|about the time)( it takes)?\b")
# "did you really have to squeeze past it?": a complaint about what was done.
_HAD_TO = re.compile(r"\b(did|why did|why do|do|must) you (really |honestly |actually |seriously )?(have|need|got) to\b")
# "I don't mind you passing close": a permission.
_DONT_MIND = re.compile(r"\b(i |we )?(don't|do not|dont|wouldn't|would not) mind\b")
# "watch the vase!", "watch out": caution; "watching you crawl" is not.
_WATCH = re.compile(r"(^|[.!?,;:]\s*|\b(?:please|careful|just|and) )watch\b")
# "go around it more", "stop swerving around": a detour.
_GO_AROUND = re.compile(r"\b(go|goes|going|went|steer|steers|steering|swerve|swerves|swerving|swing|swinging"
                        r"|drive|drives|driving|loop|looping)( a)?round\b")
# "shave a bit off the space", "take a little off the gap": reduce it.
_TAKE_OFF = re.compile(r"\b(shave|trim|take|knock|cut)((?: \w+){0,2}) off\b")
# "cut it close all you like": a permission.
_AS_YOU_LIKE = re.compile(r"\b(as (?:much|close|near|tight) as|all|if|as) you (like|want|please)\b")


def _as_you_like(m: re.Match) -> str:
    return f"{m[1]} fine" if m[1].startswith("as ") else " fine"  # "as close as you want": close, and fine
_NARROW_TOKEN = "narrowescape"
_ASSURED = "assuredfine"
# "Oh no, you nearly hit it": an exclamation, not a negation.
_INTERJECTION = re.compile(r"\b(oh|uh|ah) no\b")
# Word classes: a word the examples never use still counts through its class ("room" with
# "space", "gap", "berth"); the class term carries the word's sign.
WORD_CLASSES = {
    "#room": """room space gap berth clearance margin distance buffer detour circle loop swerve
        swing berth leeway spacing standoff offset arc cm mm centimetre centimetres centimeter
        centimeters inch inches foot feet""",
    "#near": """close closer closely near nearer nearby beside tight tighter tightly hug
        tighten approach alongside cut""",
    "#far": "far farther further away back clear off wide wider widely widen avoid dodge evade steer",
    "#caution": """careful carefully cautious caution care worry worried fuss nervous scared
        afraid anxious tiptoe wary timid gentle fear mind delicate fragile precious valuable
        breakable priceless expensive antique heirloom gently slow slowly jumpy paranoid fussy
        hesitant glass crystal porcelain ceramic scary dangerous frightening shy conservative bomb
        landmine eggshell eggshells egg eggs explosive""",
    "#big": "huge giant massive enormous big large vast whole loads lots tons miles mile metre meter yards",
    # Words that say the object can take it ("it's fine", "it's rubber", "no problem").
    "#fine": """fine ok okay alright sturdy solid tough robust durable unbreakable indestructible
        cheap harmless soft plastic rubber foam stone metal steel wooden wood concrete iron chill relax
        relaxed calm squishy squashy spongy bouncy fluffy plush""",
}
# "so close", "so careful", "such a huge gap": excess when "so" qualifies a word of a class.
_SO_TARGET_SUFFIXES = ("ly", "ful", "ous")


_KEEP_E = frozenset({"huge", "care"})  # not "hug", not "car"


@functools.lru_cache(maxsize=1 << 16)  # a build stems some 50 000 words, of a few thousand kinds
def stem(word: str) -> str:
    """A light suffix stripper: enough to meet "closer" with "close", "carefully" with "careful"."""
    if word.endswith("'s") and len(word) > 3:  # "the toy's rubber"
        word = word[:-2]
    if word.endswith("ly") and len(word) >= 6:
        word = word[:-2]
    for suffix in ("iest", "ier", "est", "ing", "ers", "er", "ed", "es", "s"):
        rest = word[: -len(suffix)]
        # Not "across" → "acros", "cautious" → "cautiou", "steer" → "ste".
        if not word.endswith(suffix) or len(rest) < 3 or word.endswith(("ss", "us", "is")) or (
                rest.endswith("e") and suffix != "ing"):
            continue
        if len(rest) >= 4 and rest[-1] == rest[-2] and rest[-1] in "bdgmnpt":  # getting, bigger
            rest = rest[:-1]
        word = rest
        break
    if word.endswith("e") and len(word) >= 4 and word not in _KEEP_E:
        word = word[:-1]
    return word


_CONTACT = frozenset(_CONTACT_WORDS)
_CONTACT_STEMS = frozenset(stem(w) for w in _CONTACT_WORDS)
_CLASS_OF: dict[str, list[str]] = {}
_LISTED = {w for ws in WORD_CLASSES.values() for w in ws.split()}
for _name, _words in WORD_CLASSES.items():
    for _w in _words.split():
        # A stem that is a listed word of its own is that word ("huge" does not make "hug" big).
        for _key in {_w} | ({stem(_w)} - (_LISTED - {_w})):
            if _name not in _CLASS_OF.setdefault(_key, []):
                _CLASS_OF[_key].append(_name)


_RIGHT_THERE = re.compile(
    r"(?<!the )(?<!to )(?<!our )(?<!my )(?<!your )(?<!far )(?<!on )(?<!at )(?<!from )"
    r"\bright (in|across|on|into|ahead|next to|behind|beside|by|up to|through)\b")


def spell_out(text: str) -> str:
    """Lower case, one apostrophe, chat spelling spelled out ("u r 2 close", "ur distance",
    "rite infront" → "directly in front": "right" before a place is "directly"), nothing else: a
    text the sentence model can still read."""
    text = _REPEATS.sub(r"\1\1", text.lower().replace("\u2019", "'")).replace("&", " and ")
    text = _TWO.sub(lambda m: "to" if m.group(1) in FUNCTION_WORDS else "too", text)
    words = text.split(" ")
    # "ur distance" is "your distance", "ur scared" "you're scared".
    words = [("your" if w == "ur" and n + 1 < len(words) and ("#room" in _classes(words[n + 1]) or words[n + 1] in _OWNED)
              else _CHAT.get(w, w)) for n, w in enumerate(words)]
    return _RIGHT_THERE.sub(r"directly \1", " ".join(words))


def normalise(text: str) -> str:
    """:func:`spell_out`, then the phrases read as one thing: "oh no" an exclamation, assurances
    ("it won't break") as "fine", detours, permissions, narrow escapes and running into something
    as words of contact."""
    text = _INTERJECTION.sub("oh", spell_out(text))
    text = _TOO.sub(r"\1 too ", _YOU_ARE.sub(r"you're \1", text))
    text = re.sub(r"too +", "too ", text)
    text = _NEITHER_NOR.sub(r"\1 and \2 " + _ASSURED, _NONE_OF_THEM.sub(r"both of them " + _ASSURED, text))
    text = _ASSURANCE.sub(f" {_ASSURED} ", text)
    text = _MORE_THAN_NEEDED.sub(
        lambda m: f"too {'much' if m['degree'] == 'more' else m['degree']} {m['what'] or ''}", text)
    text = _DETOUR.sub(r" \1 detour ", _ROOM_PLACE.sub(r"\1 chamber", text))
    text = text.replace("wrong way round", "reversed").replace("other way round", "reversed")
    text = _TAKES_LONG.sub(" careful ", text).replace("beside myself", "upset")
    text = _WATCH.sub(r"\1careful", text.replace("watch out", "careful"))
    text = _DONT_MIND.sub(" fine ", _HAD_TO.sub("you went ", text))
    text = _AS_YOU_LIKE.sub(_as_you_like, text).replace("while you're at it", "also")
    text = _GO_AROUND.sub(r"\1 detour", _TAKE_OFF.sub(r"reduce\2", text))
    return _CONTACT_PHRASE.sub("bump", _NARROW.sub(_NARROW_TOKEN, text))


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

    anchors: frozenset[str] = frozenset()
    """Words that name an object ("left", "vase"): a shorter misspelling of one of them is met
    too ("lef", "vse"), as long as it is no word of the dictionary."""

    def __call__(self, word: str) -> str:
        if word in self.known or word in self.dictionary or not word.isalpha():
            return word
        if len(word) < self.MIN_LENGTH:
            if len(word) < 3:
                return word
            grown = {w for w in self.deletes.get(word, set()) if len(w) == len(word) + 1}
            if len(grown) == 1:  # one letter left out: "giv", "spce"
                return next(iter(grown))
            mine = self._deletes(word)
            found = {a for a in self.anchors if len(a) >= 3 and abs(len(a) - len(word)) <= 1 and mine & self._deletes(a)}
            return next(iter(found)) if len(found) == 1 else word
        found = set().union(*(self.deletes.get(d, set()) for d in self._deletes(word)))
        found = {f for f in found if not (word.startswith(f) and word[len(f):] in ("y", "s"))}  # "squishy" ≠ "squish"
        return next(iter(found)) if len(found) == 1 else word


def _conjunction(words: list[str], i: int, said: bool) -> bool:
    """ "so" joining two clauses ("it won't break so go right by it"), not "so close", "so much",
    "not so fast": a clause that ``said`` a content word before it, two words after it."""
    if words[i] != "so" or i + 2 >= len(words):
        return False
    nxt = words[i + 1]
    return nxt not in ("much", "many", "that") and not _qualifies(nxt) and words[i + 2] not in ".,;:!?" and said


def _clauses(text: str, correct=None):
    for clause, _ in _clauses_after(text, correct):
        yield clause


def _clauses_after(text: str, correct=None):
    """The clauses, each with the word that ended the one before ("if", ",", "but", ...)."""
    clause: list[str] = []
    words = tokens(text)
    after = ""
    said = False  # the clause has a content word so far
    for i, token in enumerate(words):
        if correct is not None and token not in FUNCTION_WORDS:
            token = correct(token)
        if token in ".,;:!?" or token in CLAUSE_BREAKS or _conjunction(words, i, said):
            if clause:
                yield clause, after
                after = ""
            clause, said = [], False
            after = token if token in CLAUSE_BREAKS else (after or token)
        else:
            clause.append(token)
            said = said or (token not in FUNCTION_WORDS and token not in CLAUSE_NEGATIONS)
    if clause:
        yield clause, after


def _classes(word: str) -> list[str]:
    if word in _CLASS_OF:
        return _CLASS_OF[word]
    root = stem(word)
    # Not through a dropped final "e" alone: "huge" is no form of "hug".
    return [] if word == root + "e" else _CLASS_OF.get(root, [])


_NOT_GRADABLE = frozenset(
    """cut approach hug tighten avoid dodge evade steer mind watch fear care worry fuss tiptoe swerve
    swing loop circle detour pass past back off clear room space gap berth margin distance buffer
    leeway spacing clearance loads lots tons miles mile metre meter yards whole""".split()
)


def _qualifies(word: str) -> bool:
    """A word "so" or "that" can intensify: "so close", "that careful", "so slowly"."""
    if word in _NOT_GRADABLE or stem(word) in _NOT_GRADABLE or word in FUNCTION_WORDS:
        return False
    return bool(_classes(word)) or word.endswith(_SO_TARGET_SUFFIXES)
