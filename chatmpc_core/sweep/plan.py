"""The plan of a sweep: its file read, validated and expanded into runs (see cells.py)."""

from __future__ import annotations

import copy
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

from pydantic import ValidationError

from chatmpc_core.config import RawConfig, load_raw, merge, problems_from
from chatmpc_core.errors import ConfigError, Problem
from chatmpc_core.sweep.runs import Engine, Run
from chatmpc_core.sweep.schema import SweepHeader


@dataclass
class Sweep:
    name: str
    description: str
    seed: int
    path: Path
    runs: list[Run]
    engines: dict[str, Engine]
    """Run key → engine ('vectorised', 'plugins' or 'closed_loop')."""

    @property
    def base_dir(self) -> Path:
        return self.path.parent


def canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)


def digest(text: str) -> bytes:
    return hashlib.sha256(text.encode()).digest()


class Locator:
    """Places a problem in a block at the line that set it: the block's own or the defaults'."""

    def __init__(self, raw: RawConfig, index: int | None, grid_keys: Iterable[str] = ()) -> None:
        self.raw, self.index, self.grid = raw, index, [tuple(k.split(".")) for k in grid_keys]

    def path(self, loc: tuple) -> tuple:
        for key in self.grid:
            if tuple(loc[: len(key)]) == key:
                return self._prefer(("grid", ".".join(key)))
        return self._prefer(tuple(loc))

    def _prefer(self, loc: tuple) -> tuple:
        if self.index is not None:
            inner = ("blocks", self.index, *loc)
            if any(inner[:n] in self.raw.locations for n in range(3, len(inner) + 1)):
                return inner
        return loc

    def problem(self, loc: tuple, message: str) -> Problem:
        return self.raw.problem(self.path(loc), message)

    def problems(self, exc: ValidationError, prefix: tuple = ()) -> list[Problem]:
        return problems_from(exc, self, prefix)  # type: ignore[arg-type]  # only .problem is used


def set_dotted(data: dict, key: str, value: Any) -> None:
    parts = key.split(".")
    target = data
    for part in parts[:-1]:
        nxt = target.get(part)
        if not isinstance(nxt, dict):
            nxt = target[part] = {}
        target = nxt
    target[parts[-1]] = copy.deepcopy(value)


def short(value: Any) -> str:
    if isinstance(value, dict) and "type" in value:
        rest = ",".join(f"{k}={short(v)}" for k, v in value.items() if k != "type")
        return f"{value['type']}({rest})" if rest else str(value["type"])
    if isinstance(value, dict):
        return "{" + ",".join(f"{k}:{short(v)}" for k, v in value.items()) + "}"
    return json.dumps(value) if not isinstance(value, str) else value


def load_sweep(path: str | Path, registry=None) -> Sweep:
    """Read, validate and expand a sweep file into its runs. Raises ConfigError with locations."""
    from chatmpc_core.registry import load_registry
    from chatmpc_core.sweep.cells import Expander

    raw = load_raw(path)
    path = raw.files[0]
    data = raw.data
    top = {k: data[k] for k in SweepHeader.model_fields if k in data}
    try:
        header = SweepHeader.model_validate(top)
    except ValidationError as exc:
        raise ConfigError(problems_from(exc, raw)) from None
    base = {k: v for k, v in data.items() if k not in SweepHeader.model_fields}
    blocks = header.blocks if header.blocks is not None else [{}]
    if not blocks:
        raise ConfigError(raw.problem(("blocks",), "give at least one block"))
    expander = Expander(header, path, raw, registry or load_registry())
    problems: list[Problem] = []
    names: set[str] = set()
    for index, block in enumerate(blocks):
        where = index if header.blocks is not None else None
        if not isinstance(block, dict):
            problems.append(raw.problem(("blocks", index), "a block must be a mapping"))
            continue
        try:
            expander.block(merge_block(base, block), where)
        except ConfigError as exc:
            problems += exc.problems
            continue
        label = expander.last_name
        if label in names:
            problems.append(raw.problem(("blocks", index, "name"), f"block name {label!r} is used twice"))
        names.add(label)
    if problems:
        raise ConfigError(list(dict.fromkeys(problems)))  # a default's mistake, once
    return Sweep(header.name, header.description, header.seed, path, expander.runs, expander.engines)


def merge_block(base: dict, block: dict) -> dict:
    """A block over the defaults: component blocks merge as in configs, the rest is replaced."""
    out = copy.deepcopy(base)
    for key, value in block.items():
        if key in ("user", "updater", "extractor") and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out
