"""The one place components are built: experiments, sweeps and components that need components.

``ComponentBuilder(registry).build(kind, block, context)`` looks the block's ``type`` up (``name``
or ``name@distribution``), validates the rest against the component's ``Params`` model, checks
the capabilities it ``requires`` of components already built, and constructs it. Errors are
sorted by whose fault they are (:mod:`chatmpc_core.api.errors`): the config's become located
:class:`ConfigError` problems, the plugin's own a :class:`PluginError` naming the component and
its distribution.

``where`` is anything with ``problem(path, message) -> Problem`` (a :class:`RawConfig`, a sweep's
locator); ``path`` is the block's place in it. Without ``where`` (a component building another
inside its own constructor) the config's faults are raised as :class:`ComponentError` with the
field's path inside the block, so that the outer build places them.
"""

from __future__ import annotations

import threading
from typing import Any, Mapping, Protocol, Sequence

from pydantic import ValidationError

from chatmpc_core.api.errors import ComponentError, ConfigError, PluginError, Problem
from chatmpc_core.api.interfaces import Context, Params, capability_text
from chatmpc_core.api.context import provide_default_builder
from chatmpc_core.config.registry import Entry, Registry, load_registry


class Locator(Protocol):
    def problem(self, path: tuple, message: str) -> Problem: ...


def _dotted(path: Sequence) -> str:
    return ".".join(str(p) for p in path)


class ComponentBuilder:
    """Builds components from blocks ``{type: NAME, ...params}`` with one registry."""

    def __init__(self, registry: Registry) -> None:
        self.registry = registry

    # --- looking up and validating ---------------------------------------------------------

    def entry(self, kind: str, type_name: str, where: Locator | None = None, path: tuple = ()) -> Entry:
        """The registry entry for ``type_name``; a located ConfigError (KeyError without
        ``where``) when it is unknown or ambiguous."""
        try:
            return self.registry.get(kind, type_name)
        except KeyError as exc:
            base = type_name.partition("@")[0]
            failed = [f for f in self.registry.failures if f.plugin == base]
            if failed:  # the plugin of that name is installed but broken: not the config's fault
                f = failed[0]
                error = PluginError(kind, base, f.distribution, "load", f.reason)
                error.traceback = f.traceback
                raise error from None
            if where is None:
                raise
            raise ConfigError(where.problem((*path, "type"), exc.args[0])) from None

    def params(
        self, kind: str, block: Mapping[str, Any], context: Context,
        where: Locator | None = None, path: tuple = (),
    ) -> tuple[Entry, Params]:
        """The entry and the validated parameters of ``block``."""
        entry = self._entry(kind, block, where, path)
        params = {k: v for k, v in block.items() if k != "type"}
        try:
            return entry, entry.cls.Params.model_validate(params, context={"context": context})
        except ValidationError as exc:
            if where is None:
                err = exc.errors(include_url=False)[0]
                loc = [p for p in err["loc"] if not (isinstance(p, str) and p.startswith("function-"))]
                message = "unknown field" if err["type"] == "extra_forbidden" else err["msg"]
                raise ComponentError(message, _dotted((*path[1:], *loc)) or None) from None
            raise ConfigError(_problems(exc, where, path, entry)) from None

    def _entry(self, kind: str, block: Mapping[str, Any], where: Locator | None, path: tuple) -> Entry:
        name = block.get("type")
        if not isinstance(name, str) or not name:
            message = f"name the {kind}: type: <registered name>"
            if where is None:
                raise ComponentError(message, _dotted((*path[1:], "type")))
            raise ConfigError(where.problem((*path, "type"), message))
        try:
            return self.entry(kind, name, where, path)
        except KeyError as exc:  # only without ``where``
            raise ComponentError(exc.args[0], _dotted((*path[1:], "type"))) from None

    # --- building --------------------------------------------------------------------------

    def build(
        self, kind: str, block: Mapping[str, Any], context: Context,
        where: Locator | None = None, path: tuple | None = None,
        built: Mapping[str, Any] | None = None, **overrides: Any,
    ) -> Any:
        """Validate ``block`` and construct the component with ``context``.

        ``built`` (kind → component) are the components built before it, whose capabilities
        the component's ``requires`` names (default: the context's plant)."""
        path = (kind,) if path is None else tuple(path)
        entry, params = self.params(kind, block, context, where, path)
        self.check_requires(entry, {"plant": context.plant, **(built or {})}, where, path)
        return self.construct(entry, params, context, where, path, **overrides)

    def construct(
        self, entry: Entry, params: Params, context: Context,
        where: Locator | None = None, path: tuple = (), **overrides: Any,
    ) -> Any:
        """``entry.cls(params, context)``, its errors sorted by whose fault they are."""
        try:
            return entry.cls(params, context, **overrides)
        except (ConfigError, PluginError):
            raise
        except ComponentError as exc:
            parts = [int(p) if p.isdigit() else p for p in exc.field.split(".")] if exc.field else []
            field = (*path, *parts)
            if where is None:
                raise ComponentError(str(exc), _dotted(field[1:]) or None) from None
            raise ConfigError(where.problem(field, str(exc))) from None
        except FileNotFoundError as exc:  # a path from the config that is not there
            if where is None:
                raise ComponentError(str(exc)) from None
            raise ConfigError(where.problem(path, f"{entry.kind} {entry.name!r}: {exc}")) from None
        except ImportError as exc:
            raise PluginError(
                entry.kind, entry.name, entry.distribution, "build", f"{type(exc).__name__}: {exc}",
                "a package it needs is not installed or fails to import; the bundled plugins' "
                "dependencies: pip install 'chatmpc[all]'",
            ) from exc
        except Exception as exc:
            raise PluginError(
                entry.kind, entry.name, entry.distribution, "build", f"{type(exc).__name__}: {exc}"
            ) from exc

    def check_requires(
        self, entry: Entry, built: Mapping[str, Any], where: Locator | None = None, path: tuple = (),
    ) -> None:
        """Every capability ``entry.cls.requires`` names, of the components in ``built``.

        A kind not built yet is not checked here (check again once it is)."""
        for other_kind, protocol in entry.cls.requires.items():
            other = built.get(other_kind)
            if other is None or isinstance(other, protocol):
                continue
            other_name = _name_of(self.registry, other_kind, other)
            message = (f"{entry.name} needs {capability_text(protocol)}; "
                       f"{other_kind} {other_name!r} has none")
            if where is None:
                raise ComponentError(message, "type")
            raise ConfigError(where.problem((*path, "type"), message))


