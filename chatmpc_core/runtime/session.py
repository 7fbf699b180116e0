"""A session: one experiment run into one record folder, figures included.

:func:`run_session` is what ``chatmpc run``, ``chatmpc chat``, a served console and the tests
call. It writes ``config.yaml`` and ``versions.json`` first, the events and trajectories as the
run goes, the summary at least every second and at each trial's end, then the figures, and only
then the summary with ``complete: true``: a run killed at any moment leaves ``complete: false``.

Called on the main thread, it treats SIGTERM like Ctrl-C for its duration (an ``interrupted``
event, the trajectory flushed, the summary with ``complete: false``), then re-raises the
``KeyboardInterrupt``. A caller that runs a session on another thread handles signals itself
and calls :meth:`RunControl.stop` instead.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from pathlib import Path
from typing import Callable, Iterator

from chatmpc_core.runtime.experiment import Experiment
from chatmpc_core.records.writer import Record, RunRecord
from chatmpc_core.runtime.runner import RunControl, Runner, RunListener


def plugin_distributions(experiment: Experiment) -> dict[str, str]:
    """``kind:name`` → the distribution that registered it, for ``versions.json``."""
    return experiment.distributions()


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM raises KeyboardInterrupt (main thread only; else a no-op)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _interrupted_at_start(out: Path, experiment: Experiment, record: RunRecord | None) -> None:
    """Ctrl-C or SIGTERM while the record was being set up: a folder already made still gets a
    strict-JSON summary (no trials, ``interrupted: true``)."""
    from chatmpc_core.records.writer import RECORD_FORMAT, write_json_atomic

    data = {
        "record_format": RECORD_FORMAT,
        "name": experiment.config.name, "complete": False, "interrupted": True, "seed": experiment.config.seed,
        "parameters": [{"name": s.name, "initial": s.initial, "lower": s.lower, "upper": s.upper}
                       for s in experiment.context.parameters],
        "theta_history": [dict(experiment.interpreter.theta)], "trials": [], "errors": [],
    }
    with contextlib.suppress(Exception):
        if record is not None:
            record.close()
    with contextlib.suppress(Exception):
        if out.is_dir() and not out.is_symlink():
            write_json_atomic(out / "summary.json", data)


def run_session(
    experiment: Experiment,
    out_dir: str | Path | None,
    *,
    control: RunControl | None = None,
    listener: RunListener | None = None,
    progress: Callable[[int, int, int], None] | None = None,
    figures: bool = True,
    record: Record | None = None,
) -> dict:
    """Run ``experiment`` and write its whole record in ``out_dir``; return the summary.

    Figures are drawn when both ``figures`` and the config's ``output.figures`` are true (also
    after an interruption, for the trials so far). ``listener.on_run_end`` gets the final
    summary once the record is complete. ``record``: write into this record instead of a
    :class:`RunRecord` in ``out_dir`` (a sweep's in-memory record; then ``out_dir`` may be
    None, and figures are drawn only where it is given). Without ``record`` the plant is closed
    (``Plant.close``) when the run ends; whoever passes a record may run the experiment again."""
    out = None if out_dir is None else Path(out_dir)
    if record is None and out is None:
        raise ValueError("run_session needs out_dir or a record")
    with sigterm_as_interrupt():
        own = record is None
        try:
            if own:
                # versions.json names the config files: replay resolves relative paths next to them.
                record = RunRecord(out, experiment.raw.data, plugin_distributions(experiment),
                                   {"config_files": [str(f) for f in experiment.raw.files]})
            runner = Runner(experiment, record, control=control, listener=listener, progress=progress)
        except KeyboardInterrupt:
            if out is not None:
                _interrupted_at_start(out, experiment, record if own else None)
            raise
        try:
            summary = runner.run(final=False)
        finally:
            if own:  # the experiment ends with its record: release the simulator (Plant.close)
                with contextlib.suppress(Exception):
                    experiment.plant.close()
            if out is not None and figures and experiment.config.output.figures and runner.trials:
                from chatmpc_core.records.figures import draw_all

                draw_all(out, runner.summary(), runner.trials, experiment.environment,
                         experiment.config.output.invert_y)
        record.summary(summary)
    if listener is not None:
        with contextlib.suppress(Exception):  # the record is complete; a broken view changes nothing
            listener.on_run_end(summary)
    return summary
