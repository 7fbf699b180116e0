"""Assemble an experiment from a validated config: plant, controller, interpreter, user."""

from __future__ import annotations

import warnings

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from typing import Any

from chatmpc_core.config.builder import ComponentBuilder
from chatmpc_core.config.loading import ExperimentConfig, RawConfig, load_config
from chatmpc_core.api.errors import ComponentError, ConfigError, PluginAPIDeprecation, PluginError
from chatmpc_core.api.components import declares_input_dim, derive_input_dim
from chatmpc_core.api.interfaces import (
    Context,
    Controller,
    Environment,
    IntentExtractor,
    Obstacle,
    ParameterUpdater,
    Plant,
    User,
)
from chatmpc_core.language.interpreter import Interpreter
from chatmpc_core.config.registry import Registry, load_registry


@dataclass
class Experiment:
    config: ExperimentConfig
    raw: RawConfig
    registry: Registry
    context: Context
    plant: Plant
    controller: Controller
    extractor: IntentExtractor
    updater: ParameterUpdater
    user: User
    interpreter: Interpreter

    @property
    def environment(self) -> Environment:
        return self.context.environment

    def _blocks(self) -> dict:
        config = self.config
        return {"plant": config.plant, "controller": config.controller, "extractor": config.extractor,
                "updater": config.updater, "user": config.user}

    def distributions(self) -> dict[str, str]:
        """``kind:name`` → the distribution that registered it (``versions.json``, errors)."""
        return {f"{kind}:{block.type}": self.registry.get(kind, block.type).distribution
                for kind, block in self._blocks().items()}

    def who(self, kind: str) -> str:
        """How errors name this experiment's ``kind``: "plant 'bicycle' (from distribution 'chatmpc')"."""
        name = self._blocks()[kind].type
        return f"{kind} {name!r} (from distribution {self.registry.get(kind, name).distribution!r})"


def environment_of(config: ExperimentConfig) -> Environment:
    env = config.environment
    return Environment(
        obstacles=tuple(
            Obstacle(o.name, tuple(o.center), o.radius, o.recognized) for o in env.obstacles
        ),
        goal=tuple(env.goal),
        goal_tolerance=env.goal_tolerance,
    )


class Builder:
    """Builds an experiment's components one by one with one :class:`ComponentBuilder`, turning
    their errors into located config problems; the context hands the builder on to components
    that build components."""

    def __init__(
        self, config: ExperimentConfig, raw: RawConfig, registry: Registry,
        components: ComponentBuilder | None = None,
    ) -> None:
        self.config, self.raw, self.registry = config, raw, registry
        self.components = components or ComponentBuilder(registry)
        self.context = Context(
            environment=environment_of(config),
            seed=config.seed,
            base_dirs=tuple(dict.fromkeys(f.parent for f in raw.files)),
            roots=raw.roots,
            builder=self.components,
        )
        self.built: dict[str, Any] = {}

    def build(self, kind: str, block_name: str | None = None, **overrides: Any):
        block_name = block_name or kind
        block = dict(self.raw.data.get(block_name) or {"type": getattr(self.config, block_name).type})
        component = self.components.build(
            kind, block, self.context, where=self.raw, path=(block_name,), built=self.built, **overrides
        )
        self.built[kind] = component
        return component

    def check_requires(self) -> None:
        """The capabilities components require of components built after them."""
        for kind, component in self.built.items():
            entry = self.components.entry(kind, getattr(self.config, kind).type)
            self.components.check_requires(entry, self.built, self.raw, (kind,))


def build(
    config: ExperimentConfig,
    raw: RawConfig,
    registry: Registry | None = None,
    user_type: str | None = None,
    components: ComponentBuilder | None = None,
) -> Experiment:
    """Build every component. ``user_type`` replaces the config's user (``chat`` uses console).

    ``components`` reuses a builder (and its registry) across experiments, as sweeps do."""
    registry = registry or (components.registry if components else load_registry())
    if user_type is not None and config.user.type != user_type:
        config = config.model_copy(update={"user": config.user.model_construct(type=user_type)})
        raw = replace(raw, data={**raw.data, "user": {"type": user_type}})
    b = Builder(config, raw, registry, components)
    plant = b.build("plant")
    b.context.plant = plant
    controller = b.build("controller")
    if not declares_input_dim(plant):
        _adopt_input_dim(plant, controller, b.components.entry("plant", config.plant.type))
    try:
        b.context.parameters = tuple(controller.parameters())
    except ValueError as exc:
        raise ConfigError(raw.problem(("controller",), str(exc))) from None
    extractor = b.build("extractor")
    updater = b.build("updater")
    user = b.build("user")
    b.check_requires()
    try:
        interpreter = Interpreter(extractor, updater, b.context.parameters, describe_change=controller.describe_change)
    except ComponentError as exc:
        path = ("updater", *exc.field.split(".")) if exc.field else ("updater",)
        raise ConfigError(raw.problem(path, str(exc))) from None
    return Experiment(config, raw, registry, b.context, plant, controller, extractor, updater, user, interpreter)


def _adopt_input_dim(plant, controller, entry) -> None:
    """``input_dim`` for a plant of plugin API 1.0, which declares none: from its linear model,
    else from the length of the controller's u at the initial state (both reset again at the
    first trial). Each way warns (DeprecationWarning) naming the plugin."""
    who = f"plant {entry.name!r} (plugin {entry.plugin!r}, distribution {entry.distribution!r})"
    try:
        dim = derive_input_dim(plant, who)
    except TypeError as exc:
        try:
            x0 = plant.reset()
            controller.reset(x0)
            dim = int(np.asarray(controller.act(x0).u, dtype=float).reshape(-1).shape[0])
        except Exception:  # noqa: BLE001 - reported as the plugin's fault below
            raise PluginError("plant", entry.name, entry.distribution, "build", str(exc)) from None
        warnings.warn(
            f"{who} declares no input_dim (plugin API 1.0); using {dim}, the length of the "
            f"controller's u. Declare input_dim = {dim} in the plant's class: it is required from "
            "plugin API 2.0", PluginAPIDeprecation, stacklevel=2,
        )
    plant.__dict__["_derived_input_dim"] = dim


def load_experiment(
    path: str | Path,
    overrides: list[str] | None = None,
    registry: Registry | None = None,
    user_type: str | None = None,
    components: ComponentBuilder | None = None,
) -> Experiment:
    config, raw = load_config(path, overrides)
    return build(config, raw, registry, user_type, components)

