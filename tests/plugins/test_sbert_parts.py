"""sbert_knn on prompts as people say them: complaints, two-part requests, questions asked back.

The lexicon and part tests run on a hashed bag-of-words stand-in for the sentence model; the
"real" ones load the packaged all-MiniLM-L6-v2 once per session. One test scores the hold-out
sets of every round (tests/data/*_markers_holdout*.tsv) and keeps the levels docs/intents.md
reports.
"""

from pathlib import Path

import pytest

from conftest import CONFIGS, ROOT
from chatmpc_core import Context, ParameterSpec
from chatmpc_core.language.evaluation import evaluate_extractor, read_dataset
from chatmpc_core.api.errors import ConfigError
from chatmpc_core.language.intents import load_intents, load_out_of_scope, pick_option
from chatmpc_plugins.extractors.embedding import load_embedder
from chatmpc_plugins.extractors.sbert.lexicon import CONTACT, PERMIT, Speller
from chatmpc_plugins.extractors.sbert.signs import signed_terms
from chatmpc_plugins.extractors.sbert.parts import mention_words, report_clauses, split
from chatmpc_plugins.extractors.sbert_knn import SbertKnnExtractor

NAVIGATION = (ParameterSpec("vase", 0.4, 0.01, 1.0), ParameterSpec("toy", 0.4, 0.01, 1.0))
DRIVING = tuple(ParameterSpec(n, 0.0, 0.0, 10.0) for n in ("left_front", "front", "right_front"))
DATA = ROOT / "tests" / "data"


def build(embedder, intents="intents/navigation.yaml", parameters=NAVIGATION, **params):
    params.setdefault("cache", False)
    return SbertKnnExtractor(
        SbertKnnExtractor.Params(intents=intents, **params),
        Context(base_dirs=(CONFIGS,), parameters=parameters),
        embedder=embedder,
    )


# --- the lexicon: complaints read as what they ask for --------------------------------------------


@pytest.mark.parametrize(
    "prompt",
    ["you nearly hit the toy", "I don't want you brushing against the toy", "Oh no, you clipped the vase",
     "that was a close shave with the toy", "you cut it really fine near the vase"],
)
def test_a_complaint_about_contact_is_one_term_whatever_its_grammar(prompt):
    terms = signed_terms(prompt)
    assert (CONTACT, 1) in terms and all(sign == 1 for _, sign in terms)  # "oh no" negates nothing
    assert not any(t.startswith("#") and t != CONTACT for t, _ in terms)


def test_a_permitted_touch_is_an_approach_not_a_complaint():
    terms = dict(signed_terms("You can brush past the vase"))
    assert CONTACT not in terms and terms["#near"] == 1


@pytest.mark.parametrize(
    "prompt, term, sign",
    [
        ("You're giving the vase way too much room.", "#room", -1),  # excess: less room wanted
        ("you're wasting time avoiding the vase", "#far", -1),
        ("you passed so close to the vase", "#near", -1),  # "so" before a word of nearness
        ("Stop making such a big circle around the vase.", "#room", -1),
        ("The vase is sturdy so pass it closely.", "#near", 1),  # "so" as a conjunction
        ("and then the toy too, go close", "#near", 1),  # "too" at a clause's end means "also"
        ("u r 2 close 2 the vase", "#near", -1),  # chat spelling: "too close"
    ],
)
def test_excess_flips_what_is_overdone(prompt, term, sign):
    assert dict(signed_terms(prompt))[term] == sign


def test_the_speller_fixes_only_words_the_dictionary_does_not_know():
    speller = Speller({"careful", "right", "striking"}, dictionary=frozenset({"sticking"}))
    assert speller("carefull") == "careful" and speller("rigth") == "right"
    assert speller("sticking") == "sticking" and speller("lef") == "lef"


