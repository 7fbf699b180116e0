"""YAML experiment configs: load with line numbers, compose (``extends``), override, validate.

A config is a mapping; component blocks are ``{type: <registered name>, ...params}`` and are
validated against that component's ``Params`` model. Every error names the file, the line and the
field path.
"""

from __future__ import annotations

import copy
import os
import re
import stat
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, Field, ValidationError, field_validator

from chatmpc_core.errors import ConfigError, Problem
from chatmpc_core.fields import PathNotAllowed, SafeName, confine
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
    trials: int = Field(1, ge=1, le=1_000_000, description="Episodes to run; users may speak between them.")
    max_steps: int = Field(300, ge=1, le=100_000_000, description="Control steps per trial at most.")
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
        20, ge=2, le=10_000, description="Points per step on the continuous path for collision checks."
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
    name: SafeName = Field(
        "experiment", description="Name of the experiment: its record goes to runs/NAME-TIME (one folder name)."
    )
    description: str = ""
    seed: int = Field(0, ge=0, lt=2**63, description="Seed from which every component's randomness derives.")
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
    roots: tuple[Path, ...] | None = None
    """Folders the config's paths must lie in (None: not confined)."""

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


_SCALARS = yaml.constructor.SafeConstructor()

# Limits on what a YAML file may hold; beyond them it is refused with its file and line.
MAX_FILE_BYTES = 1 << 20
"""Largest config, intents or templates file read (1 MiB)."""
MAX_DEPTH = 64
"""Deepest nesting of lists and mappings."""
MAX_ALIASES = 1000
"""Most alias uses (``*name``) in one file."""
MAX_VALUES = 200_000
"""Most values a file may expand to once its aliases are followed (an alias bomb's defence)."""

_STANDARD = "tag:yaml.org,2002:"
_PLAIN_TAGS = {_STANDARD + t for t in ("str", "int", "float", "bool", "null", "seq", "map")}


class _Budget:
    """Counts values as a document is built, so aliases cannot make it explode."""

    def __init__(self) -> None:
        self.values = 0
        self.active: set[int] = set()


def _line(node_or_mark: Any) -> int | None:
    mark = getattr(node_or_mark, "start_mark", node_or_mark)
    return mark.line + 1 if mark is not None and hasattr(mark, "line") else None


def _construct(node: yaml.Node, file: str, path: PathKey, locations: dict, budget: _Budget | None = None) -> Any:
    budget = budget or _Budget()
    budget.values += 1
    if budget.values > MAX_VALUES:
        raise ConfigError(
            Problem(f"the YAML expands to more than {MAX_VALUES} values (too many aliases)",
                    file, _line(node), _dotted(path) or None)
        )
    if len(path) > MAX_DEPTH:
        raise ConfigError(Problem(f"nested more than {MAX_DEPTH} levels deep", file, _line(node), _dotted(path) or None))
    if node.tag not in _PLAIN_TAGS and not (
        isinstance(node, yaml.ScalarNode) and node.tag == _STANDARD + "timestamp"
    ):
        raise ConfigError(
            Problem(f"YAML tag {node.tag!r} is not allowed (plain values, lists and mappings only)",
                    file, _line(node), _dotted(path) or None)
        )
    locations[path] = (file, _line(node))
    if isinstance(node, (yaml.MappingNode, yaml.SequenceNode)):
        if id(node) in budget.active:
            raise ConfigError(Problem("an alias refers to a value that contains it (a cycle)",
                                      file, _line(node), _dotted(path) or None))
        budget.active.add(id(node))
        try:
            if isinstance(node, yaml.SequenceNode):
                return [_construct(n, file, (*path, i), locations, budget) for i, n in enumerate(node.value)]
            return _mapping(node, file, path, locations, budget)
        finally:
            budget.active.discard(id(node))
    return _scalar(node, file, path)


def _mapping(node: yaml.MappingNode, file: str, path: PathKey, locations: dict, budget: _Budget) -> dict:
    out: dict[Any, Any] = {}
    for key_node, value_node in node.value:
        if not isinstance(key_node, yaml.ScalarNode):
            raise ConfigError(Problem("keys must be plain names", file, _line(key_node), _dotted(path) or None))
        if key_node.tag == _STANDARD + "merge":
            raise ConfigError(Problem("YAML merge keys (<<) are not supported; use 'extends'",
                                      file, _line(key_node), _dotted(path) or None))
        key = _scalar(key_node, file, path)
        if key in out:
            raise ConfigError(
                Problem(f"duplicate key {key!r}", file=file, line=_line(key_node), field=_dotted((*path, key)))
            )
        out[key] = _construct(value_node, file, (*path, key), locations, budget)
        locations[(*path, key)] = (file, _line(key_node))
    return out


