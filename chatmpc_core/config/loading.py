"""YAML experiment configs: load with line numbers, compose (``extends``), override, validate.

A config is a mapping; component blocks are ``{type: <registered name>, ...params}`` and are
validated against that component's ``Params`` model. Every error names the file, the line and the
field path.
"""

from __future__ import annotations

import copy
import os
import re
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from chatmpc_core.api.errors import ConfigError, Problem
from chatmpc_core.api.fields import PathNotAllowed, confine
from chatmpc_core.api.interfaces import Params



from chatmpc_core.config.schema import ExperimentConfig
from chatmpc_core.config.yaml_reading import MAX_DEPTH, PathKey, RawConfig, _dotted, parse_yaml, read_yaml

# --- where a config may read files -------------------------------------------------------------

ALLOW_PATH_ENV = "CHATMPC_ALLOW_PATH"
"""Extra folders configs may read, separated by the OS path separator (``--allow-path`` sets it)."""


def packaged_config_roots() -> tuple[Path, ...]:
    """The configs that come with the package."""
    package = Path(__file__).resolve().parents[1]
    found = [package / "configs", package.parent / "configs"]
    try:
        from chatmpc_core.api.resources import root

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
    from chatmpc_core.api.resources import bundled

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
    in :func:`chatmpc_core.runtime.experiment.build`, once the registry knows their models)."""
    raw = apply_overrides(load_raw(path), list(overrides or []))
    return validate_top(raw), raw
