"""The plugin author's contract: what a plugin may get wrong is reported, not ignored; errors say
whose fault they are; capabilities are checked at build time; ``describe`` lists fields."""

import ast
import json
import shutil
import subprocess
import sys
import types

import numpy as np
import pytest
from pydantic import BaseModel, ConfigDict, Field

from conftest import CONFIGS, ROOT, write

import chatmpc_core
from chatmpc_core import ComponentError, ConfigError, Params, Plant, User, hookimpl
from chatmpc_core.testing import chatmpc_plugins  # noqa: F401  (the fixture)

SUITE = ROOT / "examples" / "chatmpc-example-suite"
ENV_A = CONFIGS / "navigation_env_a_regex.yaml"


def plugin(name: str, **functions) -> types.ModuleType:
    """A plugin module made of ``functions`` (hook implementations or not)."""
    module = types.ModuleType(name)
    for attr, fn in functions.items():
        setattr(module, attr, fn)
    return module


# --- a distribution of each kind, from its own package ----------------------------------------


def test_a_distribution_of_each_kind_installs_and_runs_a_bundled_environment(tmp_path, chatmpc):
    src = tmp_path / "chatmpc-example-suite"
    shutil.copytree(SUITE, src, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info", "build"))
    # Only what chatmpc_core exports: every import of the core is from the package itself.
    for path in (src / "src").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("chatmpc_core"):
                assert node.module == "chatmpc_core", f"{path.name} imports {node.module}"
                assert all(hasattr(chatmpc_core, a.name) for a in node.names)
            if isinstance(node, ast.Import):
                assert not any(a.name.startswith("chatmpc_core.") for a in node.names)
    target = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
         "--target", str(target), str(src)],
        check=True,
    )
    env = {"PYTHONPATH": str(target)}
    elsewhere = tmp_path / "elsewhere"
    config = write(elsewhere / "mine.yaml", """\
extends: chatmpc:navigation_base.yaml
name: third_party
plant: {type: single_integrator, dt: 0.2, x0: [-5.0, -5.0]}
controller: {type: potential_field, theta0: 0.4}
extractor: {type: keywords, intents: chatmpc:intents/navigation.yaml}
updater: {type: floored_factor, eta0: 2.0, min_factor: 1.2}
user: {type: checklist, prompts: ["Separate from the vase.", "You don't have to be so careful about the toy."]}
runtime: {trials: 3, max_steps: 120}
output: {figures: false}
""")
    listed = json.loads(chatmpc("plugins", "--json", env=env).stdout)["components"]
    mine = {(c["kind"], c["name"]) for c in listed if c["distribution"] == "chatmpc-example-suite"}
    assert mine == {("plant", "single_integrator"), ("controller", "potential_field"),
                    ("extractor", "keywords"), ("updater", "floored_factor"), ("user", "checklist")}
    out = tmp_path / "run"
    result = chatmpc("run", "mine.yaml", "--out", out, "-q", env=env, cwd=elsewhere)
    assert result.returncode == 0, result.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] and len(summary["trials"]) == 3
    assert all(t["reached_goal"] and not t["collided"] for t in summary["trials"])
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    intents = [e["intent"] for e in events if e["event"] == "interpretation"]
    assert intents == ["away_from_vase", "closer_to_toy"]
    # θ_vase halved, then θ_toy doubled: the plugin's updater, the bundled intents.
    thetas = [t["theta"] for t in summary["trials"]]
    assert thetas[1]["vase"] == pytest.approx(0.2) and thetas[2]["toy"] == pytest.approx(0.8)
    versions = json.loads((out / "versions.json").read_text())
    assert versions["plugins"]["controller:potential_field"] == "chatmpc-example-suite"
    assert not (elsewhere / "runs").exists()


