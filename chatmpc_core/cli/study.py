"""``chatmpc compare`` and ``sweep``: records side by side and many simulated users."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import List, Optional

import typer

from chatmpc_core.cli.base import (
    _default_out, _err, app, guarded,
)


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
    from chatmpc_core.records.compare import compare as compare_records, draw, format_report
    from chatmpc_core.records.loader import load_record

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
