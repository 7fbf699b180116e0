"""Controllers say what a θ change means in the world, and the interpreter's reply says it too."""

import numpy as np
import pytest

from conftest import CONFIGS
from chatmpc_core import Controller
from chatmpc_core.runtime.experiment import load_experiment


def test_the_default_says_nothing():
    assert Controller.describe_change(None, "x", 0.1, 0.2) is None


def test_cbf_mpc_says_how_the_allowed_approach_changes():
    exp = load_experiment(CONFIGS / "navigation_env_a_regex.yaml")
    closer = exp.controller.describe_change("toy", 0.4, 0.8)
    assert closer.startswith("may approach the toy faster and closer")
    assert "at most 80% instead of 40%" in closer
    assert "more distance" in exp.controller.describe_change("vase", 0.4, 0.2)
    assert exp.controller.describe_change("lamp", 0.4, 0.2) is None
    reply = exp.interpreter.interpret("Please separate from the vase.").reply
    assert reply.startswith("Keeping more distance from the vase: θ_vase 0.40 → 0.20 (may approach the vase")


def test_mppi_says_where_the_virtual_obstacle_stands():
    exp = load_experiment(CONFIGS / "driving_case1_regex.yaml")
    mppi = exp.controller
    ahead = mppi.params.offsets["front"][0]
    assert mppi.describe_change("front", 0.0, 1.0) == f"a virtual obstacle of radius 4.0 m, {ahead:g} m ahead"
    mppi.reset(np.array([0.0, 0.0, 0.0, 0.0]))
    said = mppi.describe_change("front", 0.0, 1.0)
    disc = mppi.virtual_disc("front", 1.0, np.array([0.0, 0.0, 0.0, 0.0]))
    assert said == f"a virtual obstacle of radius 4.0 m, centre ({disc.center[0]:.1f}, {disc.center[1]:.1f}), {ahead:g} m ahead"
    assert mppi.describe_change("front", 1.0, 0.0) == f"no virtual obstacle {ahead:g} m ahead any more"
    assert "at -0.2 rad from the heading" in mppi.describe_change("left_front", 0.0, 2.0)


def test_a_failing_describer_costs_nothing_but_its_words():
    exp = load_experiment(CONFIGS / "navigation_env_a_regex.yaml")
    exp.interpreter.describe_change = lambda *a: 1 / 0
    result = exp.interpreter.interpret("Please separate from the vase.")
    assert result.reply == "Keeping more distance from the vase: θ_vase 0.40 → 0.20" and result.error is None
