"""``chatmpc train-intents``: learn a trainable extractor's model of its intents ahead of use."""

from __future__ import annotations

import json
from pathlib import Path
from typing import List, Optional

import typer

from chatmpc_core.cli.base import EXIT_BAD_INPUT, SetOption, _err, app, guarded


@app.command("train-intents")
@guarded
def train_intents(
    config: Path = typer.Argument(..., help="Experiment YAML file (its extractor is trained)."),
    force: bool = typer.Option(False, "--force", help="Train anew even when a model for these intents is kept."),
    as_json: bool = typer.Option(False, "--json", help="Print the account as JSON."),
    overrides: Optional[List[str]] = SetOption,
):
    """Train the config's intent extractor on its intents and labelled prompts (done on first use otherwise)."""
    from chatmpc_core.runtime.experiment import load_experiment

    experiment = load_experiment(config, overrides)  # a trainable extractor learns here if it must
    extractor = experiment.extractor
    if not extractor.trainable:
        _err(f"error: the extractor of {config} ({type(extractor).__name__}) learns no model; "
             "nothing to train (e.g. --set extractor.classifier=aspect for sbert_knn)")
        raise typer.Exit(EXIT_BAD_INPUT)
    account = extractor.train(force=force)
    if as_json:
        typer.echo(json.dumps(account, indent=2, ensure_ascii=False))
        return
    done = {"trained": "trained", "cache": "read from the cache", "shipped": "shipped with the package"}
    typer.echo(f"{config}: model {done.get(account.get('source'), account.get('source'))}"
               + (f", {account['rows']} training prompts" if account.get("rows") is not None else "")
               + (f", trained in {account['training_seconds']:.0f} s" if account.get("training_seconds") else ""))
    if account.get("path"):
        typer.echo(f"  {account['path']}")
