"""The plugin's own tests: registered with chatmpc_core.testing, not installed."""

from pathlib import Path

import chatmpc_example_suite

pytest_plugins = ["chatmpc_core.testing"]

HERE = Path(__file__).resolve().parent.parent


def test_every_component_registers(chatmpc_plugins):
    registry = chatmpc_plugins.register(chatmpc_example_suite, distribution="chatmpc-example-suite")
    mine = [f for f in registry.failures if f.plugin == "chatmpc_example_suite"]
    assert not mine
    for kind, name in [("plant", "single_integrator"), ("controller", "potential_field"),
                       ("extractor", "keywords"), ("updater", "floored_factor"), ("user", "checklist")]:
        assert registry.get(kind, name).distribution == "chatmpc-example-suite"


def test_the_example_config_builds_and_understands(chatmpc_plugins):
    chatmpc_plugins.register(chatmpc_example_suite)
    exp = chatmpc_plugins.load(HERE / "example.yaml")
    assert [s.name for s in exp.context.parameters] == ["vase", "toy"]
    assert exp.interpreter.interpret("Separate from the vase.").marker == {"vase": -1, "toy": 0}
    result = chatmpc_plugins.cli("validate", HERE / "example.yaml", "--set", "user.prompts.0=' '")
    assert result.exit_code == 2 and "user.prompts" in result.stderr
