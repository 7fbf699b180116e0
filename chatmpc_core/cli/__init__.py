"""The ``chatmpc`` command line (entry point ``chatmpc_core.cli:main``)."""

from chatmpc_core._lazy import lazy_exports

_EXPORTS = {
    name: "app"
    for name in ("main", "app", "guarded", "EXIT_BAD_INPUT", "EXIT_FAILURE", "EMPTY_PROMPT_REPLY",
                 "prompt_lines", "trial_line")
}

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
__all__ = list(_EXPORTS)
