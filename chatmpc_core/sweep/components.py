"""Building a sweep's components: blocks with drawn values filled in, located errors, the
engine's capability checks, and what a worker process builds once and reuses."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pydantic import ValidationError

from chatmpc_core.api.errors import ConfigError
from chatmpc_core.api.interfaces import Context, ParameterSpec, User, VectorisableUser
from chatmpc_core.language.updating import SignStepUpdater

if TYPE_CHECKING:
    from chatmpc_core.config.builder import ComponentBuilder
    from chatmpc_core.config.registry import Registry
    from chatmpc_core.sweep.keys import Locator


def finite(x: float) -> float | None:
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


def user_params(block: dict, per: dict, entry) -> dict:
    return _block_params(block, per, entry, ("theta_star", "epsilon"))


def updater_params(block: dict, per: dict, entry) -> dict:
    return _block_params(block, per, entry, ("eta0", "gamma"))


def construct(entry, block: dict, context: Context, loc: Locator | None, path: tuple, build: bool = True):
    """Validate ``block`` against the component's Params and build it with the worker's one
    :class:`~chatmpc_core.config.builder.ComponentBuilder` (errors sorted by whose fault they are)."""
    params = {k: v for k, v in block.items() if k != "type"}
    try:
        validated = entry.cls.Params.model_validate(params, context={"context": context})
    except ValidationError as exc:
        if loc is None:
            raise
        raise ConfigError(loc.problems(exc, path)) from None
    if not build:
        return validated
    if context.builder is None:
        context = replace(context, builder=CACHE.builder)
    return CACHE.builder.construct(entry, validated, context, loc, path)


def vectorisable(user: User, updater) -> bool:
    """Whether the vectorised engine reproduces this user and updater exactly: the user declares
    a batch rule for its parameters, the updater (a class, or a built one: its options count) a
    sign-step law it applies to every user alike (not the robust law, which keeps walls)."""
    cls = updater if isinstance(updater, type) else type(updater)
    law = cls.law if updater is cls or not isinstance(updater, SignStepUpdater) else updater.vector_law
    return (
        isinstance(user, VectorisableUser)
        and user.batch_rule(user.params) is not None
        and issubclass(cls, SignStepUpdater)
        and law is not None
    )


class WorkerCache:
    """What a worker process builds once and every run in it reuses: the registry (loaded once
    per process), extractors, and closed-loop experiments' plants and controllers."""

    def __init__(self) -> None:
        self._registry: Registry | None = None
        self._builder: "ComponentBuilder | None" = None
        self.extractors: dict[str, Any] = {}
        self.experiments: dict[tuple, Any] = {}

    @property
    def registry(self) -> "Registry":
        if self._registry is None:
            from chatmpc_core.config.registry import load_registry

            self._registry = load_registry()
        return self._registry

    @property
    def builder(self) -> "ComponentBuilder":
        """One builder per process over the registry: components that build components (the
        few-shot extractor's LLM backend) use it through their context, never reloading it."""
        if self._builder is None:
            from chatmpc_core.config.builder import ComponentBuilder

            self._builder = ComponentBuilder(self.registry)
        return self._builder

    def entry(self, kind: str, name: str):
        return self.registry.get(kind, name)

    def extractor(self, block: dict, specs, base_dir: Path):
        from chatmpc_core.sweep.keys import canonical

        key = canonical([block, [s.name for s in specs], str(base_dir)])
        if key not in self.extractors:
            entry = self.entry("extractor", block["type"])
            from chatmpc_core.config.loading import folder_roots

            # Built again in the worker: its paths stay confined as when the plan checked them.
            context = Context(base_dirs=(base_dir,), parameters=tuple(specs), builder=self.builder,
                              roots=folder_roots(base_dir))
            self.extractors[key] = construct(entry, block, context, None, ())
        return self.extractors[key]


CACHE = WorkerCache()
"""This process's cache (each worker process has its own)."""


def bounds_of(inputs) -> tuple[list[float], list[float]]:
    """The lower and upper bounds of θ of an updater-only run, ±inf where unbounded."""
    names = inputs.names
    lo = [-math.inf if inputs.bounds[n][0] is None else inputs.bounds[n][0] for n in names]
    hi = [math.inf if inputs.bounds[n][1] is None else inputs.bounds[n][1] for n in names]
    return lo, hi


def specs_of(inputs) -> tuple[ParameterSpec, ...]:
    lo, hi = bounds_of(inputs)
    return tuple(ParameterSpec(n, inputs.theta0[n], lo[i], hi[i]) for i, n in enumerate(inputs.names))


def build_user_and_updater(inputs, context: Context):
    """The run's user and updater, with its drawn values (errors are bugs here: checked in the plan)."""
    per = inputs.numbers()
    user_entry = CACHE.entry("user", inputs.user["type"])
    updater_entry = CACHE.entry("updater", inputs.updater["type"])
    user = construct(user_entry, {"type": "", **user_params(inputs.user, per, user_entry)}, context, None, ())
    updater = construct(updater_entry, {"type": "", **updater_params(inputs.updater, per, updater_entry)}, context, None, ())
    return user, updater
