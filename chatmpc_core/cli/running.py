"""``chatmpc run``, ``validate``, ``chat``, ``serve`` and ``replay``: commands that build and run an experiment."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from chatmpc_core.cli.base import (
    EXIT_FAILURE, SetOption, _debug, _default_out, _err, _report_failures, app, guarded,
)
from chatmpc_core.runtime.lines import trial_line


@app.command()
@guarded
def run(
    config: Path = typer.Argument(..., help="Experiment YAML file."),
    out: Optional[Path] = typer.Option(None, "--out", help="Output folder (default runs/NAME-TIME)."),
    overrides: Optional[List[str]] = SetOption,
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
):
    """Run an experiment and write its record."""
    from chatmpc_core.runtime.experiment import load_experiment

    exp = load_experiment(config, overrides)
    _execute(exp, out or _default_out(exp.config.name), quiet=quiet)


def _execute(exp, out: Path, quiet: bool, record=None, control=None) -> dict:
    """Run a session with a progress bar and a line per trial; exit 1 if a trial failed.
    ``record``: write into this record (default: a RunRecord in ``out`` naming the config files)."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    from chatmpc_core.runtime.runner import RunListener
    from chatmpc_core.runtime.session import run_session

    # soft_wrap: one line per trial even when stderr is not a terminal (rich wraps at 80 there)
    console = Console(stderr=True, soft_wrap=True)
    console.print(f"[bold]{exp.config.name}[/]: writing the record to {out}")
    progress = Progress(
        TextColumn("trial {task.fields[trial]}"), BarColumn(), MofNCompleteColumn(),
        console=console, transient=True, disable=quiet,
    )
    task = progress.add_task("steps", total=exp.config.runtime.max_steps, trial=1)

    def advance(trial: int, step: int, total: int) -> None:
        progress.update(task, completed=step, trial=trial)

    class TrialLines(RunListener):
        def on_trial_end(self, t: dict) -> None:
            progress.reset(task, total=exp.config.runtime.max_steps)
            console.print(trial_line(t), highlight=False, markup=False)

    with progress:
        summary = run_session(exp, out, listener=TrialLines(), progress=advance, record=record,
                              control=control)
    console.print(f"record: {out}")
    if summary["errors"]:
        first = summary["errors"][0]
        _err(f"error while running: {len(summary['errors'])} trial(s) ended with an error "
             f"(first: trial {first['trial']}: {first['error']})")
        if first.get("traceback") and _debug():
            _err(first["traceback"].rstrip())
        raise typer.Exit(EXIT_FAILURE)
    return summary


@app.command()
@guarded
def validate(
    config: Path = typer.Argument(..., help="Experiment YAML file."),
    overrides: Optional[List[str]] = SetOption,
):
    """Check a config (and build its components) without running it."""
    from chatmpc_core.runtime.experiment import load_experiment

    exp = load_experiment(config, overrides)
    _report_failures(exp.registry)
    names = ", ".join(f"{s.name}={s.initial:g}" for s in exp.context.parameters)
    typer.echo(f"{config}: valid ({exp.config.name}; θ: {names})")


@app.command()
@guarded
def chat(
    config: Path = typer.Argument(..., help="Experiment YAML file."),
    out: Optional[Path] = typer.Option(None, "--out", help="Output folder (default runs/NAME-TIME)."),
    overrides: Optional[List[str]] = SetOption,
    live: bool = typer.Option(
        False, "--live", help="Run trials in real time and take what you type while they run (driving)."
    ),
):
    """Talk to the controller at the terminal; each reply prints at once. Enter runs the next trial, 'quit' stops."""
    from chatmpc_core.runtime.chat import NO_USER, terminal_chat
    from chatmpc_core.runtime.experiment import load_experiment


    sets = [NO_USER, *(overrides or [])]  # the person is the user: the config's says nothing
    if not any(s.startswith("runtime.trials=") for s in sets):
        sets.append("runtime.trials=1000")
    if live and not any(s.startswith("runtime.realtime=") for s in sets):
        sets.append("runtime.realtime=true")
    exp = load_experiment(config, sets)
    terminal_chat(exp, out or _default_out(exp.config.name), live=live, echo=typer.echo)


