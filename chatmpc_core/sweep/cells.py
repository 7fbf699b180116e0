"""Grid cells of a sweep block: draw the numbers, resolve defaults, check the components once,
key and seed every run, and pick its engine."""

from __future__ import annotations

import copy
import hashlib
import itertools
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from chatmpc_core.config.loading import RawConfig, allowed_roots
from chatmpc_core.api.errors import ComponentError, ConfigError
from chatmpc_core.api.interfaces import Context, ExplainingUser, ParameterSpec, ThetaUser
from chatmpc_core.sweep.components import construct, finite, updater_params, user_params, vectorisable
from chatmpc_core.sweep.keys import Locator, canonical, digest, round_significant, set_dotted, short
from chatmpc_core.sweep.runs import Run, RunInputs
from chatmpc_core.sweep.schema import NUMERIC, Block, Draw, ParameterEntry, SweepHeader, _value


class Expander:
    """Turns validated blocks into runs, building what is needed once to check it."""

    def __init__(self, header: SweepHeader, path: Path, raw: RawConfig, registry) -> None:
        self.header, self.path, self.raw, self.registry = header, path, raw, registry
        self.runs: list[Run] = []
        self.engines: dict[str, str] = {}
        self.experiments: dict[tuple, Any] = {}
        self.last_name = ""

    def block(self, merged: dict, index: int | None) -> None:
        loc = Locator(self.raw, index)
        try:
            block = Block.model_validate(merged)
        except ValidationError as exc:
            raise ConfigError(loc.problems(exc)) from None
        self.last_name = block.name
        cell_loc = Locator(self.raw, index, block.grid)
        fields = set(Block.model_fields) - {"grid"}
        for key in block.grid:
            if key.split(".")[0] not in fields:
                raise ConfigError(cell_loc.problem(tuple(key.split(".")), f"no such field (grid axis {key!r})"))
        axes = list(block.grid.items())
        for cell_index, combo in enumerate(itertools.product(*[values for _, values in axes])):
            cell_data = copy.deepcopy({k: v for k, v in merged.items() if k != "grid"})
            for (key, _), value in zip(axes, combo):
                set_dotted(cell_data, key, value)
            try:
                cell = Block.model_validate(cell_data)
            except ValidationError as exc:
                raise ConfigError(cell_loc.problems(exc)) from None
            label = ", ".join(f"{k}={short(v)}" for (k, _), v in zip(axes, combo))
            self.cell(cell, cell_index, label, cell_loc)

    # --- one grid cell ---------------------------------------------------------------------

    def cell(self, cell: Block, cell_index: int, label: str, loc: Locator) -> None:
        specs, defaults = self.parameters(cell, loc)
        names = [s.name for s in specs]
        rng = np.random.default_rng([self.header.seed, int.from_bytes(digest(cell.name)[:4], "big"), cell_index])
        user_entry = self.entry("user", cell.user.type, loc)
        user_fields = set(user_entry.cls.Params.model_fields)
        updater_block = self.updater_block(cell, defaults)
        updater_entry = self.entry("updater", updater_block["type"], loc)
        updater_fields = set(updater_entry.cls.Params.model_fields)
        if cell.kind == "updater_only":
            if not issubclass(user_entry.cls, ThetaUser):
                raise ConfigError(loc.problem(("user", "type"), (
                    f"user {cell.user.type!r} cannot be run without a plant (it is no ThetaUser: "
                    "it has no satisfied); use kind: closed_loop")))
        values: dict[str, np.ndarray | None] = {}
        given = dict(cell)
        for name in NUMERIC:
            spec_value = given[name]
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
            const["bounds"] = {s.name: [finite(s.lower), finite(s.upper)] for s in specs}
            const["max_rounds"] = cell.max_rounds
        else:
            const.update(experiment=cell.experiment, set=list(cell.set), max_trials=cell.max_trials)
        # The inputs' JSON form (RunInputs.as_dict) is what the key hashes.
        # A run's identity: the cell's settings as canonical JSON, then its draw index and the
        # bytes of its numbers rounded to 12 significant digits, so that another build of numpy,
        # whose drawn values may differ in the last bit, names and seeds the same runs
        # (formatting 10^5 runs' floats as text would be the slowest part of a large sweep).
        head = canonical({**const, "parameters": names, "numeric": [k for k, v in values.items() if v is not None]})
        numbers = round_significant(np.concatenate([v for v in values.values() if v is not None], axis=1)).astype(">f8")
        as_lists = {name: (arr.tolist() if arr is not None else None) for name, arr in values.items()}
        for draw in range(cell.draws):
            per = {name: (dict(zip(names, rows[draw])) if rows is not None else {})
                   for name, rows in as_lists.items()}
            if draw == 0:
                user, updater = self.validate_components(cell, specs, user_entry, user_block, updater_entry, updater_block, per, loc)
                engine = self.engine(cell, user, user_entry, updater, extractor, loc)
            identity = b"|".join((str(self.header.seed).encode(), head.encode(), str(draw).encode(), numbers[draw].tobytes()))
            seed = int.from_bytes(hashlib.sha256(b"seed|" + identity).digest()[:8], "big") >> 1
            key = hashlib.sha256(b"run|" + identity).hexdigest()[:20]
            inputs = RunInputs(**const, draw=draw, **per, seed=seed,
                               record_errors=draw < cell.record_errors if cell.kind == "updater_only" else None)
            self.runs.append(Run(key, inputs))
            self.engines[key] = engine

    def entry(self, kind: str, name: str, loc: Locator):
        try:
            return self.registry.get(kind, name)
        except KeyError as exc:
            raise ConfigError(loc.problem((kind, "type"), exc.args[0])) from None

    def experiment(self, cell: Block, loc: Locator):
        from chatmpc_core.runtime.experiment import load_experiment

        path = (self.path.parent / cell.experiment).resolve()
        key = (str(path), tuple(cell.set))
        if key not in self.experiments:
            if not path.exists():
                raise ConfigError(loc.problem(("experiment",), f"file not found: {path}"))
            self.experiments[key] = load_experiment(path, list(cell.set), registry=self.registry)
        return self.experiments[key]

    def parameters(self, cell: Block, loc: Locator) -> tuple[list[ParameterSpec], dict]:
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

    def extractor_block(self, cell: Block, defaults: dict, names: list[str], loc: Locator):
        if cell.extractor == "perfect" or (cell.extractor is None and cell.kind == "updater_only"):
            return "perfect"
        if cell.extractor is None:
            return defaults["extractor"]
        block = {"type": cell.extractor.type, **cell.extractor.params()}
        entry = self.entry("extractor", block["type"], loc)
        context = Context(base_dirs=(self.path.parent,), roots=allowed_roots(self.path), parameters=tuple(ParameterSpec(n, 0.0) for n in names))
        construct(entry, block, context, loc, ("extractor",))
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

    def check_values(self, values: dict, specs: list[ParameterSpec], loc: Locator) -> None:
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
            context = Context(base_dirs=(self.path.parent,), roots=allowed_roots(self.path), parameters=specs)
        user = construct(user_entry, {"type": "", **user_params(user_block, per, user_entry)}, context, loc, ("user",))
        updater = construct(updater_entry, {"type": "", **updater_params(updater_block, per, updater_entry)}, context, loc, ("updater",))
        try:
            updater.initial(specs)
        except ComponentError as exc:
            raise ConfigError(loc.problem(("updater", *(exc.field.split(".") if exc.field else ())), str(exc))) from None
        return user, updater

    def engine(self, cell: Block, user, user_entry, updater, extractor, loc: Locator) -> str:
        if cell.kind == "closed_loop":
            return "closed_loop"
        if extractor == "perfect" and not isinstance(user, ExplainingUser):
            raise ConfigError(loc.problem(("extractor",), (
                f"a perfect extractor needs the marker the user means; user {cell.user.type!r} "
                "does not say it: give an extractor block")))
        fast = extractor == "perfect" and vectorisable(user, updater)
        if cell.engine == "vectorised" and not fast:
            raise ConfigError(loc.problem(
                ("engine",), "the vectorised engine needs extractor: perfect, a θ user that "
                "declares a batch rule (the bundled gradient oracle and tolerance users do) and an "
                "updater that declares a sign-step law (the bundled additive and multiplicative with "
                "law: paper; the robust law runs one by one)"))
        return "vectorised" if fast and cell.engine != "plugins" else "plugins"
