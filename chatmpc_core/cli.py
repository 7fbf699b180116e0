"""``chatmpc``: run, validate, interpret, chat, replay and compare. Exit codes: 0 ok, 2 bad input, 1 run failure.

Heavy modules are imported inside the commands so that ``chatmpc --help`` answers at once.
"""

from __future__ import annotations

import functools
import json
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
        from chatmpc_core.errors import ConfigError, PluginError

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


def trial_line(t: dict) -> str:
    """One trial's outcome on one line (the record's ``trial_end`` event or summary entry)."""
    dist = ", ".join(f"{k} {v:.2f} m" for k, v in t.get("min_clearance", {}).items())
    return (
        f"trial {t['index']}: {'reached the goal' if t['reached_goal'] else 'did not reach the goal'}"
        f"{', COLLIDED with ' + ', '.join(t['collided_with']) if t['collided'] else ''}"
        f" in {t['steps']} steps; closest to the edge of {dist}; solve {t['solve_time_ms']['median']:.2f} ms median"
        f"{'; ERROR: ' + t['error'] if t.get('error') else ''}"
    )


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
        from chatmpc_core.config import ALLOW_PATH_ENV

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

    from chatmpc_core.registry import owner_of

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


@app.command()
@guarded
def run(
    config: Path = typer.Argument(..., help="Experiment YAML file."),
    out: Optional[Path] = typer.Option(None, "--out", help="Output folder (default runs/NAME-TIME)."),
    overrides: Optional[List[str]] = SetOption,
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
):
    """Run an experiment and write its record."""
    from chatmpc_core.experiment import load_experiment

    exp = load_experiment(config, overrides)
    _execute(exp, out or _default_out(exp.config.name), quiet=quiet)


def _execute(exp, out: Path, quiet: bool, record=None, control=None) -> dict:
    """Run a session with a progress bar and a line per trial; exit 1 if a trial failed.
    ``record``: write into this record (default: a RunRecord in ``out`` naming the config files)."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    from chatmpc_core.runtime import RunListener
    from chatmpc_core.session import run_session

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
    from chatmpc_core.experiment import load_experiment

    exp = load_experiment(config, overrides)
    _report_failures(exp.registry)
    names = ", ".join(f"{s.name}={s.initial:g}" for s in exp.context.parameters)
    typer.echo(f"{config}: valid ({exp.config.name}; θ: {names})")


@app.command()
@guarded
def plugins(as_json: bool = typer.Option(False, "--json", help="Print JSON.")):
    """List every registered component: kind, name, distribution and summary."""
    from chatmpc_core.registry import load_registry

    registry = load_registry()
    clashing = {(e.kind, e.name) for e in registry.all() if e.name in registry.clashes[e.kind]}
    rows = [
        {"kind": e.kind, "name": e.name, "plugin": e.plugin, "distribution": e.distribution,
         "summary": e.summary, **({"clash": True, "use": e.qualified} if (e.kind, e.name) in clashing else {})}
        for e in registry.all()
    ]
    failures = [
        {"plugin": f.plugin, "distribution": f.distribution, "reason": f.reason} for f in registry.failures
    ]
    if as_json:
        typer.echo(json.dumps({"components": rows, "failures": failures}, indent=2, ensure_ascii=False))
    else:
        for row in rows:
            name = row.get("use", row["name"])
            typer.echo(f"{row['kind']:<11} {name:<20} {row['distribution']:<16} {row['summary']}".rstrip())
    for kind, names in registry.clashes.items():
        for name, entries in names.items():
            who = ", ".join(e.distribution for e in entries)
            _err(f"warning: {kind} {name!r} is registered by {who}; configs must choose with "
                 f"type: {name}@DISTRIBUTION")
    _report_failures(registry)


@app.command()
@guarded
def describe(
    component: str = typer.Argument(..., metavar="TYPE", help="A component: NAME, KIND/NAME or NAME@DISTRIBUTION."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
):
    """Show a component's fields (type, default, bounds, description) from its Params model."""
    from chatmpc_core.builder import describe as describe_entry
    from chatmpc_core.errors import ConfigError
    from chatmpc_core.registry import KINDS, load_registry

    registry = load_registry()
    found = registry.find(component)
    if not found:
        kind = component.rpartition("/")[0]
        if kind and kind not in KINDS:
            raise ConfigError(f"{component}: unknown kind {kind!r}; kinds: {', '.join(KINDS)}")
        known = ", ".join(f"{e.kind}/{e.name}" for e in registry.all())
        failed = "".join(f"; plugin {f.plugin!r} failed to load: {f.reason}" for f in registry.failures)
        raise ConfigError(f"{component}: no such component; registered: {known}{failed}")
    if len(found) > 1:
        choices = ", ".join(
            f"{e.kind}/{e.qualified if e.name in registry.clashes[e.kind] else e.name}" for e in found
        )
        raise ConfigError(f"{component} names several components; choose one: {choices}")
    info = describe_entry(found[0])
    if as_json:
        typer.echo(json.dumps(info, indent=2, ensure_ascii=False))
        return
    typer.echo(f"{info['kind']} {info['name']} (distribution {info['distribution']}, plugin {info['plugin']})")
    if info["summary"]:
        typer.echo(f"  {info['summary']}")
    for kind, text in info["requires"].items():
        typer.echo(f"  requires: {kind}: {text}")
    typer.echo("fields:" if info["fields"] else "fields: none")
    symbols = {"gt": ">", "ge": "≥", "lt": "<", "le": "≤", "min_length": "length ≥", "max_length": "length ≤",
               "multiple_of": "multiple of"}
    for f in info["fields"]:
        default = "required" if f["required"] else f"default {json.dumps(f['default'], ensure_ascii=False)}"
        bounds = ", ".join(f"{symbols[k]} {v}" for k, v in f["bounds"].items())
        typer.echo(f"  {f['name']}: {f['type']}; {default}" + (f"; {bounds}" if bounds else ""))
        if f["description"]:
            typer.echo(f"      {f['description']}")