@app.command()
@guarded
def serve(
    config: Path = typer.Argument(..., help="Experiment YAML file; sibling configs in its folder can be switched to."),
    host: str = typer.Option("127.0.0.1", "--host", help="Address to bind; any but loopback requires a token."),
    port: int = typer.Option(8765, "--port", min=0, max=65535, help="TCP port."),
    out: Optional[Path] = typer.Option(None, "--out", help="Record folder (default runs/NAME-TIME); a switch adds -2, -3..."),
    overrides: Optional[List[str]] = SetOption,
    token: Optional[str] = typer.Option(None, "--token", help="Access token (default: generated when not on loopback)."),
    open_browser: bool = typer.Option(False, "--open", help="Open the page in the default browser."),
):
    """Run the experiment in real time and serve the live console (a page) on it."""
    from chatmpc_core.api.errors import ConfigError

    try:
        from chatmpc_core import serve as served_mod
        import fastapi, uvicorn, websockets  # noqa: F401
    except ImportError as exc:
        raise ConfigError(f"chatmpc serve needs the web extra ({exc.name} is missing): pip install 'chatmpc[web]'") from None
    if token is not None and len(token) < 8:
        raise ConfigError("--token: use at least 8 characters")
    import socket

    try:
        with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as probe:
            probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            probe.bind((host, port))
    except OSError as exc:
        raise ConfigError(f"--host {host} --port {port}: cannot listen there ({exc.strerror}); "
                          "choose another --port") from None
    served = served_mod.build(config, host=host, port=port, out=out, overrides=overrides, token=token)
    typer.echo(f"{served.manager.hub.scene.get('name')}: live console on {served.url}")
    typer.echo(f"record: {served.records[-1]} (Ctrl-C ends the session and completes the record)")
    if open_browser:
        import webbrowser

        webbrowser.open(served.url)
    from chatmpc_core.runtime.session import sigterm_as_interrupt

    # uvicorn takes SIGINT and SIGTERM while it serves, shuts down, then raises the signal again
    # once its own handlers are gone: here it becomes KeyboardInterrupt, so that the record is
    # completed below and the exit status is 130 for both, as for ``chatmpc run``.
    signalled: list[int] = []
    stop = served.server.handle_exit

    def handle_exit(sig, frame) -> None:
        signalled.append(sig)
        stop(sig, frame)

    # Whether uvicorn raises the signal again after its shutdown differs between its releases:
    # a signal it handled ends the session as Ctrl-C does, either way.
    served.server.handle_exit = handle_exit
    try:
        with sigterm_as_interrupt():
            served.server.run()
        if signalled:
            raise KeyboardInterrupt
    finally:
        served.manager.stop()
        for path in served.records:
            typer.echo(f"record: {path}")


@app.command()
@guarded
def replay(
    record: Path = typer.Argument(..., help="A run's record folder (a run, a chat or a served session)."),
    config: Optional[Path] = typer.Option(
        None, "--config", help="Replay against this config instead of the record's config.yaml."
    ),
    out: Optional[Path] = typer.Option(None, "--out", help="Output folder (default runs/NAME-replay-TIME)."),
    overrides: Optional[List[str]] = SetOption,
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
):
    """Say a record's prompts again, each at the moment it was said, to its setup or another."""
    from chatmpc_core.runtime.replay import prepare

    plan = prepare(record, config, overrides)
    for message in plan.messages:
        _err(message)
    exp = plan.experiment
    _err(f"replaying {plan.prompts} prompt(s) over {plan.trials} trial(s) of {record}")

    target = out or _default_out(f"{exp.config.name}-replay")
    _execute(exp, target, quiet=quiet, record=plan.record_for(target), control=plan.control)