@pytest.mark.parametrize(
    "prompt, term, sign",
    [
        # A report of what the robot did is a complaint: the wish is the opposite.
        ("you left a whole metre of space next to the vase", "#room", -1),
        ("Leave a whole metre of space next to the vase", "#room", 1),
        ("you keep looping far out around the toy", "#far", -1),
        ("..., and then gave the vase a huge gap", "#room", -1),  # the subject said before
        ("you didn't give the vase enough room", "#room", 1),  # negated report: both flips
        # A wish or what the robot does to the speaker is no report.
        ("I'd rather you stayed further from the vase", "#far", 1),
        ("you're frightening me near the toy", "#caution", 1),
        # A verdict on its own flips the clause before it, once.
        ("you made a giant circle round the vase, kinda silly", "#room", -1),
        ("you went so near the toy, no need", "#near", -1),
        ("u went sooo near the vase", "#near", -1),  # repeated letters
        ("Your way to carefull around the toy", "#caution", -1),  # "you're way too careful"
        ("closer to the vase than last time, scary", "#near", -1),  # a comparison with before
        ("why r u scared of the toy", "#caution", -1),  # a rhetorical "why"
        ("I'd prefer it if you stayed further from the vase", "#far", 1),  # the wish reaches its if-clause
        ("I'd prefer you didn't give the vase so much space, it slows everything down", "#caution", -1),
        # verdicts on what came before
        ("vase margin -> smaller", "#room", -1),
        ("Vase margin: smaller.", "#room", -1),
        ("The distance from the toy was too big, reduce please.", "#room", -1),
        ("That detour around the vase was completely unnecessary.", "#room", -1),
        ("near the toy is not fine", "#near", -1),
        ("give the vase 20 cm more", "#room", 1),
        ("how many toys are in the room", "#room", None),  # a place, not space
    ],
)
def test_reports_and_verdicts_read_as_the_complaints_they_are(prompt, term, sign):
    assert dict(signed_terms(prompt, Speller({"careful"}))).get(term) == sign


@pytest.mark.parametrize(
    "prompt, complaint",
    [
        ("you practically ran into the toy", True),
        ("the toy ends up in pieces every time", True),
        ("the vase wobbled", True),
        ("Robot! Don't step on my toy!", True),
        ("run over to the toy and fetch it", False),
        ("the vase won't break, so go right by it", False),  # an assurance, not a complaint
        ("it's not going to tip over", False),
        ("Skim the vase.", False),  # an imperative contact verb permits it
        ("As for the toy, cut it close all you like", False),
        ("even if you touch it nothing happens", False),
        ("you can go right over it", False),
        ("there was barely a finger's width between you", True),
        ("it drove rite past the toy like a centimetre away", True),
        ("it has small pieces that could get caught", True),  # "could" is no permission
    ],
)
def test_contact_damage_and_assurances(prompt, complaint):
    terms = signed_terms(prompt)
    assert ((CONTACT, 1) in terms) is complaint, terms


def test_assurances_and_permissions_have_terms_of_their_own():
    assert ("#fine", 1) in signed_terms("the vase won't break so go right by it")
    assert ("#fine", 1) in signed_terms("the toy's just a beanbag")
    # said of the object: no report about the robot turns it round
    assert ("#fine", 1) in signed_terms("you're scared of my toy, it doesn't bite")
    assert (PERMIT, 1) in signed_terms("Robot, you can go by it.")
    assert (PERMIT, 1) not in signed_terms("you can't go by it")
    assert ("#caution", -1) in signed_terms("you can stop being so careful")  # excess flips, not the permission


def test_long_hostile_prompts_are_read_in_one_pass():
    # Unbounded gaps in a pattern ("neither ... nor ... will break") once took minutes on these.
    for text in ("neither the vase " * 700 + "nor the toy " * 700, "you " * 5000 + "so " * 3000,
                 "more " * 3000 + "than " * 3000, "as close as " * 2000, "did you " * 4000 + "have to"):
        assert isinstance(signed_terms(text), list)
    assert ("#fine", 1) in signed_terms("neither the vase nor the toy will break")


def test_short_misspellings_of_object_words_are_met():
    speller = Speller({"careful", "right"})
    speller.anchors = frozenset({"left", "vase"})
    assert speller("lef") == "left" and speller("vse") == "vase" and speller("lid") == "lid"


# --- parts: one per named object ----------------------------------------------------------------


def test_object_words_are_learned_from_the_intents_file():
    texts = ["keep away from the cat", "closer to the cat is fine", "mind the lamp", "the lamp is sturdy"]
    assert mention_words(texts, [0, 0, 1, 1]) == {0: frozenset({"cat"}), 1: frozenset({"lamp"})}


def test_a_prompt_naming_two_objects_is_cut_into_their_parts():
    mentions = {0: frozenset({"vas"}), 1: frozenset({"toy"})}
    parts = split("Robot, give the vase more room, but you can go closer to the toy.", mentions)
    assert [(set(p.groups), p.bare) for p in parts] == [({0}, False), ({1}, False)]
    assert "robot" in parts[0].text and "closer" in parts[1].text
    both = split("Keep away from both the vase and the toy.", mentions)
    assert [p.bare for p in both] == [False, True]  # "... and the toy" says nothing of its own
    elliptic = split("The toy needs more clearance; the vase needs less.", mentions)
    assert elliptic[1].relation == -1  # "less" where the part before said "more"
    assert split("Keep away from the vase.", mentions) == []


