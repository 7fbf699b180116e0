"""Find components through the ``chatmpc`` entry-point group, isolating broken plugins.

Everything a plugin could get wrong without noticing is reported as a :class:`Failure` of that
plugin, by name and distribution, instead of silently doing nothing: a hook name that is not a
hook (``register_plant``), a hook function without ``@hookimpl``, a hook that registers nothing,
a class that is not a component of its kind, a ``Params`` model that lets unknown fields pass.
Two distributions registering the same name is a clash: using the bare name is an error that
names both, and ``name@distribution`` chooses one.
"""

from __future__ import annotations

import difflib
import os
from dataclasses import dataclass, field
from importlib.metadata import EntryPoint, entry_points
from types import ModuleType

import pluggy

from chatmpc_core.api import hookspecs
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
HOOKS = set(KINDS.values())

# Plugins registered by ``chatmpc_core.testing`` (without installing them):
# (name, module, distribution).
TEST_PLUGINS: list[tuple[str, object, str]] = []


def _bases() -> dict[str, type]:
    from chatmpc_core.api import interfaces
    from chatmpc_core.api import llm
    return {
        "plant": interfaces.Plant,
        "controller": interfaces.Controller,
        "extractor": interfaces.IntentExtractor,
        "updater": interfaces.ParameterUpdater,
        "user": interfaces.User,
        "llm_backend": llm.LLMBackend,
    }


@dataclass(frozen=True)
class Entry:
    kind: str
    name: str
    cls: type
    plugin: str
    distribution: str

    @property
    def qualified(self) -> str:
        """``name@distribution``: how a config names this entry when the name clashes."""
        return f"{self.name}@{self.distribution}"

    @property
    def summary(self) -> str:
        """The first paragraph of the class's own docstring, else of its module's ('' when none)."""
        import sys

        doc = vars(self.cls).get("__doc__") or getattr(sys.modules.get(self.cls.__module__), "__doc__", "") or ""
        paragraph = doc.strip().split("\n\n", 1)[0]
        return " ".join(line.strip() for line in paragraph.splitlines() if line.strip())


@dataclass(frozen=True)
class Failure:
    plugin: str
    distribution: str
    reason: str
    traceback: str = ""
    """The exception's traceback, if one was raised (shown with ``CHATMPC_DEBUG=1``)."""


def _norm(dist: str) -> str:
    return dist.lower().replace("_", "-").replace(".", "-")


@dataclass
class Registry:
    entries: dict[str, dict[str, Entry]] = field(default_factory=lambda: {k: {} for k in KINDS})
    """Names registered once, by kind."""
    clashes: dict[str, dict[str, list[Entry]]] = field(default_factory=lambda: {k: {} for k in KINDS})
    """Names registered by more than one plugin: usable only as ``name@distribution``."""
    failures: list[Failure] = field(default_factory=list)

    def get(self, kind: str, name: str) -> Entry:
        """The entry for ``name`` or ``name@distribution``; KeyError with a message that lists
        what exists (or, for a clash, who registered the name and how to choose)."""
        if kind not in self.entries:
            raise KeyError(f"unknown kind of component {kind!r}; kinds: {', '.join(KINDS)}")
        base, _, dist = name.partition("@")
        candidates = self.clashes[kind].get(base) or (
            [self.entries[kind][base]] if base in self.entries[kind] else []
        )
        if dist:
            chosen = [e for e in candidates if _norm(dist) in (_norm(e.distribution), _norm(e.plugin))]
            if len(chosen) == 1:
                return chosen[0]
            if candidates:
                have = ", ".join(e.qualified for e in candidates)
                raise KeyError(f"no {kind} {base!r} from {dist!r}; registered: {have}")
        elif len(candidates) == 1:
            return candidates[0]
        elif candidates:
            who = " and ".join(f"{e.distribution!r} (plugin {e.plugin!r})" for e in candidates)
            choose = " or ".join(f"type: {e.qualified}" for e in candidates)
            raise KeyError(f"{kind} {base!r} is registered by {who}; choose one: {choose}")
        known = ", ".join(self.names(kind)) or "none"
        hint = ""
        if self.failures:
            failed = "; ".join(f"{f.plugin} ({f.reason})" for f in self.failures)
            hint = f" (plugins that failed to load: {failed})"
        raise KeyError(f"unknown {kind} {name!r}; registered: {known}{hint}") from None

    def names(self, kind: str) -> list[str]:
        return sorted({*self.entries[kind], *self.clashes[kind]})

    def all(self) -> list[Entry]:
        """Every entry, clashing ones included, by kind then name."""
        out = []
        for kind in KINDS:
            out += sorted(self.entries[kind].values(), key=lambda e: e.name)
            for name in sorted(self.clashes[kind]):
                out += self.clashes[kind][name]
        return out

    def find(self, type_name: str) -> list[Entry]:
        """Entries matching ``kind/name``, ``name`` or ``name@distribution`` (any kind)."""
        kind, _, name = type_name.rpartition("/")
        kinds = [kind] if kind else list(KINDS)
        out = []
        for k in kinds:
            if k not in KINDS:
                continue
            try:
                out.append(self.get(k, name))
            except KeyError:
                base = name.partition("@")[0]
                if "@" not in name:
                    out += self.clashes[k].get(base, [])
        return out

    def _add(self, entry: Entry) -> None:
        kind, name = entry.kind, entry.name
        if name in self.clashes[kind]:
            self.clashes[kind][name].append(entry)
        elif name in self.entries[kind]:
            self.clashes[kind][name] = [self.entries[kind].pop(name), entry]
        else:
            self.entries[kind][name] = entry


