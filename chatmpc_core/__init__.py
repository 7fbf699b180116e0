"""ChatMPC: retune a running model predictive controller by chatting with it.

The core knows the interfaces, the plugin registry, configs, the runtime and the record; it
imports no plugin. Names are loaded on first use so that ``chatmpc --help`` starts fast.
"""

from importlib import import_module

__version__ = "0.1.0"

_EXPORTS = {
    "hookimpl": "chatmpc_core.hookspecs",
    "LLMBackend": "chatmpc_core.llm",
    **{
        name: "chatmpc_core.interfaces"
        for name in (
            "Action",
            "Clarification",
            "Component",
            "Context",
            "Controller",
            "Environment",
            "Intent",
            "IntentExtractor",
            "Marker",
            "Obstacle",
            "Observation",
            "Option",
            "ParameterSpec",
            "ParameterUpdater",
            "Params",
            "Plant",
            "Theta",
            "UpdaterState",
            "User",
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
