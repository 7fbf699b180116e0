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
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import os
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Literal

import numpy as np
from pydantic import Field, ValidationError, field_validator, model_validator

from chatmpc_core.config import ComponentBlock, RawConfig, load_raw, merge, problems_from
from chatmpc_core.errors import ComponentError, ConfigError, Problem
from chatmpc_core.fields import Bound
from chatmpc_core.interfaces import Context, ParameterSpec, Params, User
from chatmpc_core.simulated import BEHAVIOUR_SALT, batch_marker, has_randomness, uniforms
from chatmpc_core import theory

NUMERIC = ("theta0", "theta_star", "epsilon", "eta0", "gamma")
RESULTS, SUMMARY = "results.jsonl", "summary.json"

# --- the sweep file ----------------------------------------------------------------------------


class Draw(Params):
    """A random value: one of ``uniform``, ``loguniform`` or ``choice``."""

    uniform: tuple[float, float] | None = None
    loguniform: tuple[float, float] | None = None
    choice: list[float] | None = None
    shared: bool = Field(False, description="One draw for every parameter instead of one each.")

    @model_validator(mode="after")
    def _one(self) -> "Draw":
        given = [k for k in ("uniform", "loguniform", "choice") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError("give exactly one of uniform, loguniform, choice")
        low_high = self.uniform or self.loguniform
        if low_high is not None and low_high[0] > low_high[1]:
            raise ValueError(f"low {low_high[0]} is above high {low_high[1]}")
        if self.loguniform is not None and self.loguniform[0] <= 0:
            raise ValueError("loguniform needs positive bounds")
        if self.choice is not None and not self.choice:
            raise ValueError("choice needs at least one value")
        return self

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        if self.uniform is not None:
            return rng.uniform(*self.uniform, size=n)
        if self.loguniform is not None:
            return np.exp(rng.uniform(*np.log(self.loguniform), size=n))
        return np.asarray(self.choice, dtype=float)[rng.integers(len(self.choice), size=n)]


_VALUE_HELP = (
    "expected a number, a draw ({uniform: [low, high]}, {loguniform: [low, high]} or "
    "{choice: [...]}, optionally with shared: true) or a mapping parameter → number or draw"
)


def _value(value: Any, nested: bool = False) -> Any:
    """A number, a Draw, or (at the top) a mapping of them: one clear error otherwise."""
    if value is None and not nested:
        return None
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        try:
            number = float(value)
        except OverflowError:
            number = math.inf
        if not math.isfinite(number):
            raise ValueError(f"must be a finite number, got {value:.6g}")
        return number
    if isinstance(value, Draw):
        return value
    if isinstance(value, dict) and set(value) & {"uniform", "loguniform", "choice", "shared"}:
        try:
            return Draw.model_validate(value)
        except ValidationError as exc:
            err = exc.errors(include_url=False)[0]
            where = ".".join(str(p) for p in err["loc"])
            raise ValueError(f"bad draw: {where + ': ' if where else ''}{err['msg']}") from None
    if isinstance(value, dict) and not nested and value:
        return {str(k): _value(v, nested=True) for k, v in value.items()}
    raise ValueError(_VALUE_HELP)


class ParameterEntry(Params):
    name: str
    initial: float = 0.0
    lower: Bound = -math.inf
    upper: Bound = math.inf


class Block(Params):
    """One set of runs: settings, random draws of the numeric inputs and a grid."""

    name: str = Field("runs", description="Label of the block in results and summary.")
    kind: Literal["updater_only", "closed_loop"] = "updater_only"
    experiment: str | None = Field(
        None, description="Experiment config (closed_loop: required; updater_only: θ's names and bounds)."
    )
    set: list[str] = Field(default_factory=list, description="KEY=VALUE overrides of the experiment.")
    parameters: list[str | ParameterEntry] | None = Field(
        None, description="updater_only: θ's names (or {name, initial, lower, upper})."
    )
    extractor: Any = Field(
        None, description="'perfect' (the marker the user means) or an extractor block; "
        "default: perfect (updater_only), the experiment's (closed_loop)."
    )
    updater: dict[str, Any] | None = Field(
        None, description="Updater block; merged over the default (additive, or the experiment's "
        "updater), so a grid over updater.flip_rule needs no type."
    )
    user: ComponentBlock
    theta0: Any = Field(None, description="θ0: default the parameters' initial values.")
    theta_star: Any = Field(None, description="θ*, for users that hold one.")
    epsilon: Any = Field(None, description="ε: the acceptance region's half-widths.")
    eta0: Any = Field(None, description="η0: default the updater's.")
    gamma: Any = Field(None, description="γ: default the updater's.")
    draws: int = Field(1, ge=1, description="Random draws (runs) per grid cell.")
    grid: dict[str, list[Any]] = Field(default_factory=dict, description="Dotted key → values.")
    max_rounds: int = Field(200, ge=1, description="updater_only: rounds (chances to speak) at most.")
    max_trials: int = Field(10, ge=1, description="closed_loop: trials at most.")
    record_errors: int = Field(20, ge=0, description="Runs per cell that keep ‖θ-θ*‖ per prompt.")
    engine: Literal["auto", "vectorised", "plugins"] = Field(
        "auto", description="updater_only: the vectorised engine (perfect extractor, bundled "
        "users and updaters) or the plugins themselves; auto picks the first that applies."
    )

    @field_validator("extractor", mode="before")
    @classmethod
    def _extractor(cls, value: Any) -> Any:
        if value is None or value == "perfect":
            return value
        if isinstance(value, dict) and isinstance(value.get("type"), str):
            return ComponentBlock.model_validate(value)
        raise ValueError("expected 'perfect' or an extractor block {type: NAME, ...}")

    @field_validator("updater")
    @classmethod
    def _updater_type(cls, value: dict | None) -> dict | None:
        if value is not None and "type" in value and not isinstance(value["type"], str):
            raise ValueError("type must be the name of a registered updater")
        return value

    @field_validator(*NUMERIC, mode="before")
    @classmethod
    def _numeric(cls, value: Any) -> Any:
        return _value(value)

    @model_validator(mode="after")
    def _kind(self) -> "Block":
        if self.kind == "closed_loop" and not self.experiment:
            raise ValueError("closed_loop needs an experiment config")
        if self.kind == "closed_loop" and self.extractor == "perfect":
            raise ValueError("closed_loop runs the language path: give an extractor block, or "
                             "none for the experiment's")
        if self.kind == "updater_only" and not (self.parameters or self.experiment):
            raise ValueError("updater_only needs parameters (θ's names) or an experiment")
        return self


class SweepHeader(Params):
    name: str = "sweep"
    description: str = ""
    seed: int = Field(0, description="Every draw and every run's seed derive from it.")
    blocks: list[dict[str, Any]] | None = None


@dataclass(frozen=True)
class Run:
    key: str
    inputs: dict


@dataclass
class Sweep:
    name: str
    description: str
    seed: int
    path: Path
    runs: list[Run]
    engines: dict[str, str]
    """Run key → engine ('vectorised', 'plugins' or 'closed_loop')."""

    @property
    def base_dir(self) -> Path:
        return self.path.parent


def canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)


