"""Plugins come through entry points; a broken one is reported and the others keep working."""

import json
import subprocess
import sys
import types
from importlib.metadata import EntryPoint

import pytest

from conftest import CONFIGS, ROOT

from chatmpc_core import hookimpl
from chatmpc_core.config.registry import load_registry

BUNDLED = {
    ("plant", "double_integrator"),
    ("controller", "cbf_mpc"),
    ("extractor", "regex"),
    ("updater", "additive"),
    ("updater", "multiplicative"),
    ("user", "scripted"),
    ("user", "console"),
    ("user", "replay"),
}


def test_bundled_plugins_are_registered_through_entry_points():
    registry = load_registry()
    found = {(e.kind, e.name) for kind in registry.entries.values() for e in kind.values()}
    assert BUNDLED <= found
    assert registry.get("controller", "cbf_mpc").distribution == "chatmpc"


def test_a_broken_plugin_is_reported_by_name_and_the_rest_keep_working(monkeypatch):
    import chatmpc_core.config.registry as reg

    broken_register = types.ModuleType("broken_register")

    @hookimpl
    def register_plants(register):
        raise RuntimeError("no licence")

    broken_register.register_plants = register_plants
    sys.modules["broken_register"] = broken_register
    real = list(reg.entry_points(group="chatmpc"))
    fake = [
        EntryPoint("missing_module", "chatmpc_nowhere_to_be_found", "chatmpc"),
        EntryPoint("broken_register", "broken_register", "chatmpc"),
    ]
    monkeypatch.setattr(reg, "entry_points", lambda group: [*fake, *real])
    registry = reg.load_registry()
    reasons = {f.plugin: f.reason for f in registry.failures}
    assert "ModuleNotFoundError" in reasons["missing_module"]
    assert "no licence" in reasons["broken_register"]
    assert registry.get("plant", "double_integrator")
    with pytest.raises(KeyError, match="failed to load: missing_module.*broken_register"):
        registry.get("plant", "hovercraft")


def test_allow_list_of_plugins(monkeypatch):
    monkeypatch.setenv("CHATMPC_PLUGINS", "double_integrator,additive")
    registry = load_registry()
    assert registry.names("plant") == ["double_integrator"] and registry.names("controller") == []


def test_plugins_json_lists_kind_name_and_distribution(chatmpc):
    result = chatmpc("plugins", "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    rows = {(c["kind"], c["name"]): c["distribution"] for c in data["components"]}
    assert all(rows[key] == "chatmpc" for key in BUNDLED)


def test_help_imports_nothing_heavy():
    code = (
        "import sys; from typer.testing import CliRunner; from chatmpc_core.cli.app import app;"
        "r = CliRunner().invoke(app, ['--help']); assert r.exit_code == 0, r.output;"
        "heavy = [m for m in ('numpy', 'cvxpy', 'torch', 'transformers', 'sentence_transformers',"
        " 'matplotlib', 'pydantic', 'sklearn') if m in sys.modules]; print(heavy)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_third_party_plugin_from_its_own_package(tmp_path, chatmpc):
    """Install the example distribution (its own pyproject and entry point) and run a config
    that names its plant, without touching the core."""
    target = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
         "--target", str(target), str(ROOT / "examples" / "chatmpc-example-plant")],
        check=True,
    )
    env = {"PYTHONPATH": str(target)}
    listed = json.loads(chatmpc("plugins", "--json", env=env).stdout)["components"]
    listed = [{k: c[k] for k in ("kind", "name", "plugin", "distribution")} for c in listed]
    assert {"kind": "plant", "name": "drag_integrator", "plugin": "drag_integrator",
            "distribution": "chatmpc-example-plant"} in listed
    out = tmp_path / "run"
    config = ROOT / "examples" / "chatmpc-example-plant" / "example.yaml"
    result = chatmpc("run", config, "--out", out, "-q", "--set", "output.figures=false", env=env)
    assert result.returncode == 0, result.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] and all(t["reached_goal"] for t in summary["trials"])
    assert "drag_integrator" in (out / "config.yaml").read_text()
    versions = json.loads((out / "versions.json").read_text())
    assert versions["plugins"]["plant:drag_integrator"] == "chatmpc-example-plant"
    # Without the package the same config is a clear config error.
    missing = chatmpc("validate", config)
    assert missing.returncode == 2 and "unknown plant 'drag_integrator'" in missing.stderr
