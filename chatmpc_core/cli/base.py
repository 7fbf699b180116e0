"""The command line's shared parts: the Typer app, how failures become exit codes and messages.

Exit codes: 0 ok, 2 bad input, 1 run failure, 130 interrupted.
"""

from __future__ import annotations

import functools
import os
import time
from pathlib import Path
from typing import List, Optional

import typer



app = typer.Typer(
    help="ChatMPC: retune a running model predictive controller by chatting with it.",
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)

EXIT_FAILURE, EXIT_BAD_INPUT = 1, 2

SetOption = typer.Option(
    None, "--set", metavar="KEY=VALUE", help="Override a config field, e.g. controller.horizon=30."
)


def _err(text: str) -> None:
    typer.echo(text, err=True)


def guarded(command):
    """Sort failures by whose fault they are: bad input → exit 2 with file, line and field; a
    plugin's failure → exit 1 naming the component and its distribution; the core's → exit 1.
    No traceback unless ``CHATMPC_DEBUG=1``."""

    @functools.wraps(command)
    def wrapper(*args, **kwargs):
        from chatmpc_core.api.errors import ConfigError, PluginError

        try:
            return command(*args, **kwargs)
        except ConfigError as exc:
            _err("error: invalid input")
            for problem in exc.problems:
                _err(f"  {problem}")
            raise typer.Exit(EXIT_BAD_INPUT) from None
        except typer.Exit:
            raise
        except KeyboardInterrupt:
            _err("interrupted")
            raise typer.Exit(130) from None
        except PluginError as exc:
            if exc.traceback and _debug():
                _err(exc.traceback.rstrip())
            elif exc.__cause__ is not None:
                _traceback(exc.__cause__)
            _err(f"error: a plugin failed: {exc}")
            _err("  (not a problem of your config: report it to the plugin's authors)")
            _debug_hint()
            raise typer.Exit(EXIT_FAILURE) from None
        except Exception as exc:
            _traceback(exc)
            owner = _owner(exc)
            if owner:
                plugin, dist, component = owner
                what = f"{component} from plugin {plugin!r}" if component else f"plugin {plugin!r}"
                _err(f"error: a plugin failed: {what} (from distribution {dist!r}) raised "
                     f"{type(exc).__name__}: {exc}")
                _err("  (not a problem of your config: report it to the plugin's authors)")
            else:
                _err(f"error while running: {type(exc).__name__}: {exc}")
                _err("  (an internal error of chatmpc)")
            _debug_hint()
            raise typer.Exit(EXIT_FAILURE) from None

    return wrapper


@app.callback()
def _options(
    allow_path: Optional[List[Path]] = typer.Option(
        None, "--allow-path", metavar="DIR",
        help="Let configs read files in DIR too (repeatable). By default a config may read only "
        "its own folder tree and the package's configs.",
    ),
):
    """ChatMPC: retune a running model predictive controller by chatting with it."""
    if allow_path:
        from chatmpc_core.config.loading import ALLOW_PATH_ENV

        # In the environment, so that worker processes inherit it.
        old = [p for p in os.environ.get(ALLOW_PATH_ENV, "").split(os.pathsep) if p]
        os.environ[ALLOW_PATH_ENV] = os.pathsep.join([*old, *(str(p.expanduser().resolve()) for p in allow_path)])


def _debug() -> bool:
    return os.environ.get("CHATMPC_DEBUG", "") not in ("", "0")


def _traceback(exc: BaseException) -> None:
    if _debug():
        import traceback

        _err("".join(traceback.format_exception(type(exc), exc, exc.__traceback__)).rstrip())


def _debug_hint() -> None:
    if not _debug():
        _err("(set CHATMPC_DEBUG=1 for the traceback)")


def _owner(exc: BaseException):
    """(plugin, distribution, component) of the innermost plugin code the exception went through."""
    import traceback

    from chatmpc_core.config.registry import owner_of

    frames = [f for f, _ in traceback.walk_tb(exc.__traceback__)]
    for frame in reversed(frames):
        module = frame.f_globals.get("__name__", "")
        if module.startswith("chatmpc_core"):
            continue
        owner = owner_of(module, frame.f_locals.get("self"))
        if owner:
            return owner
    return None


def _report_failures(registry) -> None:
    """Plugins that failed to load, one line each (their tracebacks with CHATMPC_DEBUG=1)."""
    for f in registry.failures:
        _err(f"warning: plugin {f.plugin!r} ({f.distribution}) failed to load: {f.reason}")
        if f.traceback and _debug():
            _err(f.traceback.rstrip())


def _default_out(name: str) -> Path:
    return Path("runs") / f"{name}-{time.strftime('%Y%m%d-%H%M%S')}"
