"""The run record, written as the run goes so that an interrupted run keeps what it did.

    OUT/config.yaml        the resolved config (after extends and --set)
    OUT/versions.json      Python, platform, package and plugin versions
    OUT/events.jsonl       one JSON object per event (prompts, markers, θ, replies, fallbacks)
    OUT/trajectories/trial_NN.csv
    OUT/summary.json       rewritten after every trial; ``complete`` is false until the end
    OUT/figures/*.png
"""

from __future__ import annotations

import csv
import json
import os
import platform
import sys
import time
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any, Iterable, Protocol

import yaml

TRACKED_PACKAGES = (
    "chatmpc",
    "numpy",
    "pydantic",
    "pluggy",
    "pyyaml",
    "cvxpy",
    "clarabel",
    "scipy",
    "torch",
    "transformers",
    "sentence-transformers",
    "scikit-learn",
    "matplotlib",
)


def package_versions(extra: Iterable[str] = ()) -> dict[str, str | None]:
    out: dict[str, str | None] = {}
    for name in (*TRACKED_PACKAGES, *extra):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


def _jsonable(value: Any) -> Any:
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, float) and value != value:
        return None
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    return value


def write_json_atomic(path: Path, data: Any) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(_jsonable(data), indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
    os.replace(tmp, path)


class Record(Protocol):
    """What a run writes its record through (RunRecord on disk; a sweep keeps less)."""

    def event(self, kind: str, **data: Any) -> None: ...
    def start_trajectory(self, trial: int, columns: list[str]) -> None: ...
    def row(self, values: list[Any]) -> None: ...
    def end_trajectory(self) -> None: ...
    def summary(self, data: dict) -> None: ...
    def close(self) -> None: ...


class RunRecord:
    def __init__(self, out_dir: Path, config_data: dict, plugins: dict[str, str]) -> None:
        self.dir = Path(out_dir)
        (self.dir / "trajectories").mkdir(parents=True, exist_ok=True)
        self.start = time.time()
        (self.dir / "config.yaml").write_text(
            yaml.safe_dump(_jsonable(config_data), sort_keys=False, allow_unicode=True), encoding="utf-8"
        )
        write_json_atomic(
            self.dir / "versions.json",
            {
                "python": sys.version.split()[0],
                "platform": platform.platform(),
                "packages": package_versions(sorted(set(plugins.values()) - {"chatmpc", "?"})),
                "plugins": plugins,
                "started": time.strftime("%Y-%m-%dT%H:%M:%S%z", time.localtime(self.start)),
            },
        )
        self._events = open(self.dir / "events.jsonl", "w", encoding="utf-8", buffering=1)
        self._trajectory = None
        self._writer = None

    def event(self, kind: str, **data: Any) -> None:
        row = {"t": round(time.time() - self.start, 6), "event": kind, **_jsonable(data)}
        self._events.write(json.dumps(row, ensure_ascii=False) + "\n")

    def start_trajectory(self, trial: int, columns: list[str]) -> None:
        self.end_trajectory()
        self._trajectory = open(
            self.dir / "trajectories" / f"trial_{trial:02d}.csv", "w", newline="", encoding="utf-8"
        )
        self._writer = csv.writer(self._trajectory)
        self._flushed = time.monotonic()
        self._writer.writerow(columns)

    def row(self, values: list[Any]) -> None:
        if self._writer is not None:
            self._writer.writerow(values)
            now = time.monotonic()
            if now - self._flushed >= 1.0:  # a killed run keeps all but its last second of rows
                self._trajectory.flush()
                self._flushed = now

    def end_trajectory(self) -> None:
        if self._trajectory is not None:
            self._trajectory.close()
            self._trajectory = self._writer = None

    def summary(self, data: dict) -> None:
        write_json_atomic(self.dir / "summary.json", data)

    def close(self) -> None:
        self.end_trajectory()
        self._events.close()