def _digest(text: str) -> bytes:
    return hashlib.sha256(text.encode()).digest()


class _Locator:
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


def _set_dotted(data: dict, key: str, value: Any) -> None:
    parts = key.split(".")
    target = data
    for part in parts[:-1]:
        nxt = target.get(part)
        if not isinstance(nxt, dict):
            nxt = target[part] = {}
        target = nxt
    target[parts[-1]] = copy.deepcopy(value)


def _short(value: Any) -> str:
    if isinstance(value, dict) and "type" in value:
        rest = ",".join(f"{k}={_short(v)}" for k, v in value.items() if k != "type")
        return f"{value['type']}({rest})" if rest else str(value["type"])
    if isinstance(value, dict):
        return "{" + ",".join(f"{k}:{_short(v)}" for k, v in value.items()) + "}"
    return json.dumps(value) if not isinstance(value, str) else value


def load_sweep(path: str | Path, registry=None) -> Sweep:
    """Read, validate and expand a sweep file into its runs. Raises ConfigError with locations."""
    from chatmpc_core.registry import load_registry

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
    expander = _Expander(header, path, raw, registry or load_registry())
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


class _Expander:
    """Turns validated blocks into runs, building what is needed once to check it."""

    def __init__(self, header: SweepHeader, path: Path, raw: RawConfig, registry) -> None:
        self.header, self.path, self.raw, self.registry = header, path, raw, registry
        self.runs: list[Run] = []
        self.engines: dict[str, str] = {}
        self.experiments: dict[tuple, Any] = {}
        self.last_name = ""

    def block(self, merged: dict, index: int | None) -> None:
        loc = _Locator(self.raw, index)
        try:
            block = Block.model_validate(merged)
        except ValidationError as exc:
            raise ConfigError(loc.problems(exc)) from None
        self.last_name = block.name
        cell_loc = _Locator(self.raw, index, block.grid)
        fields = set(Block.model_fields) - {"grid"}
        for key in block.grid:
            if key.split(".")[0] not in fields:
                raise ConfigError(cell_loc.problem(tuple(key.split(".")), f"no such field (grid axis {key!r})"))
        axes = list(block.grid.items())
        for cell_index, combo in enumerate(itertools.product(*[values for _, values in axes])):
            cell_data = copy.deepcopy({k: v for k, v in merged.items() if k != "grid"})
            for (key, _), value in zip(axes, combo):
                _set_dotted(cell_data, key, value)
            try:
                cell = Block.model_validate(cell_data)
            except ValidationError as exc:
                raise ConfigError(cell_loc.problems(exc)) from None
            label = ", ".join(f"{k}={_short(v)}" for (k, _), v in zip(axes, combo))
            self.cell(cell, cell_index, label, cell_loc)

    # --- one grid cell ---------------------------------------------------------------------

    def cell(self, cell: Block, cell_index: int, label: str, loc: _Locator) -> None:
        specs, defaults = self.parameters(cell, loc)
        names = [s.name for s in specs]
        rng = np.random.default_rng([self.header.seed, int.from_bytes(_digest(cell.name)[:4], "big"), cell_index])
        user_entry = self.entry("user", cell.user.type, loc)
        user_fields = set(user_entry.cls.Params.model_fields)
        updater_block = self.updater_block(cell, defaults)
        updater_entry = self.entry("updater", updater_block["type"], loc)
        updater_fields = set(updater_entry.cls.Params.model_fields)
        if cell.kind == "updater_only":
            missing = [m for m in ("set_theta", "satisfied") if not hasattr(user_entry.cls, m)]
            if missing:
                raise ConfigError(loc.problem(("user", "type"), (
                    f"user {cell.user.type!r} cannot be run without a plant (it has no "
                    f"{' or '.join(missing)}); use kind: closed_loop")))
        values: dict[str, np.ndarray | None] = {}
        for name in NUMERIC:
            spec_value = getattr(cell, name)
            if spec_value is None:
                spec_value = defaults.get(name)
            if spec_value is None and name == "theta0":
                spec_value = {s.name: s.initial for s in specs}
            if spec_value is None and name in ("eta0", "gamma") and name in updater_fields:
                spec_value = updater_entry.cls.Params.model_fields[name].default
            if spec_value is None:
                if name in ("theta_star", "epsilon") and "theta_star" in user_fields:
                    why = ("the acceptance region" if name == "epsilon" and name in user_fields
                           else "the precision at which a run counts as converged" if name == "epsilon"
                           else "the user's ideal θ")
                    raise ConfigError(loc.problem((name,), f"required by user {cell.user.type!r} ({why})"))
                values[name] = None
                continue
            values[name] = self.draw(spec_value, names, cell.draws, rng, name, loc)
        self.check_values(values, specs, loc)
        extractor = self.extractor_block(cell, defaults, names, loc)
        user_block = {"type": cell.user.type, **cell.user.params()}
        const: dict[str, Any] = {
            "kind": cell.kind, "block": cell.name, "cell": label,
            "user": user_block, "extractor": extractor, "updater": updater_block,
        }
        if cell.kind == "updater_only":
            const["bounds"] = {s.name: [_finite(s.lower), _finite(s.upper)] for s in specs}
            const["max_rounds"] = cell.max_rounds
        else:
            const.update(experiment=cell.experiment, set=list(cell.set), max_trials=cell.max_trials)
        # A run's identity: the cell's settings as canonical JSON, then its draw index and the
        # exact bytes of its numbers (formatting 10^5 runs' floats as text would be the slowest
        # part of a large sweep).
        head = canonical({**const, "parameters": names, "numeric": [k for k, v in values.items() if v is not None]})
        numbers = np.concatenate([v for v in values.values() if v is not None], axis=1).astype(">f8")
        as_lists = {name: (arr.tolist() if arr is not None else None) for name, arr in values.items()}
        for draw in range(cell.draws):
            per = {name: (dict(zip(names, rows[draw])) if rows is not None else {})
                   for name, rows in as_lists.items()}
            if draw == 0:
                user = self.validate_components(cell, specs, user_entry, user_block, updater_entry, updater_block, per, loc)
                engine = self.engine(cell, user, user_entry, updater_entry, extractor, loc)
            identity = b"|".join((str(self.header.seed).encode(), head.encode(), str(draw).encode(), numbers[draw].tobytes()))
            seed = int.from_bytes(hashlib.sha256(b"seed|" + identity).digest()[:8], "big") >> 1
            key = hashlib.sha256(b"run|" + identity).hexdigest()[:20]
            inputs: dict[str, Any] = {**const, "draw": draw, **per, "seed": seed}
            if cell.kind == "updater_only":
                inputs["record_errors"] = draw < cell.record_errors
            self.runs.append(Run(key, inputs))
            self.engines[key] = engine

    def entry(self, kind: str, name: str, loc: _Locator):
        try:
            return self.registry.get(kind, name)
        except KeyError as exc:
            raise ConfigError(loc.problem((kind, "type"), exc.args[0])) from None

    def experiment(self, cell: Block, loc: _Locator):
        from chatmpc_core.experiment import load_experiment

        path = (self.path.parent / cell.experiment).resolve()
        key = (str(path), tuple(cell.set))
        if key not in self.experiments:
            if not path.exists():
                raise ConfigError(loc.problem(("experiment",), f"file not found: {path}"))
            self.experiments[key] = load_experiment(path, list(cell.set), registry=self.registry)
        return self.experiments[key]

    def parameters(self, cell: Block, loc: _Locator) -> tuple[list[ParameterSpec], dict]:
        """θ's specs, and the defaults an experiment gives (its updater's η0 and γ, extractor)."""
        defaults: dict[str, Any] = {}
        if cell.experiment and (cell.kind == "closed_loop" or not cell.parameters):
            exp = self.experiment(cell, loc)
            specs = list(exp.context.parameters)
            updater = dict(exp.raw.data.get("updater") or {"type": exp.config.updater.type})
            defaults["updater"] = {k: v for k, v in updater.items() if k not in ("eta0", "gamma")}
            for name in ("eta0", "gamma"):
                if name in updater:
                    defaults[name] = updater[name]
            defaults["extractor"] = dict(exp.raw.data.get("extractor") or {"type": exp.config.extractor.type})
            return specs, defaults
        specs = []
        for i, p in enumerate(cell.parameters or []):
            entry = ParameterEntry(name=p) if isinstance(p, str) else p
            try:
                specs.append(ParameterSpec(entry.name, entry.initial, entry.lower, entry.upper))
            except ValueError as exc:
                raise ConfigError(loc.problem(("parameters", i), str(exc))) from None
        if len({s.name for s in specs}) != len(specs):
            raise ConfigError(loc.problem(("parameters",), "parameter names must be unique"))
        return specs, defaults

    def updater_block(self, cell: Block, defaults: dict) -> dict:
        block = dict(defaults.get("updater") or {"type": "additive"})
        given = dict(cell.updater or {})
        if given.get("type", block["type"]) != block["type"]:
            block = {}  # another type's options would not fit
        block.update(given)
        for name in ("eta0", "gamma"):
            if name in block:
                defaults.setdefault(name, block.pop(name))
        return block

    def extractor_block(self, cell: Block, defaults: dict, names: list[str], loc: _Locator):
        if cell.extractor == "perfect" or (cell.extractor is None and cell.kind == "updater_only"):
            return "perfect"
        if cell.extractor is None:
            return defaults["extractor"]
        block = {"type": cell.extractor.type, **cell.extractor.params()}
        entry = self.entry("extractor", block["type"], loc)
        context = Context(base_dirs=(self.path.parent,), parameters=tuple(ParameterSpec(n, 0.0) for n in names))
        _construct(entry, block, context, loc, ("extractor",))
        return block

    def draw(self, value, names, n, rng, field, loc) -> np.ndarray:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return np.full((n, len(names)), float(value))
        if isinstance(value, Draw):
            if value.shared:
                return np.repeat(value.sample(rng, n)[:, None], len(names), axis=1)
            return np.stack([value.sample(rng, n) for _ in names], axis=1)
        if isinstance(value, dict):
            unknown, missing = sorted(set(value) - set(names)), sorted(set(names) - set(value))
            if unknown or missing:
                raise ConfigError(loc.problem((field,), f"name each parameter ({', '.join(names)}) once"))
            parsed = {k: _value(v, nested=True) for k, v in value.items()}
            return np.stack(
                [self.draw(parsed[k], [k], n, rng, field, loc)[:, 0] for k in names], axis=1
            )
        raise ConfigError(loc.problem((field,), f"expected a number, a draw or a mapping, got {value!r}"))

    def check_values(self, values: dict, specs: list[ParameterSpec], loc: _Locator) -> None:
        lo = np.array([s.lower for s in specs])
        hi = np.array([s.upper for s in specs])
        checks = {
            "theta0": lambda v: (v >= lo) & (v <= hi), "epsilon": lambda v: v > 0,
            "eta0": lambda v: v > 0, "gamma": lambda v: (v > 0) & (v < 1),
            "theta_star": lambda v: np.isfinite(v),
        }
        what = {"theta0": "within the parameters' bounds", "epsilon": "> 0", "eta0": "> 0",
                "gamma": "in (0, 1)", "theta_star": "finite"}
        for name, ok in checks.items():
            v = values.get(name)
            if v is not None and not ok(v).all():
                raise ConfigError(loc.problem((name,), f"every value must be {what[name]}"))

    def validate_components(self, cell, specs, user_entry, user_block, updater_entry, updater_block, per, loc):
        """Build the user and the updater of a cell's first run, so bad options fail here."""
        specs = tuple(replace(s, initial=per["theta0"][s.name]) for s in specs)
        if cell.kind == "closed_loop":
            exp = self.experiment(cell, loc)
            context = replace(exp.context, parameters=specs, extras={},
                              base_dirs=tuple(dict.fromkeys((self.path.parent, *exp.context.base_dirs))))
        else:
            context = Context(base_dirs=(self.path.parent,), parameters=specs)
        user = _construct(user_entry, {"type": "", **_user_params(user_block, per, user_entry)}, context, loc, ("user",))
        updater = _construct(updater_entry, {"type": "", **_updater_params(updater_block, per, updater_entry)}, context, loc, ("updater",))
        try:
            updater.initial(specs)
        except ComponentError as exc:
            raise ConfigError(loc.problem(("updater", *(exc.field.split(".") if exc.field else ())), str(exc))) from None
        return user

    def engine(self, cell: Block, user, user_entry, updater_entry, extractor, loc: _Locator) -> str:
        if cell.kind == "closed_loop":
            return "closed_loop"
        if extractor == "perfect" and not hasattr(user, "utterances"):
            raise ConfigError(loc.problem(("extractor",), (
                f"a perfect extractor needs the marker the user means; user {cell.user.type!r} "
                "does not say it: give an extractor block")))
        fast = extractor == "perfect" and vectorisable(user_entry.cls, updater_entry.cls)
        if cell.engine == "vectorised" and not fast:
            raise ConfigError(loc.problem(
                ("engine",), "the vectorised engine needs extractor: perfect, a bundled θ user "
                "(gradient_oracle, tolerance) and a sign-step updater (additive, multiplicative)"))
        return "vectorised" if fast and cell.engine != "plugins" else "plugins"


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _block_params(block: dict, per: dict, entry, drawn: tuple[str, ...]) -> dict:
    """A component block's parameters, with the run's drawn values of ``drawn`` filled in
    where the component has such a field."""
    params = {k: v for k, v in block.items() if k != "type"}
    fields = entry.cls.Params.model_fields
    for name in drawn:
        if name in fields and per.get(name):
            params[name] = per[name]
    return params


