"""Hooks a ChatMPC plugin implements. Each receives a ``register(name, cls)`` callable."""

import pluggy

hookspec = pluggy.HookspecMarker("chatmpc")
hookimpl = pluggy.HookimplMarker("chatmpc")


@hookspec
def register_plants(register):
    """Register plants (``chatmpc_core.Plant`` subclasses)."""


@hookspec
def register_controllers(register):
    """Register controllers (``chatmpc_core.Controller`` subclasses)."""


@hookspec
def register_extractors(register):
    """Register intent extractors (``chatmpc_core.IntentExtractor`` subclasses)."""


@hookspec
def register_updaters(register):
    """Register parameter updaters (``chatmpc_core.ParameterUpdater`` subclasses)."""


@hookspec
def register_users(register):
    """Register users (``chatmpc_core.User`` subclasses)."""


@hookspec
def register_llm_backends(register):
    """Register language-model backends (``chatmpc_core.api.llm.LLMBackend`` subclasses)."""
