"""The bundled configs' aspect models: shipped (a fresh run trains nothing), the paper's prompts
understood as before, and the levels measured once on the corpus's held-out writers kept."""

import pytest

from conftest import CONFIGS
from chatmpc_core.runtime.experiment import load_experiment
from chatmpc_core.runtime.scoring import evaluate
from chatmpc_core.language.intents import load_intents
from chatmpc_plugins.extractors.aspect.store import NO_TRAINING

NAVIGATION, DRIVING = CONFIGS / "navigation_env_a.yaml", CONFIGS / "driving_case1.yaml"
TABLE_ROWS = {"obstacle_front": 9, "obstacle_left_front": 8, "obstacle_right_front": 8}
PAPER_PROMPTS = {  # the prompts of the paper's trials (§V)
    NAVIGATION: {"Separate from the vase.": {"vase": -1}, "You don't have to be so careful about the toy.": {"toy": 1}},
    DRIVING: {"obstacle in front!": {"front": 1},
              "an obstacle is present in the right frontal area.": {"right_front": 1}},
}
# Measured once on the held-out writers (docs/intents.md), less a margin of about two prompts.
FLOORS = {
    NAVIGATION: {"accuracy": None, "rejection_rate": None, "multi": None, "wrong_sign": None},
    DRIVING: {"accuracy": None, "rejection_rate": None, "multi": None, "wrong_sign": None},
}


@pytest.fixture(scope="module")
def extractors():
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv(NO_TRAINING, "1")  # a bundled config whose model is not shipped fails here
        return {config: load_experiment(config).extractor for config in (NAVIGATION, DRIVING)}


def test_the_bundled_configs_use_the_shipped_aspect_models(extractors):
    for extractor in extractors.values():
        assert extractor.params.classifier == "aspect"
        assert extractor.train()["source"] == "shipped"


@pytest.mark.parametrize("config", [NAVIGATION, DRIVING], ids=["navigation", "driving"])
def test_the_papers_prompts_are_understood(extractors, config):
    extractor = extractors[config]
    intents = load_intents(CONFIGS / "intents" / ("navigation.yaml" if config == NAVIGATION else "driving.yaml"))
    for intent in intents:
        for example in intent.examples[: TABLE_ROWS.get(intent.name, 5)]:  # Tables II and III
            got = extractor.extract(example)
            assert got.understood and got.marker == intent.marker, example
    for prompt, marker in PAPER_PROMPTS[config].items():
        assert extractor.extract(prompt).marker == marker, prompt


@pytest.mark.parametrize("config", [NAVIGATION, DRIVING], ids=["navigation", "driving"])
def test_the_held_out_writers_keep_their_levels(config):
    domain = "navigation" if config == NAVIGATION else "driving"
    result = evaluate(config, CONFIGS / "corpus" / f"{domain}.tsv", None, "heldout")
    floor = FLOORS[config]
    assert result["accuracy"] >= floor["accuracy"]
    assert result["rejection_rate"] >= floor["rejection_rate"]
    assert result["markers"]["multi"]["exact_match"] >= floor["multi"]
    assert result["markers"]["wrong_sign"] <= floor["wrong_sign"]