def _user_params(block: dict, per: dict, entry) -> dict:
    return _block_params(block, per, entry, ("theta_star", "epsilon"))


def _updater_params(block: dict, per: dict, entry) -> dict:
    return _block_params(block, per, entry, ("eta0", "gamma"))


def _construct(entry, block: dict, context: Context, loc: _Locator | None, path: tuple, build: bool = True):
    """Validate ``block`` against the component's Params and build it; errors as located problems."""
    params = {k: v for k, v in block.items() if k != "type"}
    try:
        validated = entry.cls.Params.model_validate(params, context={"context": context})
    except ValidationError as exc:
        if loc is None:
            raise
        raise ConfigError(loc.problems(exc, path)) from None
    if not build:
        return validated
    try:
        return entry.cls(validated, context)
    except ComponentError as exc:
        if loc is None:
            raise
        where = (*path, *exc.field.split(".")) if exc.field else path
        raise ConfigError(loc.problem(where, str(exc))) from None
    except (ValueError, FileNotFoundError, ImportError) as exc:
        if loc is None:
            raise
        raise ConfigError(loc.problem(path, f"{entry.kind} {entry.name!r}: {exc}")) from None


def vectorisable(user_cls, updater_cls) -> bool:
    """Whether the vectorised engine reproduces these classes exactly."""
    from chatmpc_core.updating import LogStepMixin, SignStepUpdater

    # Declared by the class itself: a subclass that changes what the user says must claim the
    # rule again (or not), it does not inherit the claim.
    rule = vars(user_cls).get("batch_rule")
    if rule not in ("gradient_oracle", "tolerance"):
        return False
    if not (isinstance(updater_cls, type) and issubclass(updater_cls, SignStepUpdater)):
        return False
    law = ("forward", "inverse", "step_size", "decayed")
    own = all(getattr(updater_cls, m) is getattr(SignStepUpdater, m) for m in law)
    log = issubclass(updater_cls, LogStepMixin) and all(
        getattr(updater_cls, m) is getattr(LogStepMixin, m) for m in law
    )
    return updater_cls.update is SignStepUpdater.update and (own or log)