def _scalar(node: yaml.Node, file: str | None = None, path: PathKey = ()) -> Any:
    if node.tag == _STANDARD + "timestamp":
        return node.value  # a date stays the text it is written as
    if node.tag not in _PLAIN_TAGS:
        raise ConfigError(Problem(f"YAML tag {node.tag!r} is not allowed", file, _line(node), _dotted(path) or None))
    try:
        return _SCALARS.construct_object(node, deep=True)
    except (ValueError, OverflowError, yaml.YAMLError) as exc:
        # e.g. an integer with more digits than Python converts
        reason = getattr(exc, "problem", None) or type(exc).__name__
        raise ConfigError(Problem(f"invalid value ({reason})", file, _line(node), _dotted(path) or None)) from None


def read_text(path: Path, limit: int = MAX_FILE_BYTES) -> str:
    """The UTF-8 text of a regular file of at most ``limit`` bytes; ConfigError naming the file
    otherwise. Devices, pipes and folders are refused before anything is read."""
    file = str(path)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except FileNotFoundError:
        raise ConfigError(Problem("file not found", file=file)) from None
    except IsADirectoryError:
        raise ConfigError(Problem("is a folder, not a file", file=file)) from None
    except OSError as exc:
        raise ConfigError(Problem(f"cannot read: {exc.strerror or exc}", file=file)) from None
    try:
        info = os.fstat(fd)
        if stat.S_ISDIR(info.st_mode):
            raise ConfigError(Problem("is a folder, not a file", file=file))
        if not stat.S_ISREG(info.st_mode):
            raise ConfigError(Problem("is not a regular file (a device, pipe or socket); refused", file=file))
        if info.st_size > limit:
            raise ConfigError(Problem(f"is larger than {limit} bytes; refused", file=file))
        with os.fdopen(fd, "rb", closefd=False) as f:
            data = f.read(limit + 1)
    except OSError as exc:
        raise ConfigError(Problem(f"cannot read: {exc.strerror or exc}", file=file)) from None
    finally:
        os.close(fd)
    if len(data) > limit:
        raise ConfigError(Problem(f"is larger than {limit} bytes; refused", file=file))
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise ConfigError(
            Problem(f"is not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start})", file, line)
        ) from None


def _check_events(text: str, file: str) -> None:
    """Depth, alias count and tags, read off the event stream before anything is built."""
    depth = aliases = 0
    for event in yaml.parse(text, Loader=yaml.SafeLoader):
        if isinstance(event, (yaml.SequenceStartEvent, yaml.MappingStartEvent)):
            depth += 1
            if depth > MAX_DEPTH:
                raise ConfigError(Problem(f"nested more than {MAX_DEPTH} levels deep", file, _line(event)))
        elif isinstance(event, (yaml.SequenceEndEvent, yaml.MappingEndEvent)):
            depth -= 1
        elif isinstance(event, yaml.AliasEvent):
            aliases += 1
            if aliases > MAX_ALIASES:
                raise ConfigError(Problem(f"more than {MAX_ALIASES} aliases", file, _line(event)))
        tag = getattr(event, "tag", None)
        if tag is not None and tag not in _PLAIN_TAGS and tag != "!":
            raise ConfigError(
                Problem(f"YAML tag {tag!r} is not allowed (plain values, lists and mappings only)",
                        file, _line(event))
            )


def parse_yaml(text: str, file: str) -> tuple[Any, dict[PathKey, Location]]:
    """Parse YAML text safely (no tags, bounded depth, aliases and size), keeping every value's
    line. ``file`` names where the text came from in errors. Raises ConfigError."""
    try:
        _check_events(text, file)
        node = yaml.compose(text, Loader=yaml.SafeLoader)
        locations: dict[PathKey, Location] = {}
        if node is None:
            return None, {(): (file, 1)}
        return _construct(node, file, (), locations), locations
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
        # The reason only: a YAML error's full text quotes the file's lines.
        reason = getattr(exc, "problem", None) or type(exc).__name__
        raise ConfigError(Problem(f"invalid YAML: {reason}", file=file, line=_line(mark))) from None
    except (RecursionError, MemoryError):
        raise ConfigError(Problem("too large or too deeply nested to read", file=file)) from None