# Module name → (plugin, distribution) of every plugin loaded in this process, so that a failure
# can be attributed to the plugin whose code raised it (see :func:`owner_of`).
_MODULES: dict[str, tuple[str, str]] = {}
_CLASSES: dict[type, Entry] = {}


def owner_of(module_name: str, obj: object = None) -> tuple[str, str, str | None] | None:
    """(plugin, distribution, component) of a loaded plugin's code, if ``module_name`` is one's."""
    if obj is not None:
        for cls in type(obj).__mro__:
            if cls in _CLASSES:
                e = _CLASSES[cls]
                return e.plugin, e.distribution, f"{e.kind} {e.name!r}"
    parts = module_name.split(".")
    for i in range(len(parts), 0, -1):
        hit = _MODULES.get(".".join(parts[:i]))
        if hit:
            return (*hit, None)
    return None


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
    tests do with fakes (see also :mod:`chatmpc_core.testing`).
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
        _MODULES.setdefault(ep.module, (ep.name, dist))
        try:
            module = ep.load()
        except Exception as exc:  # a broken plugin must not take the others down
            registry.failures.append(Failure(ep.name, dist, f"import failed: {_reason(exc)}", _tb(exc)))
            continue
        if _add_plugin(pm, registry, ep.name, dist, module):
            plugins.append((ep.name, dist, module))
    extras = [(n, m, getattr(m, "__name__", n)) for n, m in extra_plugins]
    for name, module, dist in (*extras, *TEST_PLUGINS):
        if pm.is_registered(module):  # installed as well: its entry point registered it
            continue
        _MODULES.setdefault(getattr(module, "__name__", name), (name, dist))
        if _add_plugin(pm, registry, name, dist, module):
            plugins.append((name, dist, module))

    # Hook implementations whose name is no hook (a misspelling such as ``register_plant``).
    while True:
        try:
            pm.check_pending()
            break
        except pluggy.PluginValidationError as exc:
            name = pm.get_name(exc.plugin) or "?"
            bad = [n for n in dir(exc.plugin) if n not in HOOKS and pm.parse_hookimpl_opts(exc.plugin, n)]
            dist = next((d for p, d, _ in plugins if p == name), "?")
            registry.failures.append(
                Failure(name, dist, "; ".join(_not_a_hook(n, marked=True) for n in bad) or str(exc))
            )
            pm.unregister(exc.plugin)
            plugins = [p for p in plugins if p[2] is not exc.plugin]

    for plugin_name, dist, module in plugins:
        for kind, hook_name in KINDS.items():
            for impl in getattr(pm.hook, hook_name).get_hookimpls():
                if impl.plugin is not module:
                    continue
                count = [0]
                try:
                    impl.function(register=_registrar(registry, kind, plugin_name, dist, count))
                except Exception as exc:
                    registry.failures.append(
                        Failure(plugin_name, dist, f"{hook_name} failed: {_reason(exc)}", _tb(exc))
                    )
                    continue
                if count[0] == 0:
                    registry.failures.append(Failure(
                        plugin_name, dist,
                        f"{hook_name} registered nothing (call register(name, cls) for each {kind})",
                    ))
    for entry in registry.all():
        _CLASSES.setdefault(entry.cls, entry)
    return registry