# --- running one chunk of runs (in a worker) ----------------------------------------------------

_CACHE: dict[str, Any] = {}


def _registry():
    if "registry" not in _CACHE:
        from chatmpc_core.registry import load_registry

        _CACHE["registry"] = load_registry()
    return _CACHE["registry"]


def run_task(task: dict) -> list[dict]:
    """Run one chunk of runs and return their rows (in the chunk's order)."""
    engine, base_dir = task["engine"], Path(task["base_dir"])
    runs = task["runs"]
    if engine == "vectorised":
        return _run_vectorised(runs)
    if engine == "plugins":
        return _run_plugins(runs, base_dir)
    return [_run_closed_loop(key, inputs, base_dir) for key, inputs in runs]


def _arrays(runs: list[tuple[str, dict]], field: str, names: list[str]) -> np.ndarray:
    return np.array([[inputs[field][n] for n in names] for _, inputs in runs], dtype=float)


def _bounds(runs, names) -> tuple[np.ndarray, np.ndarray]:
    lo = np.array([[-math.inf if i["bounds"][n][0] is None else i["bounds"][n][0] for n in names] for _, i in runs])
    hi = np.array([[math.inf if i["bounds"][n][1] is None else i["bounds"][n][1] for n in names] for _, i in runs])
    return lo, hi


_log = np.frompyfunc(math.log, 1, 1)
_exp = np.frompyfunc(math.exp, 1, 1)
_pow = np.frompyfunc(pow, 2, 1)


def _law(updater_cls):
    """The updater's coordinate, with the plugin's own float operations (math, not numpy),
    so the vectorised engine matches it to the last bit."""
    from chatmpc_core.updating import LogStepMixin

    if issubclass(updater_cls, LogStepMixin):
        return (
            lambda t: _log(t).astype(float),
            lambda y: _exp(y).astype(float),
            lambda eta: _log(eta).astype(float),
            lambda eta, g: _pow(eta, g).astype(float),
            True,
        )
    return (lambda t: t, lambda y: y, lambda eta: eta, lambda eta, g: g * eta, False)


def _run_vectorised(runs: list[tuple[str, dict]]) -> list[dict]:
    first = runs[0][1]
    names = list(first["theta0"])
    registry = _registry()
    user_entry = registry.get("user", first["user"]["type"])
    updater_entry = registry.get("updater", first["updater"]["type"])
    context = Context(parameters=tuple(ParameterSpec(n, 0.0) for n in names))
    per0 = {k: first[k] for k in NUMERIC}
    uparams = _construct(user_entry, _user_params(first["user"], per0, user_entry), context, None, (), build=False)
    rule_params = _construct(updater_entry, _updater_params(first["updater"], per0, updater_entry), context, None, (), build=False)
    rule, choose, previous = user_entry.cls.batch_rule, uparams.choose, rule_params.flip_rule == "previous"
    forward, inverse, step, decay, _ = _law(updater_entry.cls)

    n, q, rounds_max = len(runs), len(names), int(first["max_rounds"])
    theta = _arrays(runs, "theta0", names)
    star = _arrays(runs, "theta_star", names)
    eps = _arrays(runs, "epsilon", names)
    eta = _arrays(runs, "eta0", names)
    gamma = _arrays(runs, "gamma", names)
    lo, hi = _bounds(runs, names)
    p_missing = np.full(n, uparams.p_missing)
    p_wrong = np.full(n, uparams.p_wrong)
    noisy = has_randomness(choose, uparams.p_missing, uparams.p_wrong)
    rngs = [Context(seed=i["seed"]).rng(BEHAVIOUR_SALT) for _, i in runs] if noisy else []

    last_sign = np.zeros((n, q), dtype=np.int64)
    last_index = np.full(n, -1)
    prompts = np.zeros(n, dtype=np.int64)
    sentences = np.zeros(n, dtype=np.int64)
    rounds = np.zeros(n, dtype=np.int64)
    flips = np.zeros((n, q), dtype=np.int64)
    entered = np.full(n, -1)
    track = rule == "gradient_oracle"
    path = np.full((n, rounds_max + 1, q), np.nan) if track else None
    if track:
        path[:, 0] = theta
    block = 64
    draws = np.zeros((n, block, 3))
    certain = np.tile([1.0, 1.0, 0.0], (n, 1))
    live = np.arange(n)  # runs still going; finished ones cost nothing from then on
    for r in range(rounds_max + 1):
        err = theta[live] - star[live]
        inside = np.abs(err) <= eps[live]
        new = live[inside.all(axis=1) & (entered[live] < 0)]
        entered[new] = prompts[new]
        wants = -np.sign(err).astype(np.int64)
        if rule == "tolerance":
            wants[inside] = 0
        going = wants.any(axis=1)
        live, wants = live[going], wants[going]
        if r == rounds_max or not len(live):
            break
        if noisy and r % block == 0:
            draws = uniforms(rngs, block)
        u = draws[live, r % block] if noisy else certain[: len(live)]
        rounds[live] += 1
        markers, last_index[live] = batch_marker(
            wants, choose, u, p_missing[live], p_wrong[live], last_index[live]
        )
        spoke = markers.any(axis=1)
        idx, s = live[spoke], markers[spoke]
        if not len(idx):
            continue
        flip = s * last_sign[idx] == -1
        e = eta[idx]
        if flip.any():
            e[flip] = decay(e[flip], gamma[idx][flip])
        eta[idx] = e
        moved = s != 0
        t = theta[idx]
        y = forward(t[moved]) + s[moved] * step(e[moved])
        t[moved] = np.minimum(np.maximum(inverse(y), lo[idx][moved]), hi[idx][moved])
        theta[idx] = t
        last_sign[idx] = s if previous else np.where(moved, s, last_sign[idx])
        flips[idx] += flip
        prompts[idx] += 1
        sentences[idx] += moved.sum(axis=1)
        if track:
            path[idx, prompts[idx]] = t
    return _theory_rows(
        runs, names, updater_entry.cls, rule, choose, theta, prompts, sentences, rounds, entered,
        flips, np.zeros(n, dtype=np.int64), path,
    )


