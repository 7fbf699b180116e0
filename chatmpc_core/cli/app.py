"""``chatmpc``: run, validate, interpret, chat, replay and compare. Exit codes: 0 ok, 2 bad input,
1 run failure, 130 interrupted.

One module per command group (``running``, ``inspecting``, ``study``), each a thin wrapper over the
core; heavy modules are imported inside the commands so that ``chatmpc --help`` answers at once.
"""

from __future__ import annotations

import typer

from chatmpc_core.cli import running  # noqa: F401 - each module registers its commands, in this order
from chatmpc_core.cli import inspecting  # noqa: F401, I001
from chatmpc_core.cli import study  # noqa: F401
from chatmpc_core.cli import training  # noqa: F401
from chatmpc_core.cli.base import EXIT_BAD_INPUT, EXIT_FAILURE, app, guarded  # noqa: F401
from chatmpc_core.cli.inspecting import EMPTY_PROMPT_REPLY, prompt_lines  # noqa: F401
from chatmpc_core.cli.running import _execute  # noqa: F401
from chatmpc_core.runtime.lines import trial_line  # noqa: F401


def _show_plugin_deprecations() -> None:
    """Old forms of the plugin API still work, and say so once each on stderr, naming the plugin
    (Python hides DeprecationWarnings raised outside ``__main__`` by default)."""
    import warnings

    from chatmpc_core.api.errors import PluginAPIDeprecation

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, PluginAPIDeprecation):
            typer.echo(f"warning: {message}", err=True)
        else:
            default_show(message, category, filename, lineno, file, line)

    default_show = warnings.showwarning
    warnings.showwarning = show
    warnings.filterwarnings("default", category=PluginAPIDeprecation)


def main() -> None:
    _show_plugin_deprecations()
    try:
        app()
    except KeyboardInterrupt:
        # A second Ctrl-C or SIGTERM while the first is being handled: still exit 130, quietly.
        raise SystemExit(130) from None


if __name__ == "__main__":
    main()