def read_yaml(path: Path) -> tuple[Any, dict[PathKey, Location]]:
    """Parse one YAML file, keeping the line of every value. Raises ConfigError."""
    data, locations = parse_yaml(read_text(path), str(path))
    return ({} if data is None else data), locations


# --- where a config may read files -------------------------------------------------------------

ALLOW_PATH_ENV = "CHATMPC_ALLOW_PATH"
"""Extra folders configs may read, separated by the OS path separator (``--allow-path`` sets it)."""


def packaged_config_roots() -> tuple[Path, ...]:
    """The configs that come with the package."""
    here = Path(__file__).resolve().parent
    found = [here / "configs", here.parent / "configs"]
    try:
        from chatmpc_core.resources import root

        found.append(root())
    except ImportError:
        pass
    return tuple(dict.fromkeys(p for p in found if p.is_dir()))


def extra_roots() -> tuple[Path, ...]:
    """Folders the user allowed with ``--allow-path`` (or ``CHATMPC_ALLOW_PATH``)."""
    value = os.environ.get(ALLOW_PATH_ENV, "")
    return tuple(Path(p).expanduser().resolve() for p in value.split(os.pathsep) if p.strip())


def allowed_roots(config: Path, extra: tuple[Path, ...] = ()) -> tuple[Path, ...]:
    """Folders the config at ``config`` (and what it extends) may read: the config's own folder
    tree, the package's configs, and the user's allowed folders."""
    return folder_roots(Path(config).resolve().parent, extra)


def folder_roots(folder: Path, extra: tuple[Path, ...] = ()) -> tuple[Path, ...]:
    """:func:`allowed_roots` of a config in ``folder``."""
    roots = (Path(folder).resolve(), *packaged_config_roots(), *extra_roots(), *extra)
    return tuple(dict.fromkeys(roots))


_EXPERIMENT_KEYS: set[str] = set()


def load_raw(path: str | Path, _chain: tuple[Path, ...] = (), roots: tuple[Path, ...] | None = None) -> RawConfig:
    """Read a config and everything it ``extends`` (a path or list, relative to the file).

    Every file it extends must lie in ``roots`` (default :func:`allowed_roots` of ``path``)."""
    path = Path(path).resolve()
    if roots is None:
        roots = allowed_roots(path)
    if path in _chain:
        cycle = " → ".join(str(p) for p in (*_chain, path))
        raise ConfigError(Problem(f"'extends' forms a cycle: {cycle}", file=str(path)))
    data, locations = read_yaml(path)
    if not isinstance(data, dict):
        raise ConfigError(Problem("a config must be a mapping of fields", file=str(path), line=1))
    if _chain and data and not (set(map(str, data)) & (_experiment_keys() | {"extends"})):
        # Its keys are not shown: the file may be anything (a secret, another program's config).
        raise ConfigError(Problem("is not an experiment config (none of its keys is a config field)", str(path), 1))
    parents = data.pop("extends", None)
    if parents is None:
        return RawConfig(data, locations, [path], roots)
    parent_list = [parents] if isinstance(parents, str) else parents
    line = locations.get(("extends",), (None, None))[1]
    if not isinstance(parent_list, list) or not all(isinstance(p, str) and p.strip() for p in parent_list):
        raise ConfigError(Problem("must be a path or a list of paths", str(path), line, "extends"))
    merged = RawConfig({}, {}, [], roots)
    for parent in parent_list:
        target = resolve_config_path(path.parent, parent)
        try:
            confine(target, roots)
        except PathNotAllowed as exc:
            raise ConfigError(Problem(str(exc), str(path), line, "extends")) from None
        base = load_raw(target, (*_chain, path), roots)
        merged.data = merge(merged.data, base.data)
        merged.locations.update(base.locations)
        merged.files = [*merged.files, *base.files]
    merged.data = merge(merged.data, data)
    merged.locations.update(locations)
    merged.files = [path, *merged.files]
    return merged


def _experiment_keys() -> set[str]:
    if not _EXPERIMENT_KEYS:
        _EXPERIMENT_KEYS.update(ExperimentConfig.model_fields)
    return _EXPERIMENT_KEYS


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
        value = parse_yaml(text, "--set " + item)[0] if text.strip() else ""
        parts: list[Any] = [int(p) if re.fullmatch(r"-?[0-9]{1,9}", p) else p for p in key.split(".")]
        if len(parts) > MAX_DEPTH:
            raise ConfigError(Problem(f"a key has at most {MAX_DEPTH} parts", "--set " + item))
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
        if err["type"] == "value_error" and message.startswith("Value error, "):
            message = message[len("Value error, "):]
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
