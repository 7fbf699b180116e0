"""YAML experiment configs: load with line numbers, compose (``extends``), override, validate.

A config is a mapping; component blocks are ``{type: <registered name>, ...params}`` and are
validated against that component's ``Params`` model. Every error names the file, the line and the
field path.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, Field, ValidationError, field_validator

from chatmpc_core.errors import ConfigError, Problem
from chatmpc_core.interfaces import Params

Location = tuple[str, int | None]  # (file, line)
PathKey = tuple[Any, ...]


# --- the top-level schema ------------------------------------------------------------------------


class ObstacleConfig(Params):
    name: str = Field(description="Name users call it by, e.g. 'vase'.")
    center: tuple[float, float] = Field(description="Centre (x, y) in metres.")
    radius: float = Field(gt=0, description="Radius in metres (the safety margin R).")
    recognized: bool = Field(True, description="Whether the controller's sensors know it.")


class EnvironmentConfig(Params):
    goal: tuple[float, float] = Field((0.0, 0.0), description="Goal position (x, y).")
    goal_tolerance: float = Field(0.1, gt=0, description="Goal reached within this distance.")
    obstacles: list[ObstacleConfig] = Field(default_factory=list)

    @field_validator("obstacles")
    @classmethod
    def _unique_names(cls, obstacles: list[ObstacleConfig]) -> list[ObstacleConfig]:
        names = [o.name for o in obstacles]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"obstacle names must be unique; repeated: {', '.join(dup)}")
        return obstacles


class RuntimeConfig(Params):
    trials: int = Field(1, ge=1, description="Episodes to run; users may speak between them.")
    max_steps: int = Field(300, ge=1, description="Control steps per trial at most.")
    stop_at_goal: bool = Field(True, description="End a trial when the goal is reached.")
    realtime: bool = Field(
        False,
        description="Pace the loop at one step per Δt of wall time; a prompt's update applies "
        "at the first step after it is ready. Off: simulated time, and an update applies at the "
        "step after its prompt (reproducible).",
    )
    reset_theta_each_trial: bool = Field(
        False, description="Start every trial from θ0 (independent trials) instead of carrying θ."
    )
    path_samples: int = Field(
        20, ge=2, description="Points per step on the continuous path for collision checks."
    )


class OutputConfig(Params):
    figures: bool = Field(True, description="Draw trajectory and θ figures (PNG).")
    invert_y: bool = Field(
        False, description="Draw y downwards (left-handed maps such as CARLA's, where headings turn clockwise)."
    )


class ComponentBlock(BaseModel):
    """``type`` names a registered component; the rest are its parameters."""

    model_config = {"extra": "allow", "frozen": True}
    type: str

    def params(self) -> dict[str, Any]:
        return dict(self.model_extra or {})


class ExperimentConfig(Params):
    name: str = Field("experiment", description="Name of the experiment (used for output).")
    description: str = ""
    seed: int = Field(0, description="Seed from which every component's randomness derives.")
    environment: EnvironmentConfig = Field(default_factory=EnvironmentConfig)
    plant: ComponentBlock
    controller: ComponentBlock
    extractor: ComponentBlock = ComponentBlock(type="regex")
    updater: ComponentBlock = ComponentBlock(type="additive")
    user: ComponentBlock = ComponentBlock(type="scripted")
    runtime: RuntimeConfig = Field(default_factory=RuntimeConfig)
    output: OutputConfig = Field(default_factory=OutputConfig)


# --- loading with locations ----------------------------------------------------------------------


@dataclass
class RawConfig:
    """Merged YAML data before validation, with where each value came from."""

    data: dict[str, Any]
    locations: dict[PathKey, Location] = field(default_factory=dict)
    files: list[Path] = field(default_factory=list)
    """The config file first, then the files it extends (nearest first)."""

    def where(self, path: PathKey) -> Location:
        """File and line of the value at ``path``, or of its nearest ancestor."""
        path = tuple(path)
        while path:
            if path in self.locations:
                return self.locations[path]
            path = path[:-1]
        return self.locations.get((), (str(self.files[0]) if self.files else None, None))

    def problem(self, path: PathKey, message: str) -> Problem:
        file, line = self.where(path)
        return Problem(message, file=file, line=line, field=_dotted(path) or None)


def _dotted(path: PathKey) -> str:
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _construct(node: yaml.Node, file: str, path: PathKey, locations: dict) -> Any:
    locations[path] = (file, node.start_mark.line + 1)
    if isinstance(node, yaml.MappingNode):
        out: dict[Any, Any] = {}
        for key_node, value_node in node.value:
            if not isinstance(key_node, yaml.ScalarNode):
                raise ConfigError(
                    Problem("keys must be plain names", file, key_node.start_mark.line + 1, _dotted(path))
                )
            key = _scalar(key_node)
            if key in out:
                raise ConfigError(
                    Problem(
                        f"duplicate key {key!r}",
                        file=file,
                        line=key_node.start_mark.line + 1,
                        field=_dotted((*path, key)),
                    )
                )
            out[key] = _construct(value_node, file, (*path, key), locations)
            locations[(*path, key)] = (file, key_node.start_mark.line + 1)
        return out
    if isinstance(node, yaml.SequenceNode):
        return [_construct(n, file, (*path, i), locations) for i, n in enumerate(node.value)]
    return _scalar(node)


_SCALARS = yaml.constructor.SafeConstructor()


def _scalar(node: yaml.Node) -> Any:
    return _SCALARS.construct_object(node, deep=True)


def read_yaml(path: Path) -> tuple[Any, dict[PathKey, Location]]:
    """Parse one YAML file, keeping the line of every value. Raises ConfigError."""
    file = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(Problem("file not found", file=file)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(Problem(f"cannot read: {exc}", file=file)) from None
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        reason = getattr(exc, "problem", None) or str(exc)
        raise ConfigError(
            Problem(f"invalid YAML: {reason}", file=file, line=mark.line + 1 if mark else None)
        ) from None
    locations: dict[PathKey, Location] = {}
    if node is None:
        return {}, {(): (file, 1)}
    try:
        data = _construct(node, file, (), locations)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
        raise ConfigError(
            Problem(f"invalid YAML value: {exc}", file=file, line=mark.line + 1 if mark else None)
        ) from None
    return data, locations


def load_raw(path: str | Path, _chain: tuple[Path, ...] = ()) -> RawConfig:
    """Read a config and everything it ``extends`` (a path or list, relative to the file)."""
    path = Path(path).resolve()
    if path in _chain:
        cycle = " → ".join(str(p) for p in (*_chain, path))
        raise ConfigError(Problem(f"'extends' forms a cycle: {cycle}", file=str(path)))
    data, locations = read_yaml(path)
    if not isinstance(data, dict):
        raise ConfigError(Problem("a config must be a mapping of fields", file=str(path), line=1))
    parents = data.pop("extends", None)
    if parents is None:
        return RawConfig(data, locations, [path])
    parent_list = [parents] if isinstance(parents, str) else parents
    if not isinstance(parent_list, list) or not all(isinstance(p, str) for p in parent_list):
        line = locations.get(("extends",), (None, None))[1]
        raise ConfigError(Problem("must be a path or a list of paths", str(path), line, "extends"))
    merged = RawConfig({}, {}, [])
    for parent in parent_list:
        base = load_raw(resolve_config_path(path.parent, parent), (*_chain, path))
        merged.data = merge(merged.data, base.data)
        merged.locations.update(base.locations)
        merged.files = [*merged.files, *base.files]
    merged.data = merge(merged.data, data)
    merged.locations.update(locations)
    merged.files = [path, *merged.files]
    return merged


def resolve_config_path(folder: Path, name: str) -> Path:
    """Where ``extends: NAME`` in a file of ``folder`` points: ``chatmpc:FILE`` is a bundled
    config (installed with the package), anything else is relative to ``folder``."""
    from chatmpc_core.resources import bundled

    return bundled(name) or folder / name


def merge(base: Any, override: Any) -> Any:
    """Deep-merge mappings; anything else is replaced. A component block whose ``type``
    changes is replaced whole: the other type's parameters would not fit."""
    if not (isinstance(base, dict) and isinstance(override, dict)):
        return copy.deepcopy(override)
    if "type" in base and "type" in override and base["type"] != override["type"]:
        return copy.deepcopy(override)
    out = copy.deepcopy(base)
    for key, value in override.items():
        out[key] = merge(out[key], value) if key in out else copy.deepcopy(value)
    return out


