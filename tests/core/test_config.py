"""Configs: composition, overrides, and errors that name file, line and field (exit 2)."""

from pathlib import Path

import pytest

from conftest import CONFIGS, write

from chatmpc_core.config.loading import load_config
from chatmpc_core.api.errors import ConfigError
from chatmpc_core.runtime.experiment import load_experiment

DATA = Path(__file__).parents[1] / "data"


def problems(path, overrides=(), registry=None):
    with pytest.raises(ConfigError) as info:
        load_experiment(path, list(overrides), registry=registry)
    return [str(p) for p in info.value.problems]


def test_environment_b_extends_the_base_and_overrides_fields():
    config, raw = load_config(CONFIGS / "navigation_env_b.yaml")
    assert config.name == "navigation_env_b"
    assert [o.center for o in config.environment.obstacles] == [(-1.0, -4.0), (1.5, -3.0)]
    assert config.plant.params()["x0"] == [0.0, -10.0, 0.0, 0.0]
    assert config.plant.params()["dt"] == 0.2  # inherited
    assert raw.files[0].name == "navigation_env_b.yaml"


def test_command_line_overrides(registry):
    exp = load_experiment(
        DATA / "fake_env.yaml",
        ["controller.gain0=0.8", "environment.obstacles.0.radius=0.7", "runtime.trials=2"],
        registry=registry,
    )
    assert exp.interpreter.theta == {"gain": 0.8}
    assert exp.environment.obstacles[0].radius == 0.7
    assert exp.config.runtime.trials == 2


def test_typo_in_a_component_field(tmp_path, registry):
    cfg = write(tmp_path / "c.yaml", f"extends: {DATA / 'fake_env.yaml'}\ncontroller:\n  gian0: 0.3\n")
    [msg] = problems(cfg, registry=registry)
    assert msg.startswith(f"{cfg}:3: controller.gian0: unknown field")
    assert "gain0" in msg  # the fields that do exist


def test_wrong_type_names_the_line_in_the_file_that_set_it(tmp_path, registry):
    cfg = write(tmp_path / "c.yaml", f"extends: {DATA / 'fake_env.yaml'}\nruntime:\n  trials: many\n")
    [msg] = problems(cfg, registry=registry)
    assert f"{cfg}:3: runtime.trials:" in msg and "integer" in msg


def test_error_in_a_list_item(tmp_path, registry):
    cfg = write(
        tmp_path / "c.yaml",
        f"extends: {DATA / 'fake_env.yaml'}\nenvironment:\n  obstacles:\n"
        "    - {name: vase, center: [0, 1], radius: -2}\n",
    )
    [msg] = problems(cfg, registry=registry)
    assert f"{cfg}:4: environment.obstacles[0].radius:" in msg


def test_unknown_component(tmp_path, registry):
    cfg = write(tmp_path / "c.yaml", f"extends: {DATA / 'fake_env.yaml'}\nplant:\n  type: hovercraft\n")
    [msg] = problems(cfg, registry=registry)
    assert f"{cfg}:3: plant.type: unknown plant 'hovercraft'" in msg
    assert "double_integrator" in msg


def test_bad_yaml(tmp_path):
    cfg = write(tmp_path / "c.yaml", "name: x\nplant: {type: double_integrator\ncontroller: 3\n")
    [msg] = problems(cfg)
    assert msg.startswith(f"{cfg}:") and "invalid YAML" in msg


def test_duplicate_key(tmp_path):
    cfg = write(tmp_path / "c.yaml", "name: a\nname: b\n")
    [msg] = problems(cfg)
    assert f"{cfg}:2: name: duplicate key" in msg


def test_missing_file_and_extends_cycle(tmp_path):
    assert "file not found" in problems(tmp_path / "nope.yaml")[0]
    a = write(tmp_path / "a.yaml", "extends: b.yaml\n")
    write(tmp_path / "b.yaml", "extends: a.yaml\n")
    assert "cycle" in problems(a)[0]


def test_bad_override(registry):
    [msg] = problems(DATA / "fake_env.yaml", ["controller.gain0=fast"], registry=registry)
    assert "--set controller.gain0=fast" in msg and "controller.gain0" in msg
    assert "KEY=VALUE" in problems(DATA / "fake_env.yaml", ["controller"], registry=registry)[0]


def test_missing_intents_file_points_at_the_field(tmp_path, registry):
    cfg = write(
        tmp_path / "c.yaml",
        f"extends: {DATA / 'fake_env.yaml'}\nextractor:\n  type: regex\n  intents: nowhere.yaml\n",
    )
    [msg] = problems(cfg, registry=registry)
    assert f"{cfg}:4: extractor.intents: intents file not found" in msg


def test_intent_marker_naming_an_unknown_parameter(tmp_path, registry):
    intents = write(tmp_path / "i.yaml", "intents:\n  x:\n    marker: {sofa: 1}\n    patterns: [sofa]\n")
    cfg = write(
        tmp_path / "c.yaml",
        f"extends: {DATA / 'fake_env.yaml'}\nextractor:\n  type: regex\n  intents: {intents}\n",
    )
    [msg] = problems(cfg, registry=registry)
    assert f"{intents}:3: intents.x.marker: unknown parameter(s) sofa" in msg


@pytest.mark.parametrize(
    "text, expected",
    [
        ("runtime:\n  trials: many\n", ":3: runtime.trials"),
        ("plant:\n  type: hovercraft\n", ":3: plant.type: unknown plant"),
        ("controller:\n  horizon: [\n", "invalid YAML"),
        ("updater:\n  eta0: 0.5\n", "updater.eta0"),
    ],
)
def test_cli_reports_bad_input_with_exit_2_and_no_traceback(tmp_path, chatmpc, text, expected):
    cfg = write(tmp_path / "c.yaml", f"extends: {CONFIGS / 'navigation_env_a.yaml'}\n{text}")
    for command in (["validate"], ["run", "--out", tmp_path / "out"]):
        result = chatmpc(*command, cfg)
        assert result.returncode == 2, result.stderr
        assert expected in result.stderr
        assert "Traceback" not in result.stderr + result.stdout


def test_unknown_top_level_field_lists_the_known_ones(tmp_path, registry):
    cfg = write(tmp_path / "c.yaml", f"extends: {DATA / 'fake_env.yaml'}\nruntim:\n  trials: 2\n")
    [msg] = problems(cfg, registry=registry)
    assert f"{cfg}:2: runtim: unknown field (expected one of:" in msg and "runtime" in msg
