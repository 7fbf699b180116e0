"""Test a plugin without installing it.

In a test module (or with ``pytest_plugins = ["chatmpc_core.testing"]`` in the top-level
``conftest.py``)::

    from chatmpc_core.testing import chatmpc_plugins  # noqa: F401  (the fixture)

    import my_plugin

    def test_my_plant_runs(chatmpc_plugins, tmp_path):
        chatmpc_plugins.register(my_plugin)               # as its entry point would
        result = chatmpc_plugins.cli("validate", "my_config.yaml")
        assert result.exit_code == 0, result.stderr
        exp = chatmpc_plugins.load("my_config.yaml")      # an Experiment, components built

Everything that loads the registry during the test (the CLI in-process, ``load_experiment``,
components built by hand) sees the registered modules; they are gone after the test.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

from chatmpc_core.config import builder as _builder
from chatmpc_core.config import registry as _registry
@dataclass
class CliResult:
    exit_code: int
    stdout: str
    stderr: str


class PluginHarness:
    """Registers plugin modules for one test (see the module's docstring)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self._monkeypatch = monkeypatch
        self._plugins: list[tuple[str, object, str]] = []
        monkeypatch.setattr(_registry, "TEST_PLUGINS", self._plugins)
        monkeypatch.setattr(_builder, "_default", [])

    def register(self, module: ModuleType | object, name: str | None = None,
                 distribution: str | None = None) -> "_registry.Registry":
        """Register ``module`` (its ``@hookimpl`` functions) as the plugin ``name`` of
        ``distribution`` (default: the module's name and its top-level package); returns the
        registry as every later load sees it. Check ``registry.failures`` for what is wrong."""
        module_name = getattr(module, "__name__", None) or type(module).__name__
        self._plugins.append((name or module_name.rsplit(".", 1)[-1], module, distribution or module_name.split(".")[0]))
        self._monkeypatch.setattr(_builder, "_default", [])
        return self.registry

    @property
    def registry(self) -> "_registry.Registry":
        return _registry.load_registry()

    def load(self, config: str | Path, overrides: list[str] | None = None) -> Any:
        """Load and build an experiment (every component) with the registered plugins."""
        from chatmpc_core.runtime.experiment import load_experiment

        return load_experiment(config, overrides)

    def cli(self, *args: Any) -> CliResult:
        """Run ``chatmpc ARGS...`` in this process; exit code, stdout and stderr."""
        from typer.testing import CliRunner

        from chatmpc_core.cli.app import app

        result = CliRunner().invoke(app, [str(a) for a in args])
        if result.exception is not None and not isinstance(result.exception, SystemExit):
            raise result.exception
        return CliResult(result.exit_code, result.stdout, result.stderr)


@pytest.fixture
def chatmpc_plugins(monkeypatch: pytest.MonkeyPatch) -> PluginHarness:
    """Register plugin modules without installing them; see :mod:`chatmpc_core.testing`."""
    return PluginHarness(monkeypatch)