def test_bundled_configs_are_installed_and_extendable_from_anywhere(tmp_path, chatmpc):
    config = write(tmp_path / "a.yaml", "extends: chatmpc:navigation_env_a_regex.yaml\nname: from_here\n")
    result = chatmpc("validate", config, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "θ: vase=0.4, toy=0.4" in result.stdout
    missing = write(tmp_path / "b.yaml", "extends: chatmpc:no_such_env.yaml\n")
    result = chatmpc("validate", missing, cwd=tmp_path)
    assert result.returncode == 2 and "no_such_env.yaml" in result.stderr and "file not found" in result.stderr


# --- each silent case, now reported --------------------------------------------------------------


class _Still(Plant):
    """A plant that never moves."""

    input_dim = 2

    def reset(self):
        return np.array([-5.0, -5.0])

    def step(self, u):
        return np.array([-5.0, -5.0])

    def position(self, x):
        return np.asarray(x[:2])


def _failures(registry, plugin_name):
    return " | ".join(f.reason for f in registry.failures if f.plugin == plugin_name)


def test_a_misspelt_hook_is_reported(chatmpc_plugins):
    @hookimpl
    def register_plant(register):
        register("still", _Still)

    registry = chatmpc_plugins.register(plugin("typo", register_plant=register_plant))
    assert "register_plant" in _failures(registry, "typo")
    assert "did you mean register_plants?" in _failures(registry, "typo")
    result = chatmpc_plugins.cli("plugins")
    assert "plugin 'typo'" in result.stderr and "register_plant" in result.stderr
    result = chatmpc_plugins.cli("validate", ENV_A)
    assert result.exit_code == 0 and "plugin 'typo'" in result.stderr and "register_plant" in result.stderr


def test_a_hook_without_hookimpl_is_reported(chatmpc_plugins):
    def register_plants(register):
        register("still", _Still)

    registry = chatmpc_plugins.register(plugin("unmarked", register_plants=register_plants))
    assert "register_plants is not marked @hookimpl" in _failures(registry, "unmarked")


def test_a_hook_that_registers_nothing_is_reported(chatmpc_plugins):
    @hookimpl
    def register_plants(register):
        pass

    registry = chatmpc_plugins.register(plugin("empty", register_plants=register_plants))
    assert "register_plants registered nothing" in _failures(registry, "empty")


def test_params_that_let_unknown_fields_pass_are_refused_by_name(chatmpc_plugins):
    class LooseParams(BaseModel):  # not chatmpc_core.Params
        horizon: int = 10

    class Allowing(Params):
        model_config = ConfigDict(extra="allow", frozen=True)
        horizon: int = 10

    class Loose(_Still):
        Params = LooseParams

    class Lenient(_Still):
        Params = Allowing

    class Entry(BaseModel):  # a nested model that does not forbid unknown fields
        text: str = ""

    class NestedParams(Params):
        entries: list[Entry] = []

    class Nested(_Still):
        Params = NestedParams

    class NotAPlant:
        Params = Params

    @hookimpl
    def register_plants(register):
        register("loose", Loose)
        register("lenient", Lenient)
        register("not_a_plant", NotAPlant)
        register("nested", Nested)
        register("still", _Still)

    registry = chatmpc_plugins.register(plugin("sloppy", register_plants=register_plants))
    reasons = _failures(registry, "sloppy")
    assert "plant 'loose' not registered" in reasons and "does not derive from chatmpc_core.Params" in reasons
    assert "plant 'lenient' not registered" in reasons and "lets unknown fields pass" in reasons
    assert "plant 'not_a_plant' not registered" in reasons and "not a subclass of chatmpc_core.Plant" in reasons
    assert "plant 'nested' not registered: the model inside its Params Entry lets unknown fields pass" in reasons
    assert registry.names("plant").count("still") == 1 and "loose" not in registry.names("plant")


# --- name clashes ------------------------------------------------------------------------------


def test_a_clash_is_refused_naming_both_then_chosen_explicitly(chatmpc_plugins, tmp_path):
    from chatmpc_plugins.controllers.cbf_mpc import CbfMpc

    class Impostor(CbfMpc):
        """Not the real one."""

    @hookimpl
    def register_controllers(register):
        register("cbf_mpc", Impostor)

    chatmpc_plugins.register(plugin("impostor", register_controllers=register_controllers),
                             distribution="impostor-dist")
    result = chatmpc_plugins.cli("validate", ENV_A)
    assert result.exit_code == 2
    assert "'chatmpc'" in result.stderr and "'impostor-dist'" in result.stderr
    assert "cbf_mpc@chatmpc" in result.stderr and "navigation_base.yaml" in result.stderr
    listed = chatmpc_plugins.cli("plugins")
    assert "cbf_mpc@chatmpc" in listed.stdout and "cbf_mpc@impostor-dist" in listed.stdout
    for dist, cls_name in (("chatmpc", "CbfMpc"), ("impostor-dist", "Impostor")):
        config = write(tmp_path / f"{dist}.yaml", f"""\
extends: {ENV_A}
controller: {{type: cbf_mpc@{dist}, horizon: 8, theta0: 0.4, theta_bounds: [0.01, 1.0]}}
""")
        assert chatmpc_plugins.cli("validate", config).exit_code == 0
        assert type(chatmpc_plugins.load(config).controller).__name__ == cls_name


# --- whose fault: the config's, the plugin's, the core's -----------------------------------------


class _BuggyParams(Params):
    crash: str = Field("none", description="none, build, step or field.")


class _Buggy(_Still):
    Params = _BuggyParams

    def __init__(self, params, context):
        super().__init__(params, context)
        self.dt = 0.2
        if params.crash == "build":
            {}["typo"] = len(None)  # the plugin's own bug: a TypeError
        if params.crash == "field":
            raise ComponentError("must name a calibration file that exists", "crash")

    def linear_model(self):
        return np.eye(2), 0.2 * np.eye(2)

    def step(self, u):
        if self.params.crash == "step":
            return 1 / 0
        return super().step(u)


@pytest.fixture
def buggy(chatmpc_plugins, tmp_path):
    @hookimpl
    def register_plants(register):
        register("buggy", _Buggy)

    chatmpc_plugins.register(plugin("buggy_plugin", register_plants=register_plants),
                             distribution="chatmpc-buggy")

    def config(crash: str):
        return write(tmp_path / f"{crash}.yaml", f"""\
extends: {ENV_A}
plant: {{type: buggy, crash: {crash}}}
runtime: {{trials: 1, max_steps: 3}}
output: {{figures: false}}
""")

    return chatmpc_plugins, config


def test_a_plugin_bug_while_building_is_exit_1_naming_component_and_distribution(buggy, monkeypatch):
    harness, config = buggy
    result = harness.cli("validate", config("build"))
    assert result.exit_code == 1
    assert "plant 'buggy' (from distribution 'chatmpc-buggy') failed to build: TypeError" in result.stderr
    assert "invalid input" not in result.stderr and "Traceback" not in result.stderr
    assert "CHATMPC_DEBUG=1" in result.stderr
    monkeypatch.setenv("CHATMPC_DEBUG", "1")
    result = harness.cli("validate", config("build"))
    assert result.exit_code == 1 and "Traceback" in result.stderr and "len(None)" in result.stderr


def test_a_plugin_bug_while_running_is_exit_1_naming_it(buggy, tmp_path, monkeypatch):
    harness, config = buggy
    result = harness.cli("run", config("step"), "--out", tmp_path / "run", "-q")
    assert result.exit_code == 1
    assert "plant 'buggy'" in result.stderr and "'chatmpc-buggy'" in result.stderr
    assert "ZeroDivisionError" in result.stderr and "Traceback" not in result.stderr
    monkeypatch.setenv("CHATMPC_DEBUG", "1")
    result = harness.cli("run", config("step"), "--out", tmp_path / "run2", "-q")
    assert result.exit_code == 1 and "Traceback" in result.stderr and "1 / 0" in result.stderr


def test_a_bad_field_reported_by_the_plugin_and_a_config_error_are_exit_2(buggy, tmp_path, monkeypatch):
    harness, config = buggy
    monkeypatch.setenv("CHATMPC_DEBUG", "1")  # still no traceback: it is the user's input
    result = harness.cli("validate", config("field"))
    assert result.exit_code == 2 and "Traceback" not in result.stderr
    assert "field.yaml:2: plant.crash: must name a calibration file" in result.stderr
    typo = write(tmp_path / "typo.yaml", f"extends: {ENV_A}\nplant: {{type: buggy, crahs: build}}\n")
    result = harness.cli("validate", typo)
    assert result.exit_code == 2 and "Traceback" not in result.stderr
    assert "typo.yaml:2: plant.crahs: unknown field (fields of 'buggy': crash)" in result.stderr


def test_a_plugin_that_fails_to_import_is_exit_1_with_its_traceback_on_demand(chatmpc, tmp_path):
    site = tmp_path / "site"
    write(site / "chatmpc_broken_import.py", "import chatmpc_no_such_dependency\n")
    dist = site / "chatmpc_broken-0.1.dist-info"
    write(dist / "METADATA", "Metadata-Version: 2.1\nName: chatmpc-broken\nVersion: 0.1\n")
    write(dist / "entry_points.txt", "[chatmpc]\nbroken_plant = chatmpc_broken_import\n")
    config = write(tmp_path / "c.yaml", f"extends: {ENV_A}\nplant: {{type: broken_plant}}\n")
    env = {"PYTHONPATH": str(site)}
    result = chatmpc("validate", config, env=env)
    assert result.returncode == 1, result.stderr
    assert "plant 'broken_plant' (from distribution 'chatmpc-broken') failed to load" in result.stderr
    assert "chatmpc_no_such_dependency" in result.stderr and "Traceback" not in result.stderr
    result = chatmpc("validate", config, env={**env, "CHATMPC_DEBUG": "1"})
    assert result.returncode == 1 and "Traceback" in result.stderr
    assert "chatmpc_broken_import.py" in result.stderr


def test_a_core_bug_is_exit_1_without_blaming_a_plugin(chatmpc_plugins, monkeypatch):
    import chatmpc_core.runtime.experiment as experiment

    def broken(*args, **kwargs):
        raise RuntimeError("the core is broken")

    monkeypatch.setattr(experiment, "Interpreter", broken)
    result = chatmpc_plugins.cli("validate", ENV_A)
    assert result.exit_code == 1 and "the core is broken" in result.stderr
    assert "internal error" in result.stderr and "plugin" not in result.stderr


# --- capabilities ------------------------------------------------------------------------------


def test_a_missing_capability_is_caught_at_build_naming_both(chatmpc_plugins, tmp_path):
    class Unicycle(_Still):
        """No linear model."""

        dt = 0.2

    @hookimpl
    def register_plants(register):
        register("unicycle", Unicycle)

    chatmpc_plugins.register(plugin("uni", register_plants=register_plants))
    config = write(tmp_path / "u.yaml", f"extends: {ENV_A}\nplant: {{type: unicycle}}\n")
    with pytest.raises(ConfigError) as err:
        chatmpc_plugins.load(config)
    [problem] = err.value.problems
    assert problem.field == "controller.type"
    assert problem.message.startswith("cbf_mpc needs a plant with a linear model")
    assert problem.message.endswith("plant 'unicycle' has none")
    result = chatmpc_plugins.cli("validate", config)
    assert result.exit_code == 2 and "cbf_mpc needs a plant with a linear model" in result.stderr
    # mppi needs a kinematic model: the double integrator has none.
    driving = write(tmp_path / "d.yaml", f"extends: {CONFIGS / 'driving_case1_regex.yaml'}\n"
                    "plant: {type: double_integrator}\n")
    result = chatmpc_plugins.cli("validate", driving)
    assert result.exit_code == 2
    assert "mppi needs a plant with a kinematic model" in result.stderr and "'double_integrator' has none" in result.stderr


# --- components that build components ------------------------------------------------------------


class _InnerParams(Params):
    words: int = Field(1, ge=1)


class _Inner(User):
    Params = _InnerParams


class _CompositeParams(Params):
    inner: dict = Field(default_factory=lambda: {"type": "inner"})


class _Composite(User):
    """A user that delegates to another user, built through the context's builder."""

    Params = _CompositeParams

    def __init__(self, params, context):
        super().__init__(params, context)
        self.inner = context.build("user", params.inner, field="inner")
        self.builder = context.builder


def test_components_build_components_with_the_experiments_builder(chatmpc_plugins, tmp_path, monkeypatch):
    import chatmpc_core.config.builder as builder_module
    import chatmpc_core.config.registry as registry_module

    @hookimpl
    def register_users(register):
        register("inner", _Inner)
        register("composite", _Composite)

    chatmpc_plugins.register(plugin("nested", register_users=register_users))
    loads = []
    real = registry_module.load_registry
    monkeypatch.setattr(registry_module, "load_registry", lambda *a, **k: loads.append(1) or real(*a, **k))
    monkeypatch.setattr(builder_module, "load_registry", registry_module.load_registry)
    import chatmpc_core.runtime.experiment as experiment

    monkeypatch.setattr(experiment, "load_registry", registry_module.load_registry)
    config = write(tmp_path / "n.yaml", f"extends: {ENV_A}\nuser: {{type: composite, inner: {{type: inner, words: 3}}}}\n")
    exp = chatmpc_plugins.load(config)
    assert isinstance(exp.user.inner, _Inner) and exp.user.inner.params.words == 3
    assert exp.user.builder is exp.context.builder and len(loads) == 1
    bad = write(tmp_path / "bad.yaml", f"extends: {ENV_A}\nuser:\n  type: composite\n  inner: {{type: inner, words: 0}}\n")
    with pytest.raises(ConfigError) as err:
        chatmpc_plugins.load(bad)
    [problem] = err.value.problems
    assert problem.field == "user.inner.words" and problem.line == 4


# --- describe and plugins ----------------------------------------------------------------------


def test_describe_lists_fields_with_type_default_bounds_and_description(chatmpc_plugins):
    text = chatmpc_plugins.cli("describe", "cbf_mpc")
    assert text.exit_code == 0, text.stderr
    assert text.stdout.startswith("controller cbf_mpc (distribution chatmpc")
    assert "  horizon: int; default 20; ≥ 1, ≤ 1000\n      Prediction horizon H in steps." in text.stdout
    assert "requires: plant: a plant with a linear model" in text.stdout
    data = json.loads(chatmpc_plugins.cli("describe", "updater/additive", "--json").stdout)
    assert data["kind"] == "updater" and data["name"] == "additive" and data["distribution"] == "chatmpc"
    fields = {f["name"]: f for f in data["fields"]}
    # The paper's law, the robust law's options and the standing targets' (plugin API 1.2).
    assert set(fields) == {"eta0", "gamma", "flip_rule", "law", "double_flip_decay", "eta_min", "eta_max",
                           "standing_targets", "away", "target_margin"}
    assert fields["law"]["default"] == "paper"
    assert fields["gamma"]["default"] == 0.5 and "Decay" in fields["gamma"]["description"]
    horizon = {f["name"]: f for f in json.loads(chatmpc_plugins.cli("describe", "controller/cbf_mpc", "--json").stdout)["fields"]}["horizon"]
    assert horizon == {"name": "horizon", "type": "int", "required": False, "default": 20,
                       "bounds": {"ge": 1, "le": 1000}, "description": "Prediction horizon H in steps."}
    prompts = {f["name"]: f for f in json.loads(chatmpc_plugins.cli("describe", "scripted", "--json").stdout)["fields"]}
    assert "prompts" in prompts
    missing = chatmpc_plugins.cli("describe", "plant/hovercraft")
    assert missing.exit_code == 2 and "no such component" in missing.stderr
    assert chatmpc_plugins.cli("describe", "gizmo/x").exit_code == 2


def test_plugins_shows_each_components_summary_line(chatmpc_plugins):
    result = chatmpc_plugins.cli("plugins")
    line = next(l for l in result.stdout.splitlines() if l.split()[:2] == ["controller", "cbf_mpc"])
    assert line.split(None, 3)[3] == "CBF-MPC whose θ (one decay rate per recognised obstacle) the user retunes by chat."
    rows = json.loads(chatmpc_plugins.cli("plugins", "--json").stdout)["components"]
    assert all("summary" in r for r in rows)


def test_registering_an_installed_plugin_again_does_not_clash(chatmpc_plugins):
    import chatmpc_plugins.plants.double_integrator as installed

    registry = chatmpc_plugins.register(installed, name="double_integrator", distribution="chatmpc")
    assert registry.get("plant", "double_integrator").distribution == "chatmpc"
    assert not registry.failures and not registry.clashes["plant"]


def test_a_normal_install_ships_the_bundled_configs(tmp_path, chatmpc):
    """Not only the editable install: the wheel holds configs/ as the chatmpc_configs package."""
    wheels, target, src = tmp_path / "wheels", tmp_path / "site", tmp_path / "src"
    for part in ("chatmpc_core", "plugins", "configs"):  # a clean copy: nothing is built in the tree
        shutil.copytree(ROOT / part, src / part, ignore=shutil.ignore_patterns("__pycache__"))
    for part in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / part, src / part)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation",
                    "-w", str(wheels), str(src)], check=True, cwd=tmp_path)
    [wheel] = wheels.glob("chatmpc-*.whl")
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target", str(target),
                    str(wheel)], check=True)
    env = {"PYTHONPATH": str(target)}
    where = subprocess.run([sys.executable, "-c", "from chatmpc_core.api.resources import root; print(root())"],
                           capture_output=True, text=True, env={**__import__("os").environ, **env}, check=True)
    assert where.stdout.strip() == str((target / "chatmpc_configs").resolve())
    config = write(tmp_path / "a.yaml", "extends: chatmpc:navigation_env_a_regex.yaml\n")
    result = chatmpc("validate", config, env=env, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