def _run_plugins(runs: list[tuple[str, dict]], base_dir: Path) -> list[dict]:
    from chatmpc_core.interpreter import Interpreter

    registry = _registry()
    first = runs[0][1]
    names = list(first["theta0"])
    n, q, rounds_max = len(runs), len(names), int(first["max_rounds"])
    user_entry = registry.get("user", first["user"]["type"])
    updater_entry = registry.get("updater", first["updater"]["type"])
    rule = getattr(user_entry.cls, "batch_rule", None)
    out = {k: np.zeros(n, dtype=np.int64) for k in ("prompts", "sentences", "rounds", "misunderstood")}
    entered = np.full(n, -1)
    theta_final = np.zeros((n, q))
    flips = np.zeros((n, q), dtype=np.int64)
    path = np.full((n, rounds_max + 1, q), np.nan) if rule == "gradient_oracle" else None
    choose = None
    for j, (_, inputs) in enumerate(runs):
        lo, hi = _bounds([(None, inputs)], names)
        specs = tuple(ParameterSpec(nm, inputs["theta0"][nm], lo[0, i], hi[0, i]) for i, nm in enumerate(names))
        context = Context(seed=inputs["seed"], base_dirs=(base_dir,), parameters=specs)
        per = {k: inputs[k] for k in NUMERIC}
        user = _construct(user_entry, {"type": "", **_user_params(inputs["user"], per, user_entry)}, context, None, ())
        updater = _construct(updater_entry, {"type": "", **_updater_params(inputs["updater"], per, updater_entry)}, context, None, ())
        choose = getattr(user.params, "choose", None)
        extractor = None if inputs["extractor"] == "perfect" else _extractor(inputs["extractor"], specs, base_dir)
        interpreter = Interpreter(extractor, updater, specs) if extractor else None
        state = interpreter.state if interpreter else updater.initial(specs)
        star, eps = inputs["theta_star"], inputs["epsilon"]

        def apply(marker: dict) -> None:
            nonlocal state
            for i, nm in enumerate(names):
                flips[j, i] += marker.get(nm, 0) * state.last_sign[nm] == -1
            state = updater.update(state, marker)

        if path is not None:
            path[j, 0] = [state.theta[nm] for nm in names]
        for r in range(rounds_max + 1):
            theta = state.theta
            user.set_theta(theta)
            if star and eps:
                inside = all(abs(theta[nm] - star[nm]) <= eps[nm] for nm in names)
            else:
                inside = user.satisfied()
            if entered[j] < 0 and inside:
                entered[j] = out["prompts"][j]
            if user.satisfied() or r == rounds_max:
                break
            out["rounds"][j] += 1
            texts = user.before_trial(r + 1)
            if getattr(user, "meant", True) is None or not texts:
                continue
            if interpreter is None:
                apply(user.meant)
            else:
                meant = getattr(user, "utterances", [(t, None) for t in texts])
                for text, want in meant:
                    before = interpreter.state
                    result = interpreter.interpret(text)
                    if want is not None and result.marker != {nm: want.get(nm, 0) for nm in names}:
                        out["misunderstood"][j] += 1
                    if interpreter.state is not before:
                        for i, nm in enumerate(names):
                            flips[j, i] += result.marker.get(nm, 0) * before.last_sign[nm] == -1
                state = interpreter.state
            out["prompts"][j] += 1
            out["sentences"][j] += len(texts)
            if path is not None:
                path[j, out["prompts"][j]] = [state.theta[nm] for nm in names]
        theta_final[j] = [state.theta[nm] for nm in names]
    return _theory_rows(
        runs, names, updater_entry.cls, rule, choose, theta_final, out["prompts"], out["sentences"],
        out["rounds"], entered, flips, out["misunderstood"], path,
    )


def _extractor(block: dict, specs, base_dir: Path):
    key = canonical([block, [s.name for s in specs], str(base_dir)])
    cache = _CACHE.setdefault("extractors", {})
    if key not in cache:
        entry = _registry().get("extractor", block["type"])
        cache[key] = _construct(entry, block, Context(base_dirs=(base_dir,), parameters=tuple(specs)), None, ())
    return cache[key]


def _coordinate(updater_cls):
    """θ → the update law's coordinate (log θ for the multiplicative law), with numpy."""
    if not _law(updater_cls)[-1]:
        return lambda x: x, False

    def log(x):
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.log(x)

    return log, True


def _theorem2_bounds(runs, names, updater_cls, choose) -> dict[str, np.ndarray]:
    """Theorem 2's bounds for tolerance users, in the law's coordinate (a row each)."""
    fwd, log = _coordinate(updater_cls)
    theta0, star = _arrays(runs, "theta0", names), _arrays(runs, "theta_star", names)
    eta0, gamma, eps = _arrays(runs, "eta0", names), _arrays(runs, "gamma", names), _arrays(runs, "epsilon", names)
    step0 = np.log(eta0) if log else eta0
    # Multiplicatively the interval is [log(θ*-ε), log(θ*+ε)], unbounded below if θ* ≤ ε.
    low = np.where(star - eps > 0, fwd(np.where(star - eps > 0, star - eps, 1.0)), -np.inf)
    width = fwd(star + eps) - low if log else 2 * eps
    return {
        "bound_paper": theory.paper_bound(step0, width, gamma),
        "bound_paper_base_gamma": theory.paper_bound_base_gamma(step0, width, gamma),
        "bound_corrected": theory.corrected_bound(fwd(theta0) - fwd(star), step0, width, gamma, choose != "all"),
    }


def _bound_values(bounds: dict[str, np.ndarray], j: int) -> dict[str, int | None]:
    return {name: (int(v[j]) if np.isfinite(v[j]) else None) for name, v in bounds.items()}