def _name_of(registry: Registry, kind: str, component: Any) -> str:
    entries = [e for e in registry.all() if e.kind == kind]
    for e in entries:
        if type(component) is e.cls:
            return e.name
    for e in entries:  # a class that picks a subclass of itself for what it is built with
        if isinstance(component, e.cls):
            return e.name
    return type(component).__name__


def _problems(exc: ValidationError, where: Locator, path: tuple, entry: Entry) -> list[Problem]:
    from chatmpc_core.config.loading import problems_from

    fields = ", ".join(sorted(entry.cls.Params.model_fields)) or "none"
    out = []
    for p in problems_from(exc, where, path):  # type: ignore[arg-type]  # only .problem is used
        if p.message == "unknown field" and p.field and p.field.count(".") == len(path):
            p = Problem(f"{p.message} (fields of {entry.name!r}: {fields})", p.file, p.line, p.field)
        out.append(p)
    return out


def describe(entry: Entry) -> dict[str, Any]:
    """What ``chatmpc describe`` shows of a component: summary, requirements and every field of
    its Params model with type, default, bounds and description (JSON-ready)."""
    from pydantic_core import PydanticUndefined, to_jsonable_python

    fields = []
    for name, info in entry.cls.Params.model_fields.items():
        if info.default_factory is not None:
            default, required = info.default_factory(), False
        else:
            default, required = info.default, info.default is PydanticUndefined
        bounds = {}
        for meta in info.metadata:
            for key in ("gt", "ge", "lt", "le", "min_length", "max_length", "multiple_of"):
                value = getattr(meta, key, None)
                if value is not None:
                    bounds[key] = value
        fields.append({
            "name": name,
            "type": _type_name(info.annotation),
            "required": required,
            "default": None if required else to_jsonable_python(default, fallback=repr),
            "bounds": to_jsonable_python(bounds, fallback=repr),
            "description": info.description or "",
        })
    requires = {k: capability_text(p) for k, p in entry.cls.requires.items()}
    return {
        "kind": entry.kind, "name": entry.name, "plugin": entry.plugin,
        "distribution": entry.distribution, "class": f"{entry.cls.__module__}.{entry.cls.__qualname__}",
        "summary": entry.summary, "requires": requires, "fields": fields,
    }


def _type_name(annotation: Any) -> str:
    if isinstance(annotation, type) and not getattr(annotation, "__args__", None):
        return annotation.__name__
    text = str(annotation)
    for prefix in ("typing.", "pathlib.", "collections.abc."):
        text = text.replace(prefix, "")
    return text


_default: list[ComponentBuilder] = []
_lock = threading.Lock()


def default_builder() -> ComponentBuilder:
    """The builder of components built outside an experiment (a context without ``builder``):
    one registry per process, loaded on first use."""
    with _lock:
        if not _default:
            _default.append(ComponentBuilder(load_registry()))
        return _default[0]


__all__ = ["ComponentBuilder", "Locator", "default_builder", "describe"]


provide_default_builder(default_builder)
