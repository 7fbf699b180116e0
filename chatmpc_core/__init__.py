"""ChatMPC: retune a running model predictive controller by chatting with it.

The core knows the interfaces, the plugin registry, configs, the runtime and the record; it
imports no plugin. Names are loaded on first use so that ``chatmpc --help`` starts fast.
"""

from importlib import import_module

__version__ = "0.1.0"

# The plugin API: everything a plugin needs, by the module that defines it (docs/plugins.md).
_EXPORTS = {
    "hookimpl": "chatmpc_core.hookspecs",
    **{name: "chatmpc_core.llm" for name in ("LLMBackend", "LLMError", "LLMTimeout")},
    **{name: "chatmpc_core.errors" for name in ("ComponentError", "ConfigError", "PluginError", "Problem")},
    **{name: "chatmpc_core.intents" for name in ("IntentSpec", "load_intents", "understood")},
    **{name: "chatmpc_core.updating" for name in ("LogStepMixin", "SignStepParams", "SignStepUpdater")},
    **{name: "chatmpc_core.builder" for name in ("ComponentBuilder",)},
    **{
        name: "chatmpc_core.interfaces"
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
            "Theta",
            "ThetaUser",
            "UpdaterState",
            "User",
            "VectorisableUser",
        )
    },
}

__all__ = [*_EXPORTS, "__version__"]


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'chatmpc_core' has no attribute {name!r}")