def test_clauses_about_all_of_them_echoes_and_repeats():
    mentions = {0: frozenset({"vas"}), 1: frozenset({"toy"})}
    parts = split("the vase wobbled and the toy got bumped, go wider round both of them", mentions)
    assert all("wider" in p.text for p in parts)  # said of both: in every part
    same = split("Stay well clear of the toy; same goes for the vase.", mentions)
    assert same[1].echo and not same[0].echo
    assert split("less room for the toy, less for the vase too", mentions)[1].relation == 1
    assert [set(p.groups) for p in split("The toy's rubber and the vase is stone", mentions)] == [{1}, {0}]


def test_reports_found_in_clauses_of_their_own_do_not_give_way():
    from chatmpc_core.language.intents import IntentSpec, combine

    front = IntentSpec(name="front", marker={"front": 1}, yields_to=["left"])
    left = IntentSpec(name="left", marker={"left": 1})
    assert combine("ahead, on the left", [front, left], [front, left], 0.9).marker == {"left": 1}
    both = combine("a bus ahead and a bike on the left", [front, left], [front, left], 0.9, yielding=False)
    assert both.marker == {"front": 1, "left": 1} and both.understood


def test_a_prompt_is_cut_where_a_second_report_may_begin():
    assert report_clauses("Truck stopped dead ahead, and a jogger on the left up ahead.") == [
        "truck stopped dead ahead,", "a jogger on the left up ahead"]
    assert len(report_clauses("deer in front, another deer front right")) == 2
    assert report_clauses("Obstacle ahead, left side.") == ["obstacle ahead, left side"]


# --- the real model -----------------------------------------------------------------------------


@pytest.fixture(scope="session")
def minilm():
    return load_embedder(None, Context(base_dirs=(CONFIGS,), parameters=NAVIGATION))


@pytest.fixture(scope="session")
def navigation(minilm):
    return build(minilm)


@pytest.fixture(scope="session")
def driving(minilm):
    return build(minilm, "intents/driving.yaml", DRIVING)


@pytest.mark.parametrize(
    "prompt, marker",
    [
        ("Back off from the vase a bit, though the toy you can pass tighter.", {"vase": -1, "toy": 1}),
        ("Don't bother being careful with the vase, yet please stay clear of the toy.", {"vase": 1, "toy": -1}),
        ("The vase and the toy are both tough, go near them.", {"vase": 1, "toy": 1}),
        ("You nearly bumped the vase and the toy.", {"vase": -1, "toy": -1}),
        ("More space for the toy, less for the vase.", {"toy": -1, "vase": 1}),
    ],
)
def test_two_part_prompts_set_both_components(navigation, prompt, marker):
    got = navigation.extract(prompt)
    assert got.understood and got.marker == marker, (prompt, got)
    assert "vase" in got.description and "toy" in got.description


@pytest.mark.parametrize(
    "prompt, marker",
    [
        ("Ugh, you almost knocked into the toy again.", {"toy": -1}),
        ("I really don't want you scraping the vase.", {"vase": -1}),
        ("That was a close call with the vase.", {"vase": -1}),
        ("You leave the toy a ridiculous amount of room.", {"toy": 1}),
        ("You're being far too timid around the vase.", {"vase": 1}),
    ],
)
def test_complaints_ask_for_what_they_mean(navigation, prompt, marker):
    got = navigation.extract(prompt)
    assert got.understood and got.marker == marker, (prompt, got)


def test_a_scene_report_places_the_obstacle(driving):
    assert driving.extract("An elk is standing dead ahead of the car.").marker == {"front": 1}
    assert driving.extract("Two cyclists are riding up ahead on the right.").marker == {"right_front": 1}


def test_an_ambiguous_prompt_is_asked_back_and_the_answer_resolves_it(navigation):
    got = navigation.extract("The vase.")
    assert not got.understood and got.marker == {} and got.clarification is not None
    assert "vase" in got.clarification.question
    assert pick_option(got.clarification, "further").marker == {"vase": -1}
    assert pick_option(got.clarification, "less").marker == {"vase": 1}


def test_contradicting_asks_about_one_parameter_are_asked_back(navigation):
    got = navigation.extract("Please stay away from the vase, but also pass nearer to the vase.")
    assert got.clarification is not None and got.marker == {}
    assert navigation.extract("Stay away from the vase, it breaks easily, keep clear of the vase.").marker == {"vase": -1}


def test_the_margin_to_ask_back_is_a_parameter(minilm):
    eager = build(minilm, ask_margin=1.0)  # any doubt between two directions is a question
    got = eager.extract("Give the vase a little more room.")
    assert got.clarification is not None and got.marker == {}
    never = build(minilm, ask_margin=0.0)
    assert never.extract("Give the vase a little more room.").marker == {"vase": -1}


def test_parts_can_be_switched_off(minilm):
    single = build(minilm, parts=False)
    got = single.extract("Give the vase more room, but you can go closer to the toy.")
    assert len([v for v in got.marker.values() if v]) <= 1