def apply_overrides(raw: RawConfig, overrides: list[str]) -> RawConfig:
    """Apply ``KEY=VALUE`` overrides (dotted keys, integer parts index lists; YAML values)."""
    for item in overrides:
        key, sep, text = item.partition("=")
        key = key.strip()
        where = ("--set " + item, None)
        if not sep or not key:
            raise ConfigError(Problem("expected KEY=VALUE, e.g. controller.horizon=30", "--set " + item))
        try:
            value = yaml.safe_load(text) if text.strip() else ""
        except yaml.YAMLError as exc:
            raise ConfigError(Problem(f"value is not valid YAML: {exc}", "--set " + item)) from None
        parts: list[Any] = [int(p) if p.lstrip("-").isdigit() else p for p in key.split(".")]
        target: Any = raw.data
        for depth, part in enumerate(parts[:-1]):
            nxt = _child(target, part)
            if nxt is None:
                if isinstance(target, dict):
                    target[part] = nxt = {}
                else:
                    raise ConfigError(
                        Problem(f"no such field {_dotted(tuple(parts[: depth + 1]))!r}", "--set " + item)
                    )
            target = nxt
        last = parts[-1]
        if last == "type" and isinstance(target, dict) and target.get("type", value) != value:
            # As in ``merge``: another type's parameters would not fit the new one.
            target.clear()
        if isinstance(target, dict):
            target[last] = value
        elif isinstance(target, list) and isinstance(last, int) and -len(target) <= last < len(target):
            target[last] = value
        else:
            raise ConfigError(Problem(f"cannot set {key!r} here", "--set " + item))
        raw.locations[tuple(parts)] = where
        for path in [p for p in raw.locations if p[: len(parts)] == tuple(parts) and len(p) > len(parts)]:
            raw.locations[path] = where
    return raw


