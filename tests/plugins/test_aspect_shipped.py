"""The aspect models shipped for the bundled intents: every bundled config that uses one finds it
without training, and the held-out writers of the corpus keep the figures docs/intents.md reports.

Held-out prompts are never printed: a failure names the figure and its value only.
"""

import importlib.util
import json

import pytest

from conftest import CONFIGS, ROOT
from chatmpc_core.runtime.experiment import load_experiment
from chatmpc_core.runtime.scoring import evaluate
from chatmpc_plugins.extractors.aspect.store import NO_TRAINING, SHIPPED

BUNDLED = ("navigation_env_a.yaml", "navigation_env_b.yaml", "navigation_env_a_robust.yaml", "mujoco_env_a.yaml",
           "driving_case1.yaml", "driving_case2.yaml", "highway_case1.yaml", "highway_case2.yaml")

FLOORS = {
    # Measured once on the seventh round's held-out writers (python benchmarks/bench_intents.py --corpus
    # --split heldout), less one prompt for another machine's last bits: docs/intents.md.
    "navigation": {"in_scope": 0.979, "several": 0.972, "rejected": 0.992, "wrong_sign_at_most": 0.009},
    "driving": {"in_scope": 0.990, "several": 0.979, "rejected": 0.997, "remarks": 0.994, "wrong_sign_at_most": 0.001},
}


@pytest.mark.parametrize("name", BUNDLED)
def test_every_bundled_config_finds_its_shipped_model_without_training(name, monkeypatch):
    monkeypatch.setenv(NO_TRAINING, "1")
    extractor = load_experiment(CONFIGS / name).extractor
    account = extractor.train()
    assert account["source"] == "shipped", account
    assert account["path"].startswith(str(SHIPPED))


def test_the_shipped_models_are_small_and_never_learned_from_the_held_out_writers():
    files = sorted(SHIPPED.glob("*.npz"))
    assert {f.name.split("-")[0] for f in files} == {"navigation", "driving"}
    assert sum(f.stat().st_size for f in files) <= 20 * 2**20
    for name in BUNDLED:
        text = (CONFIGS / name).read_text(encoding="utf-8")
        assert "heldout" not in text


def _bench_corpus():
    spec = importlib.util.spec_from_file_location("bench_corpus", ROOT / "benchmarks" / "bench_corpus.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _figures(config, domain):
    dataset = CONFIGS / "corpus" / f"{domain}.tsv"
    r = evaluate(CONFIGS / config, dataset, None, "heldout")
    markers = r["markers"]
    remarks = _bench_corpus()._remarks_rejected(r, dataset, "heldout") if domain == "driving" else None
    return {"in_scope": float(r["accuracy"]), "several": float(markers["multi"]["exact_match"]),
            "rejected": float(r["rejection_rate"]), "wrong_sign": float(markers["wrong_sign"]),
            "remarks": None if remarks is None else float(remarks)}


@pytest.mark.parametrize("domain,config", [("navigation", "navigation_env_a.yaml"), ("driving", "driving_case1.yaml")])
def test_the_held_out_writers_keep_the_reported_figures(domain, config, monkeypatch):
    monkeypatch.setenv(NO_TRAINING, "1")
    got = _figures(config, domain)
    floors = FLOORS[domain]
    missed = [f"{k} {got[k]:.4f} < {v}" for k, v in floors.items() if k != "wrong_sign_at_most" and got[k] < v]
    if got["wrong_sign"] > floors["wrong_sign_at_most"]:
        missed.append(f"wrong_sign {got['wrong_sign']:.4f} > {floors['wrong_sign_at_most']}")
    assert not missed, json.dumps(missed)