def _add_plugin(pm: pluggy.PluginManager, registry: Registry, name: str, dist: str, module) -> bool:
    """Register ``module`` with pluggy, reporting hook functions pluggy would silently ignore."""
    problems = []
    for attr in dir(module):
        if attr.startswith("_") or not callable(getattr(module, attr, None)):
            continue
        if pm.parse_hookimpl_opts(module, attr) is not None:
            continue
        if attr in HOOKS:
            problems.append(f"{attr} is not marked @hookimpl (from chatmpc_core import hookimpl), so it is never called")
        elif attr.startswith("register") and isinstance(getattr(module, attr), type(_add_plugin)):
            if difflib.get_close_matches(attr, HOOKS, n=1, cutoff=0.8):
                problems.append(_not_a_hook(attr, marked=False))
    try:
        pm.register(module, name=name)
    except Exception as exc:  # a hookimpl whose arguments do not match its hookspec
        registry.failures.append(Failure(name, dist, f"invalid hook: {_reason(exc)}", _tb(exc)))
        return False
    if problems:
        registry.failures.append(Failure(name, dist, "; ".join(problems)))
    elif not pm.get_hookcallers(module):
        registry.failures.append(Failure(name, dist, f"implements no chatmpc hook (hooks: {', '.join(sorted(HOOKS))})"))
    return True


def _not_a_hook(attr: str, marked: bool) -> str:
    close = difflib.get_close_matches(attr, HOOKS, n=1, cutoff=0.6)
    hint = f"; did you mean {close[0]}?" if close else f" (hooks: {', '.join(sorted(HOOKS))})"
    what = "is marked @hookimpl but is" if marked else "is"
    return f"{attr} {what} not a chatmpc hook{hint}"


def _registrar(registry: Registry, kind: str, plugin: str, dist: str, count: list[int]):
    def register(name: str, cls: type) -> None:
        count[0] += 1
        problem = _check(kind, name, cls)
        if problem:
            registry.failures.append(Failure(plugin, dist, f"{kind} {name!r} not registered: {problem}"))
            return
        registry._add(Entry(kind, name, cls, plugin, dist))

    return register


def _check(kind: str, name: object, cls: object) -> str | None:
    """Why ``cls`` cannot be registered as a ``kind`` called ``name`` (None: it can)."""
    from chatmpc_core.api.interfaces import Params

    if not isinstance(name, str) or not name or "@" in name or "/" in name:
        return f"a name must be a non-empty string without '@' or '/', got {name!r}"
    base = _bases()[kind]
    if not (isinstance(cls, type) and issubclass(cls, base)):
        return f"{cls!r} is not a subclass of {base.__module__.split('.')[0]}.{base.__name__}"
    params = getattr(cls, "Params", None)
    if not (isinstance(params, type) and issubclass(params, Params)):
        return f"its Params model {params!r} does not derive from chatmpc_core.Params"
    for model in (params, *_nested_models(params)):
        if model.model_config.get("extra") != "forbid":
            where = "its Params model" if model is params else "the model inside its Params"
            return (f"{where} {model.__name__} lets unknown fields pass "
                    f"(extra={model.model_config.get('extra')!r}); a misspelt field would be ignored")
    return None


def _nested_models(model: type, seen: set | None = None) -> list[type]:
    """Pydantic models used in the fields of ``model`` (through lists, unions, dicts...)."""
    from typing import get_args

    from pydantic import BaseModel

    seen = set() if seen is None else seen
    out: list[type] = []
    stack = [f.annotation for f in model.model_fields.values()]
    while stack:
        t = stack.pop()
        if isinstance(t, type) and issubclass(t, BaseModel):
            if t not in seen:
                seen.add(t)
                out.append(t)
                out += _nested_models(t, seen)
        else:
            stack.extend(get_args(t))
    return out


def _reason(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


def _tb(exc: BaseException) -> str:
    import traceback

    return "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