@pytest.mark.parametrize("prompt, marker", [
    ("There's a car on the left and a bike on the right", {"left_front": 1, "right_front": 1}),
    ("A bus stopped dead ahead, and a cyclist up ahead on the left.", {"front": 1, "left_front": 1}),
    ("deer in front, another deer front right", {"front": 1, "right_front": 1}),
    ("Obstacle ahead, left side.", {"left_front": 1}),  # one report: the side, not the front too
    ("There's a van on the right and it is reversing.", {"right_front": 1}),
])
def test_reports_at_several_places_set_each_place(driving, prompt, marker):
    got = driving.extract(prompt)
    assert got.understood and {k: v for k, v in got.marker.items() if v} == marker, got


def test_manoeuvres_that_name_a_side_are_no_reports(driving):
    for prompt in ("Turn left at the next junction.", "please move into the right lane for the exit"):
        assert not driving.extract(prompt).understood, prompt


def test_a_clear_complaint_is_in_scope_whatever_the_none_class_says(minilm, navigation):
    # The intents file's out-of-scope prompts speak of the toy too ("Is that toy new?").
    assert not navigation.extract("Is that toy new? I've never seen it before.").understood
    prompt = "you're treating that toy like it's made of glass"
    assert navigation.extract(prompt).marker == {"toy": 1}
    assert not build(minilm, in_scope_evidence=0).extract(prompt).understood


def test_an_intents_file_lists_its_own_out_of_scope_prompts(minilm, tmp_path):
    text = (CONFIGS / "intents" / "navigation.yaml").read_text(encoding="utf-8")
    plain = tmp_path / "plain.yaml"
    plain.write_text(text.split("\nout_of_scope:")[0], encoding="utf-8")
    asked = "What colour is the vase?"
    assert "What colour is the vase?" in load_out_of_scope(CONFIGS / "intents" / "navigation.yaml")
    assert load_out_of_scope(plain) == []
    assert not build(minilm).extract(asked).understood
    assert build(minilm, str(plain)).extract(asked).understood  # without the list: guessed
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.split("\nout_of_scope:")[0] + "\nout_of_scope: {a: 1}\n", encoding="utf-8")
    with pytest.raises(ConfigError) as err:
        load_intents(bad)
    assert "out_of_scope" in str(err.value) and "bad.yaml" in str(err.value)


# --- the hold-out sets: the numbers docs/intents.md reports ------------------------------------


def _score(extractor, name, parameters):
    samples = []
    for path in sorted(DATA.glob(f"{name}_markers_holdout*.tsv")):
        samples += read_dataset(path, None, {p.name for p in parameters})
    assert len(samples) >= 40, name
    return evaluate_extractor(extractor, samples, [p.name for p in parameters])


def test_the_held_out_prompts_of_every_round_keep_their_levels(navigation, driving):
    """Every round's hold-out split was scored once, at the end of that round's changes (the
    numbers docs/intents.md reports); since then they are development data. Pooled over rounds 1-8
    (641 navigation, 277 two-part, 362 driving, 79 two-place prompts) the extractor gets 98.6 %,
    96.4 %, 100 % and 93.7 % exactly right with no wrong sign: these floors keep it there."""
    nav = _score(navigation, "navigation", NAVIGATION)
    two = _score(navigation, "twopart", NAVIGATION)
    drv = _score(driving, "driving", DRIVING)
    places = _score(driving, "driving_twopart", DRIVING)
    assert nav["accuracy"] >= 0.95 and nav["markers"]["single"]["wrong_sign"] <= 0.01, nav["errors"]
    assert drv["accuracy"] >= 0.98 and drv["markers"]["single"]["wrong_sign"] == 0.0, drv["errors"]
    for r in (nav, drv):
        assert r["rejection_rate"] >= 0.95, r["errors"]
    assert two["markers"]["multi"]["exact_match"] >= 0.93, two["errors"]
    assert two["markers"]["multi"]["wrong_sign"] <= 0.02, two["errors"]
    assert places["markers"]["multi"]["exact_match"] >= 0.85, places["errors"]
    assert places["markers"]["multi"]["wrong_sign"] == 0.0, places["errors"]


@pytest.mark.parametrize("prompt, marker", [
    ("whoa, that was really close to the vase", {"vase": -1, "toy": 0}),
    ("that was close to the toy!", {"vase": 0, "toy": -1}),
    ("you can get close to the vase", {"vase": 1, "toy": 0}),
])
def test_a_near_miss_said_of_what_just_happened_asks_for_more_room(navigation, prompt, marker):
    intent = navigation.extract(prompt)
    assert intent.understood and {k: intent.marker.get(k, 0) for k in marker} == marker