def _theory_rows(runs, names, updater_cls, rule, choose, theta, prompts, sentences, rounds, entered,
                 flips, misunderstood, path) -> list[dict]:
    """Rows of updater-only runs, with the bounds of Theorems 1 and 2 in the law's coordinate."""
    fwd, log = _coordinate(updater_cls)
    theta0 = _arrays(runs, "theta0", names)
    star = _arrays(runs, "theta_star", names)
    eta0 = _arrays(runs, "eta0", names)
    gamma = _arrays(runs, "gamma", names)
    step0 = np.log(eta0) if log else eta0
    error0 = fwd(theta0) - fwd(star)
    converged = entered >= 0
    bounds = _theorem2_bounds(runs, names, updater_cls, choose) if rule == "tolerance" else {}
    check = None
    if path is not None:
        errors = fwd(path) - fwd(star)[:, None, :]
        scale = np.maximum(np.abs(fwd(star)).max(axis=1), np.abs(fwd(theta0)).max(axis=1))
        check = theory.check_envelope(errors, error0, step0, gamma, 1e-12 * (1 + scale))
        norms = np.sqrt((errors**2).sum(axis=-1))
    rows = []
    for j, (key, inputs) in enumerate(runs):
        row = {
            "key": key,
            "inputs": inputs,
            "prompts": int(entered[j] if converged[j] else prompts[j]),
            "prompts_total": int(prompts[j]),
            "sentences": int(sentences[j]),
            "rounds": int(rounds[j]),
            "converged": bool(converged[j]),
            "theta_final": {nm: float(theta[j, i]) for i, nm in enumerate(names)},
            "flips": {nm: int(flips[j, i]) for i, nm in enumerate(names)},
            "misunderstood": int(misunderstood[j]),
            "bound_paper": None, "bound_paper_base_gamma": None, "bound_corrected": None,
            "envelope": None,
        }
        if bounds:
            row.update(_bound_values(bounds, j))
        if check is not None:
            row["envelope"] = {k: (bool(v[j]) if v.dtype == bool else float(v[j])) for k, v in check.items()}
            if inputs.get("record_errors"):
                row["errors"] = [float(x) for x in norms[j, : prompts[j] + 1]]
        rows.append(row)
    return rows


# --- closed loop ---------------------------------------------------------------------------------


class _NullRecord:
    """A run record that keeps only what a sweep row needs: the interpretations."""

    def __init__(self) -> None:
        self.markers: list[dict] = []

    def event(self, kind: str, **data: Any) -> None:
        if kind == "interpretation":
            self.markers.append(data.get("marker") or {})

    def start_trajectory(self, *a, **k) -> None: ...
    def row(self, *a, **k) -> None: ...
    def end_trajectory(self) -> None: ...
    def summary(self, data: dict) -> None: ...
    def close(self) -> None: ...


class _TellsTheta(User):
    """Tells a user θ before it speaks between trials (for users that reason about θ)."""

    def __init__(self, inner: User, interpreter) -> None:
        self.inner, self.interpreter = inner, interpreter
        self.params, self.context = inner.params, inner.context

    def before_trial(self, trial: int) -> list[str]:
        if hasattr(self.inner, "set_theta"):
            self.inner.set_theta(self.interpreter.theta)
        return self.inner.before_trial(trial)

    def observe(self, observation):
        return self.inner.observe(observation)

    def wants_more(self, trial: int) -> bool:
        return self.inner.wants_more(trial)

    def tell(self, reply: str) -> None:
        self.inner.tell(reply)


def _experiment(path: Path, overrides: list[str]):
    """The experiment built once per worker process and reused by every run in it."""
    from chatmpc_core.experiment import load_experiment

    cache = _CACHE.setdefault("experiments", {})
    key = (str(path), tuple(overrides))
    if key not in cache:
        exp = load_experiment(path, list(overrides), registry=_registry())
        # One identical first solve in every worker: a controller that keeps solver state from
        # its first problem (cbf_mpc's persistent Clarabel solver keeps that problem's scaling)
        # then gives each run the same numbers whichever runs its worker did before.
        x = exp.plant.reset()
        exp.controller.reset(x)
        exp.controller.set_theta(exp.interpreter.theta, x)
        exp.controller.act(x)
        cache[key] = exp
    return cache[key]


def _run_closed_loop(key: str, inputs: dict, base_dir: Path) -> dict:
    from chatmpc_core.interpreter import Interpreter
    from chatmpc_core.runtime import Runner

    registry = _registry()
    path = (base_dir / inputs["experiment"]).resolve()
    exp = _experiment(path, inputs["set"])
    specs = tuple(replace(s, initial=inputs["theta0"][s.name]) for s in exp.context.parameters)
    context = replace(
        exp.context, seed=inputs["seed"], parameters=specs, extras={},
        base_dirs=tuple(dict.fromkeys((base_dir, *exp.context.base_dirs))),
    )
    per = {k: inputs[k] for k in NUMERIC}
    user_entry = registry.get("user", inputs["user"]["type"])
    updater_entry = registry.get("updater", inputs["updater"]["type"])
    user = _construct(user_entry, {"type": "", **_user_params(inputs["user"], per, user_entry)}, context, None, ())
    updater = _construct(updater_entry, {"type": "", **_updater_params(inputs["updater"], per, updater_entry)}, context, None, ())
    own = dict(exp.raw.data.get("extractor") or {"type": exp.config.extractor.type})
    extractor = exp.extractor if inputs["extractor"] == own else _extractor(inputs["extractor"], specs, base_dir)
    interpreter = Interpreter(extractor, updater, specs)
    runtime = exp.config.runtime.model_copy(update={"trials": inputs["max_trials"], "reset_theta_each_trial": False})
    config = exp.config.model_copy(update={"runtime": runtime})
    run_exp = replace(
        exp, config=config, context=context, extractor=extractor, updater=updater,
        user=_TellsTheta(user, interpreter), interpreter=interpreter,
    )
    record = _NullRecord()
    summary = Runner(run_exp, record).run()
    trials = summary["trials"]
    meant = [m for _, m in getattr(user, "log", [])]
    misunderstood = 0
    if hasattr(user, "log"):
        names = [s.name for s in specs]
        misunderstood = sum(
            got != {nm: want.get(nm, 0) for nm in names} for got, want in zip(record.markers, meant)
        )
    satisfied = user.satisfied() if hasattr(user, "satisfied") else None
    bounds = {"bound_paper": None, "bound_corrected": None}
    if vars(type(user)).get("batch_rule") == "tolerance":  # it decides from θ alone: Theorem 2 holds
        names = [s.name for s in specs]
        bounds = _bound_values(_theorem2_bounds([(key, inputs)], names, updater_entry.cls, user.params.choose), 0)
    return {
        "key": key,
        "inputs": inputs,
        "prompts": int(getattr(user, "prompts", sum(len(t["prompts"]) + len(t["prompts_during"]) for t in trials))),
        "sentences": sum(len(t["prompts"]) + len(t["prompts_during"]) for t in trials),
        "trials": len(trials),
        "converged": satisfied,
        "theta_final": dict(interpreter.theta),
        "misunderstood": int(misunderstood),
        "collided": any(t["collided"] for t in trials),
        "per_trial": [
            {
                "theta": t["theta"], "min_distance": t["min_distance"], "collided": t["collided"],
                "reached_goal": t["reached_goal"], "steps": t["steps"], "fallbacks": t["fallbacks"],
            }
            for t in trials
        ],
        **bounds,
    }


