"""``chatmpc plugins``, ``describe``, ``interpret`` and ``eval-intents``: the registry and the interpreter alone."""

from __future__ import annotations

import json
from pathlib import Path
from typing import List, Optional

import typer

from chatmpc_core.cli.base import (
    SetOption, _err, _report_failures, app, guarded,
)


@app.command()
@guarded
def plugins(as_json: bool = typer.Option(False, "--json", help="Print JSON.")):
    """List every registered component: kind, name, distribution and summary."""
    from chatmpc_core.config.registry import load_registry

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
    from chatmpc_core.config.builder import describe as describe_entry
    from chatmpc_core.api.errors import ConfigError
    from chatmpc_core.config.registry import KINDS, load_registry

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
    from chatmpc_core.api.errors import ConfigError
    from chatmpc_core.runtime.experiment import load_experiment

    from chatmpc_core.records.writer import strict_json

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
    from chatmpc_core.config.yaml_reading import read_text

    text = read_text(file)
    lines = text.split("\n")
    if lines and lines[-1] == "":
        lines.pop()  # the newline that ends the last line starts no prompt
    return [line[:-1] if line.endswith("\r") else line for line in lines]


@app.command("eval-intents")
@guarded
def eval_intents(
    config: Path = typer.Argument(..., help="Experiment YAML file (its extractor is evaluated)."),
    dataset: Path = typer.Argument(..., help="Labelled prompts: one 'intent<TAB>prompt' or 'vase=-1,toy=+1<TAB>prompt' per line; 'none' = out of scope; or a corpus file (writer, split, label, prompt)."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON."),
    split: Optional[str] = typer.Option(
        None, "--split", help="A corpus file's split(s) to score: train, dev, heldout (or e.g. train,dev)."
    ),
    overrides: Optional[List[str]] = SetOption,
):
    """Accuracy, exact markers, wrong signs, confusion, questions, rejection and latency of an extractor."""
    from chatmpc_core.language.evaluation import format_report
    from chatmpc_core.runtime.scoring import evaluate

    result = evaluate(config, dataset, overrides, split)
    typer.echo(json.dumps(result, indent=2, ensure_ascii=False) if as_json else format_report(result))
