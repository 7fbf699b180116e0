"""The build context: what a component may use when it is built."""

from __future__ import annotations

import importlib
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from chatmpc_core.api.world import Environment, ParameterSpec
from chatmpc_core.api.resources import bundled

from chatmpc_core.api.components import Plant

# --- build context -------------------------------------------------------------------------------


_DEFAULT_BUILDER: list[Callable[[], Any]] = []
DEFAULT_BUILDER_PROVIDER = "chatmpc_core.config.builder"
"""The module that installs the builder of contexts built without one (by hand, in tests)."""


def provide_default_builder(factory: Callable[[], Any]) -> None:
    """Install the builder of contexts built without one. ``chatmpc_core.config.builder`` installs
    its process-wide default when it is imported; the api layer never imports the config layer."""
    _DEFAULT_BUILDER[:] = [factory]


@dataclass
class Context:
    """What a component may use when it is built."""

    environment: Environment = field(default_factory=Environment)
    seed: int = 0
    base_dirs: tuple[Path, ...] = ()
    """Folders relative paths in the config are looked up in (the config file's first)."""
    roots: tuple[Path, ...] | None = None
    """Folders the config's paths (``fields.ConfigPath``) must lie in; None: not confined."""
    plant: Plant | None = None
    """The experiment's plant, once built (controllers and users are built after it)."""
    parameters: tuple[ParameterSpec, ...] = ()
    """The controller's θ specs, once it is built (extractors, updaters and users see them)."""
    extras: dict[str, Any] = field(default_factory=dict)
    builder: Any = None
    """The :class:`~chatmpc_core.config.builder.ComponentBuilder` that builds this experiment's
    components; None: the process's default (components built by hand, in tests)."""

    def component_builder(self):
        if self.builder is not None:
            return self.builder
        if not _DEFAULT_BUILDER:
            # The provider is found by name, as pluggy finds plugins: the api layer never
            # imports the config layer, which installs its builder when loaded.
            importlib.import_module(DEFAULT_BUILDER_PROVIDER)
        return _DEFAULT_BUILDER[0]()

    def entry(self, kind: str, type_name: str):
        """The registry entry of ``type_name`` (``name`` or ``name@distribution``); KeyError
        with a message listing what exists."""
        return self.component_builder().entry(kind, type_name)

    def build(self, kind: str, block: Mapping[str, Any], field: str | None = None, **overrides: Any):
        """Build a component a component needs (e.g. an extractor's language-model backend)
        from its block ``{type: NAME, ...}``, which sits at ``field`` of this component's block.
        The config's faults are raised as ComponentError at ``field.…``, the plugin's own as
        PluginError."""
        path = ("", *field.split(".")) if field else ("",)
        return self.component_builder().build(kind, block, self, path=path, **overrides)

    def resolve(self, path: str | Path) -> Path:
        """A path from the config, relative to the config file that named it."""
        if bundled(path) is not None:
            return bundled(path)
        p = Path(path).expanduser()
        if p.is_absolute():
            return p
        for base in self.base_dirs:
            if (base / p).exists():
                return base / p
        return (self.base_dirs[0] / p) if self.base_dirs else p

    def rng(self, salt: str) -> np.random.Generator:
        """A generator seeded from the run's seed and a component-specific salt."""
        return np.random.default_rng([self.seed, zlib.crc32(salt.encode("utf-8"))])
