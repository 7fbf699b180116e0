"""Errors by whose fault they are; the CLI turns each into a message and an exit code.

* :class:`ConfigError` — the user's input (config, override, argument): exit 2, the message
  names file, line and field, never a traceback.
* :class:`ComponentError` — raised by a component about one of its own fields; the builder
  reports it as a :class:`ConfigError` at that field.
* :class:`PluginError` — a plugin's own failure (a bug in its constructor or step, an import
  that fails): exit 1, naming the component and the distribution it came from; the traceback
  with ``CHATMPC_DEBUG=1``.
* anything else is a failure of the core: exit 1.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Problem:
    """One thing wrong with the input, and where: file, line and field path."""

    message: str
    file: str | None = None
    line: int | None = None
    field: str | None = None

    def __str__(self) -> str:
        where = ""
        if self.file:
            where = self.file + (f":{self.line}" if self.line else "")
        parts = [p for p in (where, self.field) if p]
        return ": ".join([*parts, self.message])


class ConfigError(Exception):
    """Bad input (config file, command-line override, arguments): exit code 2."""

    def __init__(self, problems: list[Problem] | Problem | str) -> None:
        if isinstance(problems, str):
            problems = [Problem(problems)]
        elif isinstance(problems, Problem):
            problems = [problems]
        self.problems = problems
        super().__init__("\n".join(str(p) for p in problems))


class ComponentError(ValueError):
    """Raised by a component's constructor about one of its fields (e.g. a missing file).

    ``field`` is the field's dotted path inside the component's block (``"intents"``,
    ``"backend.model"``); the builder reports the message at that field's place in the config
    (exit 2). Any other exception a constructor raises is the plugin's own failure (exit 1)."""

    def __init__(self, message: str, field: str | None = None) -> None:
        self.field = field
        super().__init__(message)


class PluginError(Exception):
    """A plugin failed to build or to run: not the user's fault (exit 1).

    ``kind`` and ``name`` say which component, ``distribution`` where it came from, ``stage``
    what it was doing (``"build"``, ``"run"``); the original exception is ``__cause__``."""

    def __init__(
        self, kind: str, name: str, distribution: str, stage: str, reason: str, hint: str = ""
    ) -> None:
        self.kind, self.name, self.distribution, self.stage = kind, name, distribution, stage
        self.reason, self.hint = reason, hint
        self.traceback = ""
        """A traceback recorded earlier (a plugin's import), shown with ``CHATMPC_DEBUG=1``."""
        verb = {"build": "failed to build", "load": "failed to load"}.get(stage, f"failed during {stage}")
        text = f"{kind} {name!r} (from distribution {distribution!r}) {verb}: {reason}"
        super().__init__(text + (f"\n  {hint}" if hint else ""))


class PluginAPIDeprecation(DeprecationWarning):
    """A plugin uses a form of the plugin API that still works but goes away at the next major
    version (``chatmpc_core.PLUGIN_API``); ``chatmpc`` shows it on stderr, naming the plugin."""
