"""Executors: chunks of runs in this process, in local worker processes (joblib/loky) or on
Ray; each worker ends when the process that started the sweep does."""

from __future__ import annotations

import json
import os
import threading
from pathlib import Path
from typing import Any, Iterator

from chatmpc_core.api.errors import ConfigError
from chatmpc_core.sweep.runs import Row, Run, Task

_SIZES = {"vectorised": 2000, "plugins": 50, "closed_loop": 1}
_WATCHED: set[int] = set()


def watch_parent(pid: int | None, interval: float = 0.2) -> None:
    """End this worker process once ``pid`` (the sweep's process) is gone, however it ended.

    A daemon thread checks every ``interval`` seconds that ``pid`` still exists and, for a
    direct child, that it is still this process's parent (a killed parent is reparented away
    before it is reaped). Does nothing in the sweep's own process, or twice."""
    if pid is None or pid == os.getpid() or pid in _WATCHED:
        return
    _WATCHED.add(pid)
    child = os.getppid() == pid

    def alive() -> bool:
        if child:
            return os.getppid() == pid
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True

    def watch() -> None:
        event = threading.Event()
        while alive():
            event.wait(interval)
        os._exit(1)

    threading.Thread(target=watch, name="chatmpc-sweep-parent-watch", daemon=True).start()


def run_task(task: Task) -> list[Row]:
    """Run one chunk of runs and return their rows (in the chunk's order)."""
    from chatmpc_core.sweep.closed_loop import run_closed_loop
    from chatmpc_core.sweep.engines import run_plugins, run_vectorised

    watch_parent(task.parent)
    if task.engine == "vectorised":
        return run_vectorised(task.runs)
    if task.engine == "plugins":
        return run_plugins(task.runs, Path(task.base_dir))
    return [run_closed_loop(run, Path(task.base_dir)) for run in task.runs]


def encoded_task(task: Task) -> list[tuple[str, dict]]:
    """run_task, with each row also as its JSON line: workers encode in parallel, and send back
    rows without the inputs the parent already holds."""
    out = []
    for row in run_task(task):
        data = row.as_dict()
        line = json.dumps(data, allow_nan=False)
        out.append((line, {k: v for k, v in data.items() if k != "inputs"}))
    return out


class _SweepActor:
    """A Ray worker: one process, its caches kept across the chunks it runs."""

    def __init__(self, parent: int | None) -> None:
        watch_parent(parent)

    def run(self, task: Task) -> list[tuple[str, dict]]:
        return encoded_task(task)


def execute(tasks: list[Task], executor: str = "local", workers: int = 1, address: str | None = None) -> Iterator[list[tuple[str, dict]]]:
    """(JSON line, row without inputs) of each task's runs, in the order the tasks finish."""
    if executor == "ray":
        yield from _execute_ray(tasks, workers, address)
    elif workers <= 1:
        for task in tasks:
            yield encoded_task(task)
    else:
        from joblib import Parallel, delayed

        parallel = Parallel(n_jobs=workers, return_as="generator_unordered", batch_size=1)
        results = parallel(delayed(encoded_task)(task) for task in tasks)
        try:
            yield from results
        finally:
            results.close()


def _execute_ray(tasks: list[Task], workers: int, address: str | None) -> Iterator[list[tuple[str, dict]]]:
    try:
        import ray
        from ray.util import ActorPool
    except ImportError:
        raise ConfigError("--executor ray needs Ray: pip install ray") from None
    started = not ray.is_initialized()
    if started:
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if address:
            ray.init(address=address, **kwargs)
        else:
            ray.init(num_cpus=workers, **kwargs)
    actor_cls = ray.remote(num_cpus=1)(_SweepActor)
    # On another machine the driver's pid means nothing: Ray ends a dead driver's actors itself.
    parent = None if address else os.getpid()
    actors = [actor_cls.remote(parent) for _ in range(max(1, workers))]
    try:
        pool = ActorPool(actors)
        yield from pool.map_unordered(lambda actor, task: actor.run.remote(task), tasks)
    finally:
        for actor in actors:
            ray.kill(actor)
        if started:
            ray.shutdown()


def tasks_for(sweep, runs: list[Run], chunk: int | None = None, parent: int | None = None) -> list[Task]:
    """Chunks of runs that share their structure (block, cell, engine)."""
    groups: dict[tuple, list[Run]] = {}
    for run in runs:
        groups.setdefault((run.inputs.block, run.inputs.cell, sweep.engines[run.key]), []).append(run)
    tasks = []
    for (_, _, engine), members in groups.items():
        size = chunk or _SIZES[engine]
        for start in range(0, len(members), size):
            tasks.append(Task(engine, str(sweep.base_dir), members[start : start + size], parent))
    return tasks
