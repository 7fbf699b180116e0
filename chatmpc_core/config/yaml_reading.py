"""Reading YAML safely, keeping the file and line of every value (budgets on size, depth, aliases)."""

from __future__ import annotations

import os
import stat
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from chatmpc_core.api.errors import ConfigError, Problem

Location = tuple[str, int | None]  # (file, line)
PathKey = tuple[Any, ...]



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
