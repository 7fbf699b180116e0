"""ChatMPC: retune a running model predictive controller by chatting with it.

Layers, each a package (docs/plugins.md): ``api`` (what plugins import), ``config`` (configs,
registry, builder), ``language`` (intents, interpreter, update laws), ``runtime`` (the loop),
``records``, ``sweep``, ``serve`` and ``cli``. The core imports no plugin. Names are loaded on
first use so that ``chatmpc --help`` starts fast.
"""

from chatmpc_core import _compat
from chatmpc_core._lazy import lazy_exports

__version__ = "0.2.0"

PLUGIN_API = "1.2.0"
"""The plugin API's version (semver): a plugin written for API 1.x runs on every 1.y, y ≥ x (old
forms kept with a DeprecationWarning for one minor version); 2.0 may break it (docs/plugins.md)."""

# The plugin API: everything a plugin needs, by the module that defines it (docs/plugins.md).
_EXPORTS = {
    "hookimpl": "api.hookspecs",
    **{name: "api.llm" for name in ("LLMBackend", "LLMError", "LLMTimeout")},
    **{name: "api.errors" for name in ("ComponentError", "ConfigError", "PluginError", "Problem")},
    **{name: "language.intents" for name in ("IntentSpec", "load_intents", "understood")},
    **{
        name: "language.updating"
        for name in ("ADDITIVE_LAW", "LOG_LAW", "SignStepLaw", "SignStepParams", "SignStepUpdater")
    },
    **{name: "config.builder" for name in ("ComponentBuilder",)},
    **{
        name: "api.interfaces"
        for name in (
            "Action",
            "Clarification",
            "Component",
            "Context",
            "Controller",
            "Environment",
            "ExplainingUser",
            "Intent",
            "IntentExtractor",
            "KinematicModelPlant",
            "LinearModelPlant",
            "Marker",
            "Obstacle",
            "Observation",
            "Option",
            "ParameterSpec",
            "ParameterUpdater",
            "Params",
            "Plant",
            "Target",
            "Theta",
            "ThetaUser",
            "UpdaterState",
            "User",
            "VectorisableUser",
            "BatchRule",
        )
    },
}

__all__ = [*_EXPORTS, "PLUGIN_API", "__version__"]

_compat.install()
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