# --- executors ---------------------------------------------------------------------------------


def encoded_task(task: dict) -> list[tuple[str, dict]]:
    """run_task, with each row also as its JSON line: workers encode in parallel, and send back
    rows without the inputs the parent already holds."""
    out = []
    for row in run_task(task):
        line = json.dumps(row, allow_nan=False)
        out.append((line, {k: v for k, v in row.items() if k != "inputs"}))
    return out


class _SweepActor:
    """A Ray worker: one process, its caches kept across the chunks it runs."""

    def run(self, task: dict) -> list[tuple[str, dict]]:
        return encoded_task(task)


def execute(tasks: list[dict], executor: str = "local", workers: int = 1, address: str | None = None) -> Iterator[list[tuple[str, dict]]]:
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
            close = getattr(results, "close", None)
            if close:
                close()


def _execute_ray(tasks: list[dict], workers: int, address: str | None) -> Iterator[list[dict]]:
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
    actors = [actor_cls.remote() for _ in range(max(1, workers))]
    try:
        pool = ActorPool(actors)
        yield from pool.map_unordered(lambda actor, task: actor.run.remote(task), tasks)
    finally:
        for actor in actors:
            ray.kill(actor)
        if started:
            ray.shutdown()


def tasks_for(sweep: Sweep, runs: list[Run], chunk: int | None = None) -> list[dict]:
    """Chunks of runs that share their structure (block, cell, engine)."""
    sizes = {"vectorised": 2000, "plugins": 50, "closed_loop": 1}
    groups: dict[tuple, list[Run]] = {}
    for run in runs:
        groups.setdefault((run.inputs["block"], run.inputs["cell"], sweep.engines[run.key]), []).append(run)
    tasks = []
    for (_, _, engine), members in groups.items():
        size = chunk or sizes[engine]
        for start in range(0, len(members), size):
            part = members[start : start + size]
            tasks.append({"engine": engine, "base_dir": str(sweep.base_dir),
                          "runs": [(r.key, r.inputs) for r in part]})
    return tasks


# --- results, resume, summary --------------------------------------------------------------------


def read_results(path: Path) -> dict[str, dict]:
    """Rows by key; a torn last line (an interrupted write) is cut off the file."""
    if not path.exists():
        return {}
    data = path.read_bytes()
    rows: dict[str, dict] = {}
    good = 0
    offset = 0
    for line in data.splitlines(keepends=True):
        offset += len(line)
        try:
            row = json.loads(line) if line.endswith(b"\n") else None
        except json.JSONDecodeError:
            row = None
        if not isinstance(row, dict) or "key" not in row:
            break
        rows.setdefault(row["key"], row)
        good = offset
    if good < len(data):
        with open(path, "r+b") as f:
            f.truncate(good)
    return rows


@dataclass
class SweepOutcome:
    out: Path
    total: int
    done_before: int
    ran: int
    summary: dict
    rows: list[dict] = field(default_factory=list)


def run_sweep(
    path: str | Path,
    out: str | Path | None = None,
    executor: str = "local",
    workers: int = 1,
    address: str | None = None,
    stop_after: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    plots: bool = True,
    chunk: int | None = None,
) -> SweepOutcome:
    """Run the runs of a sweep not yet in ``OUT/results.jsonl``, then summarise all of them.

    ``stop_after``: stop once that many new rows are written (an interruption, for tests)."""
    if executor not in ("local", "ray"):
        raise ConfigError(f"unknown executor {executor!r}; use local or ray")
    if address and executor != "ray":
        raise ConfigError("--address is for --executor ray")
    sweep = load_sweep(path)
    out = Path(out) if out is not None else Path("runs") / "sweeps" / sweep.name
    out.mkdir(parents=True, exist_ok=True)
    results_path = out / RESULTS
    done = read_results(results_path)
    wanted = {r.key for r in sweep.runs}
    todo = [r for r in sweep.runs if r.key not in done]
    inputs = {r.key: r.inputs for r in todo}
    done_before = len(wanted & set(done))
    total = len(sweep.runs)
    ran = 0
    start = time.perf_counter()
    if todo:
        tasks = tasks_for(sweep, todo, chunk)
        with open(results_path, "a", encoding="utf-8") as f:
            stream = execute(tasks, executor, workers, address)
            try:
                for rows in stream:
                    if stop_after is not None:
                        rows = rows[: max(0, stop_after - ran)]
                    f.write("".join(line + "\n" for line, _ in rows))
                    f.flush()
                    for _, row in rows:
                        row["inputs"] = inputs[row["key"]]
                        done[row["key"]] = row
                    ran += len(rows)
                    if progress:
                        progress(done_before + ran, total)
                    if stop_after is not None and ran >= stop_after:
                        break
            finally:
                close = getattr(stream, "close", None)
                if close:
                    close()
    rows = [done[r.key] for r in sweep.runs if r.key in done]
    summary = summarise(sweep, rows)
    summary["wall_s"] = round(time.perf_counter() - start, 3)
    summary["executor"] = {"kind": executor, "workers": workers, "address": address}
    if plots and rows:
        summary["figures"] = plot_summary(rows, out)
    write_summary(out / SUMMARY, summary)
    return SweepOutcome(out, total, done_before, ran, summary, rows)


def write_summary(path: Path, summary: dict) -> None:
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def _stats(values: list[float]) -> dict | None:
    if not values:
        return None
    a = np.asarray(values, dtype=float)
    return {"mean": round(float(a.mean()), 3), "median": float(np.median(a)),
            "p90": float(np.percentile(a, 90)), "max": float(a.max())}


def _exceeded(row: dict, bound: str) -> bool | None:
    """Whether the prompts needed exceed a bound; None when a capped run leaves it open."""
    b = row.get(bound)
    if b is None:
        return None
    if row["converged"]:
        return row["prompts"] > b
    return True if row["prompts_total"] >= b else None


