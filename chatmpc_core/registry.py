"""Find components through the ``chatmpc`` entry-point group, isolating broken plugins."""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass, field
from importlib.metadata import EntryPoint, entry_points
from types import ModuleType

import pluggy

from chatmpc_core import hookspecs

ENTRY_POINT_GROUP = "chatmpc"

# kind → hook that registers it. Adding a kind of plugin is one hookspec and one line here.
KINDS: dict[str, str] = {
    "plant": "register_plants",
    "controller": "register_controllers",
    "extractor": "register_extractors",
    "updater": "register_updaters",
    "user": "register_users",
    "llm_backend": "register_llm_backends",
}


@dataclass(frozen=True)
class Entry:
    kind: str
    name: str
    cls: type
    plugin: str
    distribution: str


@dataclass(frozen=True)
class Failure:
    plugin: str
    distribution: str
    reason: str


@dataclass
class Registry:
    entries: dict[str, dict[str, Entry]] = field(default_factory=lambda: {k: {} for k in KINDS})
    failures: list[Failure] = field(default_factory=list)

    def get(self, kind: str, name: str) -> Entry:
        """The entry for ``name``; KeyError with a message listing what exists."""
        try:
            return self.entries[kind][name]
        except KeyError:
            known = ", ".join(sorted(self.entries.get(kind, {}))) or "none"
            hint = ""
            if self.failures:
                failed = ", ".join(f.plugin for f in self.failures)
                hint = f" (plugins that failed to load: {failed})"
            raise KeyError(f"unknown {kind} {name!r}; registered: {known}{hint}") from None

    def names(self, kind: str) -> list[str]:
        return sorted(self.entries[kind])


def _distribution(ep: EntryPoint) -> str:
    dist = getattr(ep, "dist", None)
    return dist.name if dist is not None else "?"


def _allowed() -> set[str] | None:
    """``CHATMPC_PLUGINS=a,b`` loads only those entry points (empty: none)."""
    value = os.environ.get("CHATMPC_PLUGINS")
    if value is None:
        return None
    return {v.strip() for v in value.split(",") if v.strip()}


def load_registry(extra_plugins: tuple[tuple[str, ModuleType | object], ...] = ()) -> Registry:
    """Load every entry point of the group, then ask each plugin to register its components.

    A plugin whose import or registration fails is recorded in ``failures`` with the reason, and
    every other plugin keeps working. ``extra_plugins`` (name, module) are registered as well, as
    tests do with fakes.
    """
    registry = Registry()
    pm = pluggy.PluginManager(ENTRY_POINT_GROUP)
    pm.add_hookspecs(hookspecs)
    allowed = _allowed()

    plugins: list[tuple[str, str, object]] = []
    seen: set[str] = set()
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name in seen or (allowed is not None and ep.name not in allowed):
            continue
        seen.add(ep.name)
        dist = _distribution(ep)
        try:
            module = ep.load()
            pm.register(module, name=ep.name)
        except Exception as exc:  # a broken plugin must not take the others down
            registry.failures.append(Failure(ep.name, dist, f"import failed: {_reason(exc)}"))
            continue
        plugins.append((ep.name, dist, module))
    for name, module in extra_plugins:
        pm.register(module, name=name)
        plugins.append((name, getattr(module, "__name__", name), module))

    for plugin_name, dist, module in plugins:
        for kind, hook_name in KINDS.items():
            for impl in getattr(pm.hook, hook_name).get_hookimpls():
                if impl.plugin is not module:
                    continue
                try:
                    impl.function(register=_registrar(registry, kind, plugin_name, dist))
                except Exception as exc:
                    registry.failures.append(
                        Failure(plugin_name, dist, f"{hook_name} failed: {_reason(exc)}")
                    )
    return registry


def _registrar(registry: Registry, kind: str, plugin: str, dist: str):
    def register(name: str, cls: type) -> None:
        if not isinstance(name, str) or not name:
            raise ValueError(f"a {kind} name must be a non-empty string, got {name!r}")
        if not hasattr(cls, "Params"):
            raise TypeError(f"{kind} {name!r}: {cls!r} has no Params model")
        if name in registry.entries[kind]:
            other = registry.entries[kind][name]
            print(
                f"chatmpc: {kind} {name!r} from plugin {plugin!r} replaces the one from "
                f"{other.plugin!r}",
                file=sys.stderr,
            )
        registry.entries[kind][name] = Entry(kind, name, cls, plugin, dist)

    return register


def _reason(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"
