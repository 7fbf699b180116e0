"""Assemble an experiment from a validated config: plant, controller, interpreter, user."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from chatmpc_core.config.builder import ComponentBuilder
from chatmpc_core.config.loading import ExperimentConfig, RawConfig, load_config
from chatmpc_core.api.errors import ComponentError, ConfigError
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


def load_experiment(
    path: str | Path,
    overrides: list[str] | None = None,
    registry: Registry | None = None,
    user_type: str | None = None,
    components: ComponentBuilder | None = None,
) -> Experiment:
    config, raw = load_config(path, overrides)
    return build(config, raw, registry, user_type, components)