def summarise(sweep: Sweep, rows: list[dict]) -> dict:
    """Per block and grid cell: convergence, prompts, and how often each bound is exceeded."""
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        groups.setdefault((row["inputs"]["block"], row["inputs"]["cell"]), []).append(row)
    out = []
    for (block, cell), members in groups.items():
        first = members[0]["inputs"]
        g: dict[str, Any] = {
            "block": block, "cell": cell, "kind": first["kind"], "runs": len(members),
            "user": first["user"], "updater": first["updater"],
            "extractor": first["extractor"] if first["extractor"] == "perfect" else first["extractor"].get("type"),
            "converged": round(sum(bool(r["converged"]) for r in members) / len(members), 6),
            "never_converged": sum(not r["converged"] for r in members),
            "prompts": _stats([r["prompts"] for r in members if r["converged"]]),
            "misunderstood": sum(r["misunderstood"] for r in members),
            "sentences": sum(r["sentences"] for r in members),
        }
        if any(r.get("bound_corrected") is not None for r in members):
            for bound in ("bound_paper_base_gamma", "bound_paper", "bound_corrected"):
                flags = [_exceeded(r, bound) for r in members]
                known = [f for f in flags if f is not None]
                g[f"exceeded_{bound[6:]}"] = {
                    "fraction": round(sum(known) / len(known), 6) if known else None,
                    "count": int(sum(known)), "undetermined": len(flags) - len(known),
                }
            ratios = [r["prompts"] / r["bound_corrected"] for r in members if r["converged"] and r["bound_corrected"]]
            g["prompts_over_corrected_bound"] = _stats(ratios)
        envelopes = [r["envelope"] for r in members if r.get("envelope")]
        if envelopes:
            g["theorem1"] = {
                "exceeded_paper_alpha": round(sum(e["exceeded_paper"] for e in envelopes) / len(envelopes), 6),
                "exceeded_corrected_alpha": round(sum(e["exceeded_corrected"] for e in envelopes) / len(envelopes), 6),
                "fit_over_corrected_alpha": _stats([e["alpha_fit"] / e["alpha_corrected"] for e in envelopes if e["alpha_corrected"] > 0]),
                "fit_over_paper_alpha": _stats([e["alpha_fit"] / e["alpha_paper"] for e in envelopes if e["alpha_paper"] > 0]),
            }
        if first["kind"] == "closed_loop":
            g["trials"] = _stats([r["trials"] for r in members])
            g["collided"] = sum(r["collided"] for r in members)
        out.append(g)
    return {
        "name": sweep.name, "description": sweep.description, "seed": sweep.seed,
        "runs": len(sweep.runs), "rows": len(rows), "missing": len(sweep.runs) - len(rows), "groups": out,
    }


def _label(cell: tuple[str, str], width: int = 30) -> str:
    """A block and its grid values, without the axis names, wrapped for a plot."""
    import re
    import textwrap

    values = re.sub(r"(^|, )[\w.]+=", r"\1", cell[1])
    return "\n".join(textwrap.wrap(" ".join(filter(None, (cell[0], values))), width))


def plot_summary(rows: list[dict], out: Path) -> list[str]:
    """Prompts against the bounds, the Theorem 1 envelope, the closed loop: PNGs in ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    tol = [r for r in rows if r.get("bound_corrected") is not None and r.get("bound_paper") is not None
           and r["converged"]]
    if tol:
        by_cell: dict[tuple, list[dict]] = {}
        for r in tol:
            by_cell.setdefault((r["inputs"]["block"], r["inputs"]["cell"]), []).append(r)
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
        for ax, bound, title in ((axes[0], "bound_paper", "Theorem 2 as printed (log base 1/γ)"),
                                 (axes[1], "bound_corrected", "corrected: approach D, Σ for one-hot")):
            top = 1
            for cell, sel in by_cell.items():
                sel = sel[:3000]  # enough to see the cloud; the summary counts every run
                xy = np.array([(r[bound], r["prompts"]) for r in sel], dtype=float)
                top = max(top, xy.max())
                ax.scatter(xy[:, 0], xy[:, 1], s=3, alpha=0.3, label=_label(cell, 60))
            ax.plot([0, top], [0, top], "k--", lw=1, label="prompts = bound")
            ax.set_xlabel("bound (prompts)")
            ax.set_ylabel("prompts to converge")
            ax.set_title(title)
        axes[1].legend(fontsize=6, markerscale=3)
        fig.tight_layout()
        fig.savefig(out / "prompts_vs_bounds.png", dpi=120)
        plt.close(fig)
        files.append("prompts_vs_bounds.png")
    traced = [r for r in rows if r.get("errors") and r.get("envelope")]
    if traced:
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
        ax = axes[0]
        for i, r in enumerate(traced[:6]):
            gamma = np.array(list(r["inputs"]["gamma"].values()))
            tau = np.arange(len(r["errors"]))
            env = r["envelope"]["alpha_corrected"] * theory.rate(gamma).max() ** tau
            line, = ax.semilogy(tau, np.maximum(r["errors"], 1e-300), lw=1.2)
            ax.semilogy(tau, env, "--", color=line.get_color(), lw=0.8)
            ax.semilogy(tau, r["envelope"]["alpha_paper"] * theory.rate(gamma).max() ** tau, ":",
                        color=line.get_color(), lw=0.8)
        ax.set_ylim(1e-12, 10 * max(max(r["errors"]) for r in traced[:6]))
        ax.set_xlabel("prompt τ")
        ax.set_ylabel("‖θ(τ) − θ*‖")
        ax.set_title("gradient oracle: error, corrected α γ^{τ/C} (--), proof's α (:)")
        ax = axes[1]
        env = [r["envelope"] for r in rows if r.get("envelope")]
        fit_c = [e["alpha_fit"] / e["alpha_corrected"] for e in env if e["alpha_corrected"] > 0 and e["alpha_fit"] > 0]
        fit_p = [e["alpha_fit"] / e["alpha_paper"] for e in env if e["alpha_paper"] > 0 and e["alpha_fit"] > 0]
        both = np.clip(np.array(fit_c + fit_p), 1e-8, 1e12)
        bins = np.logspace(np.log10(both.min()), np.log10(both.max()) + 1e-9, 60)
        ax.hist(np.clip(fit_c, 1e-8, 1e12), bins=bins, alpha=0.6, label="α_fit / corrected α")
        ax.hist(np.clip(fit_p, 1e-8, 1e12), bins=bins, alpha=0.6, label="α_fit / proof's α (clipped at 1e12)")
        ax.axvline(1.0, color="k", lw=1)
        ax.set_xscale("log")
        ax.set_xlabel("smallest α that fits / α  (> 1: the envelope is exceeded)")
        ax.set_ylabel("runs")
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out / "theorem1_envelope.png", dpi=120)
        plt.close(fig)
        files.append("theorem1_envelope.png")
    loop = [r for r in rows if r["inputs"]["kind"] == "closed_loop"]
    if loop:
        cells = sorted({(r["inputs"]["block"], r["inputs"]["cell"]) for r in loop})
        fig, ax = plt.subplots(figsize=(max(6, 1.6 * len(cells) + 2), 5))
        data = [[r["prompts"] for r in loop if (r["inputs"]["block"], r["inputs"]["cell"]) == c and r["converged"]]
                for c in cells]
        sat = [np.mean([bool(r["converged"]) for r in loop if (r["inputs"]["block"], r["inputs"]["cell"]) == c]) for c in cells]
        ax.boxplot([d if d else [np.nan] for d in data])
        ax.set_xticks(range(1, len(cells) + 1),
                      [f"{_label(c, 24)}\n{s:.0%} satisfied" for c, s in zip(cells, sat)], fontsize=7)
        ax.set_ylabel("prompts until satisfied")
        ax.set_title("closed loop: user, extractor, updater, controller and plant")
        fig.tight_layout()
        fig.savefig(out / "closed_loop.png", dpi=120)
        plt.close(fig)
        files.append("closed_loop.png")
    return files