@app.command()
@guarded
def interpret(
    config: Path = typer.Argument(..., help="Experiment YAML file."),
    prompts: Optional[List[str]] = typer.Argument(None, help="Prompts, interpreted in order."),
    file: Optional[Path] = typer.Option(None, "--file", help="A file with one prompt per line."),
    as_json: bool = typer.Option(False, "--json", help="One JSON object per prompt."),
    overrides: Optional[List[str]] = SetOption,
):
    """Run only the interpreter on prompts (θ accumulates across them)."""
    from chatmpc_core.errors import ConfigError
    from chatmpc_core.experiment import load_experiment

    from chatmpc_core.record import strict_json

    items = list(prompts or [])
    if file is not None:
        items += prompt_lines(file)
    if not items:
        raise ConfigError("give at least one prompt, or --file")
    exp = load_experiment(config, overrides)
    for prompt in items:
        if not prompt.strip():
            marker = {name: 0 for name in exp.interpreter.theta}
            out = {"prompt": prompt, "intent": None, "marker": marker, "confidence": 0.0, "understood": False,
                   "command": None, "theta": dict(exp.interpreter.theta), "reply": EMPTY_PROMPT_REPLY}
        else:
            row = exp.interpreter.interpret(prompt).as_dict()
            keys = ("prompt", "intent", "marker", "confidence", "understood", "command")
            out = {**{k: row[k] for k in keys}, "theta": row["theta_after"], "reply": row["reply"]}
            out.update({k: row[k] for k in ("question", "answered_question", "error") if row[k]})
        if as_json:
            typer.echo(strict_json(out, ensure_ascii=False))
        else:
            typer.echo(f"> {prompt}\n  {out['reply']}")


EMPTY_PROMPT_REPLY = "empty prompt; nothing changed"


def prompt_lines(file: Path) -> list[str]:
    """The prompts of a file: exactly one per ``\\n``-ended line (a final ``\\r`` dropped), empty
    lines included; other line breaks (\\v, \\f, U+2028 …) stay inside their prompt."""
    from chatmpc_core.config import read_text

    text = read_text(file)
    lines = text.split("\n")
    if lines and lines[-1] == "":
        lines.pop()  # the newline that ends the last line starts no prompt
    return [line[:-1] if line.endswith("\r") else line for line in lines]


