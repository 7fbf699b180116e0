"""Assemble an experiment from a validated config: plant, controller, interpreter, user."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from chatmpc_core.config import ExperimentConfig, RawConfig, load_config, validate_params
from chatmpc_core.errors import ComponentError, ConfigError
from chatmpc_core.interfaces import (
    Context,
    Controller,
    Environment,
    IntentExtractor,
    Obstacle,
    ParameterUpdater,
    Plant,
    User,
)
from chatmpc_core.interpreter import Interpreter
from chatmpc_core.registry import Registry, load_registry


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
    """Builds components one by one, turning their errors into located config problems."""

    def __init__(self, config: ExperimentConfig, raw: RawConfig, registry: Registry) -> None:
        self.config, self.raw, self.registry = config, raw, registry
        self.context = Context(
            environment=environment_of(config),
            seed=config.seed,
            base_dirs=tuple(dict.fromkeys(f.parent for f in raw.files)),
            roots=raw.roots,
            extras={"registry": registry},
        )

    def build(self, kind: str, block_name: str | None = None, **overrides: Any):
        block_name = block_name or kind
        block = getattr(self.config, block_name)
        try:
            entry = self.registry.get(kind, block.type)
        except KeyError as exc:
            raise ConfigError(self.raw.problem((block_name, "type"), exc.args[0])) from None
        params = validate_params(self.raw, block_name, entry.cls, {"context": self.context})
        try:
            return entry.cls(params, self.context, **overrides)
        except ConfigError:
            raise
        except ComponentError as exc:
            path = (block_name, *exc.field.split(".")) if exc.field else (block_name,)
            raise ConfigError(self.raw.problem(path, str(exc))) from None
        except ImportError as exc:
            raise ConfigError(
                self.raw.problem(
                    (block_name, "type"),
                    f"{kind} {block.type!r} needs a package that is not installed ({exc}); "
                    "install the bundled plugins' dependencies with: pip install 'chatmpc[all]'",
                )
            ) from None
        except (ValueError, TypeError, FileNotFoundError) as exc:
            raise ConfigError(self.raw.problem((block_name,), f"{kind} {block.type!r}: {exc}")) from None


def build(
    config: ExperimentConfig,
    raw: RawConfig,
    registry: Registry | None = None,
    user_type: str | None = None,
) -> Experiment:
    """Build every component. ``user_type`` replaces the config's user (``chat`` uses console)."""
    registry = registry or load_registry()
    if user_type is not None and config.user.type != user_type:
        config = config.model_copy(update={"user": config.user.model_construct(type=user_type)})
        raw = replace(raw, data={**raw.data, "user": {"type": user_type}})
    b = Builder(config, raw, registry)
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
) -> Experiment:
    config, raw = load_config(path, overrides)
    return build(config, raw, registry, user_type)