def _child(target: Any, part: Any) -> Any:
    if isinstance(target, dict):
        return target.get(part)
    if isinstance(target, list) and isinstance(part, int) and -len(target) <= part < len(target):
        return target[part]
    return None


# --- validation ----------------------------------------------------------------------------------


def problems_from(exc: ValidationError, raw: RawConfig, prefix: PathKey = ()) -> list[Problem]:
    out = []
    for err in exc.errors(include_url=False):
        loc = (*prefix, *[p for p in err["loc"] if not (isinstance(p, str) and p.startswith("function-"))])
        message = "unknown field" if err["type"] == "extra_forbidden" else err["msg"]
        out.append(raw.problem(loc, message))
    return out


def validate_top(raw: RawConfig) -> ExperimentConfig:
    try:
        return ExperimentConfig.model_validate(raw.data)
    except ValidationError as exc:
        known = ", ".join(sorted(ExperimentConfig.model_fields))
        problems = [
            Problem(f"unknown field (expected one of: {known})", p.file, p.line, p.field)
            if p.message == "unknown field" and p.field and "." not in p.field
            else p
            for p in problems_from(exc, raw)
        ]
        raise ConfigError(problems) from None


def validate_params(raw: RawConfig, block_name: str, cls: type, context: Any) -> Params:
    """Validate a component block's parameters against ``cls.Params``."""
    block = raw.data.get(block_name) or {}
    params = {k: v for k, v in block.items() if k != "type"}
    try:
        return cls.Params.model_validate(params, context=context)
    except ValidationError as exc:
        problems = problems_from(exc, raw, (block_name,))
        fields = ", ".join(sorted(cls.Params.model_fields))
        problems = [
            Problem(f"{p.message} (fields of {block['type']!r}: {fields or 'none'})", p.file, p.line, p.field)
            if p.message == "unknown field" and p.field and p.field.count(".") == 1
            else p
            for p in problems
        ]
        raise ConfigError(problems) from None


def load_config(path: str | Path, overrides: list[str] | None = None) -> tuple[ExperimentConfig, RawConfig]:
    """Read, compose, override and validate the top level of a config (components come later,
    in :func:`chatmpc_core.experiment.build`, once the registry knows their models)."""
    raw = apply_overrides(load_raw(path), list(overrides or []))
    return validate_top(raw), raw