@app.command("eval-intents")
@guarded
def eval_intents(
    config: Path = typer.Argument(..., help="Experiment YAML file (its extractor is evaluated)."),
    dataset: Path = typer.Argument(..., help="Labelled prompts: one 'intent<TAB>prompt' or 'vase=-1,toy=+1<TAB>prompt' per line; 'none' = out of scope."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON."),
    overrides: Optional[List[str]] = SetOption,
):
    """Accuracy, exact markers, wrong signs, confusion, questions, rejection and latency of an extractor."""
    from chatmpc_core.evaluation import evaluate, format_report

    result = evaluate(config, dataset, overrides)
    typer.echo(json.dumps(result, indent=2, ensure_ascii=False) if as_json else format_report(result))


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
    from chatmpc_core.chat import NO_USER, terminal_chat
    from chatmpc_core.experiment import load_experiment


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
    from chatmpc_core.errors import ConfigError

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
    try:
        served.server.run()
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
    from chatmpc_core.replay import prepare

    plan = prepare(record, config, overrides)
    for message in plan.messages:
        _err(message)
    exp = plan.experiment
    _err(f"replaying {plan.prompts} prompt(s) over {plan.trials} trial(s) of {record}")

    target = out or _default_out(f"{exp.config.name}-replay")
    _execute(exp, target, quiet=quiet, record=plan.record_for(target), control=plan.control)


@app.command()
@guarded
def compare(
    records: List[Path] = typer.Argument(..., help="Record folders to put side by side."),
    as_json: bool = typer.Option(False, "--json", help="Print the comparison as JSON."),
    out: Optional[Path] = typer.Option(
        None, "--out", help="Folder for the figures and compare.json (default runs/compare-TIME)."
    ),
    figures: bool = typer.Option(True, "--figures/--no-figures", help="Draw the overlaid figures."),
):
    """Records side by side per trial: θ, goal, collisions, distances, prompts and their understanding."""
    from chatmpc_core.compare import compare as compare_records, draw, format_report
    from chatmpc_core.records import load_record

    loaded = [load_record(r) for r in records]
    result = compare_records(loaded)
    folder = out or _default_out("compare")
    if figures:
        try:
            result["figures"] = [str(p) for p in draw(loaded, folder)]
        except ImportError:
            _err("no figures: matplotlib is not installed (pip install 'chatmpc[all]')")
    if figures or out is not None:
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "compare.json").write_text(json.dumps(result, indent=2, ensure_ascii=False) + "\n",
                                             encoding="utf-8")
    if as_json:
        typer.echo(json.dumps(result, indent=2, ensure_ascii=False))
    else:
        typer.echo(format_report(result))
        if figures or out is not None:
            typer.echo(f"\nwritten to {folder}")


@app.command()
@guarded
def sweep(
    config: Path = typer.Argument(..., help="Sweep YAML file."),
    out: Optional[Path] = typer.Option(
        None, "--out", help="Output folder (default runs/sweeps/NAME); rerun it to resume."
    ),
    executor: str = typer.Option("local", "--executor", help="local (processes) or ray."),
    workers: int = typer.Option(os.cpu_count() or 1, "--workers", min=1, help="Worker processes."),
    address: Optional[str] = typer.Option(
        None, "--address", help="Ray cluster to connect to (default: start a local one)."
    ),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
):
    """Run many simulated users and scenarios; rows go to OUT/results.jsonl, then a summary."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from chatmpc_core.sweep import run_sweep

    console = Console(stderr=True)
    progress = Progress(
        TextColumn("runs"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
        console=console, transient=True, disable=quiet,
    )
    task = progress.add_task("runs", total=None)

    def advance(done: int, total: int) -> None:
        progress.update(task, completed=done, total=total)

    with progress:
        outcome = run_sweep(config, out, executor=executor, workers=workers, address=address, progress=advance)
    if outcome.done_before:
        console.print(f"resumed: {outcome.done_before} of {outcome.total} runs were already done")
    console.print(f"{outcome.ran} runs in {outcome.summary['wall_s']:.1f} s; results: {outcome.out}")
    for g in outcome.summary["groups"]:
        label = " ".join(filter(None, (g["block"], g["cell"])))
        prompts = g["prompts"]["mean"] if g["prompts"] else float("nan")
        extra = ""
        if "exceeded_corrected" in g:
            extra = (f"; bound exceeded: paper {g['exceeded_paper']['fraction']}, "
                     f"corrected {g['exceeded_corrected']['fraction']}")
        if "theorem1" in g:
            t1 = g["theorem1"]
            extra = (f"; envelope exceeded: proof's α {t1['exceeded_paper_alpha']}, "
                     f"corrected α {t1['exceeded_corrected_alpha']}")
        typer.echo(f"{label}: {g['runs']} runs, converged {g['converged']:.1%}, "
                   f"prompts {prompts:.1f} mean{extra}")


def main() -> None:
    try:
        app()
    except KeyboardInterrupt:
        # A second Ctrl-C or SIGTERM while the first is being handled: still exit 130, quietly.
        raise SystemExit(130) from None


if __name__ == "__main__":
    main()
