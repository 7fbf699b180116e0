"""Sweeps: run many simulated users and scenarios, in parallel, resumably, and summarise them.

A sweep file lists *blocks* of runs; each is a set of fixed settings, ``draws`` random draws of
the numeric inputs and a ``grid`` over any setting (dotted keys, e.g. ``user.choose``). Top-level
fields are the defaults of every block. Two kinds of run:

* ``updater_only``: a simulated user and the updater, no plant. With ``extractor: perfect`` the
  updater gets the marker the user means; with an extractor block it gets what the extractor
  understands of the user's sentences.
* ``closed_loop``: an experiment config (plant, controller, extractor) run trial after trial
  with a user who watches it, until the user is satisfied or ``max_trials``.

Every run is keyed by a hash of its inputs; its seed derives from the sweep seed and those
inputs, so a run gives the same row whatever the executor, the worker count or the chunking.
Rows are appended to ``OUT/results.jsonl`` as they finish; a rerun skips the keys already there.

The package: ``schema`` (the file), ``plan`` and ``cells`` (expansion into runs), ``runs``
(typed inputs, tasks, rows), ``components`` (building and capabilities), ``engines``
(vectorised, plugins) and ``rows`` (bounds), ``closed_loop``, ``executors`` (local, joblib, Ray),
``results`` (resume, summary) and ``plots``.
"""

from chatmpc_core.sweep.executors import encoded_task, execute, run_task, tasks_for, watch_parent
from chatmpc_core.sweep.plan import Sweep, canonical, load_sweep, merge_block
from chatmpc_core.sweep.results import RESULTS, SUMMARY, SweepOutcome, read_results, run_sweep, summarise, write_summary
from chatmpc_core.sweep.runs import LoopRow, Run, RunInputs, Task, TrialOutcome, UpdaterRow
from chatmpc_core.sweep.schema import NUMERIC, Block, Draw, SweepHeader

__all__ = [
    "NUMERIC", "RESULTS", "SUMMARY", "Block", "Draw", "LoopRow", "Run", "RunInputs", "Sweep",
    "SweepHeader", "SweepOutcome", "Task", "TrialOutcome", "UpdaterRow", "canonical",
    "encoded_task", "execute", "load_sweep", "merge_block", "read_results", "run_sweep",
    "run_task", "summarise", "tasks_for", "watch_parent", "write_summary",
]
