"""The plan of a sweep: its file read, validated and expanded into runs (see cells.py)."""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path

from pydantic import ValidationError

from chatmpc_core.config.loading import load_raw, merge, problems_from
from chatmpc_core.api.errors import ConfigError, Problem
from chatmpc_core.sweep.runs import Engine, Run
from chatmpc_core.sweep.keys import Locator, canonical, digest, set_dotted, short  # noqa: F401 - the plan's public face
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


def load_sweep(path: str | Path, registry=None) -> Sweep:
    """Read, validate and expand a sweep file into its runs. Raises ConfigError with locations."""
    from chatmpc_core.config.registry import load_registry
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
