"""Import paths of release 0.1 (one flat package) kept working: ``chatmpc_core.interfaces`` is
``chatmpc_core.api.interfaces``, and so on. Each old path is the very module object of its new
home (classes keep their identity); it warns once with a DeprecationWarning and goes away in 0.4
(docs/plugins.md, compatibility policy)."""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import warnings

from chatmpc_core.api.errors import PluginAPIDeprecation

MOVED = {
    "interfaces": "api.interfaces", "hookspecs": "api.hookspecs", "fields": "api.fields",
    "errors": "api.errors", "llm": "api.llm", 
    "registry": "config.registry", "builder": "config.builder", "experiment": "runtime.experiment",
    "resources": "api.resources",
    "intents": "language.intents", "interpreter": "language.interpreter",
    "updating": "language.updating", "evaluation": "language.evaluation",
    "simulated": "language.simulated", "theory": "language.theory",
    "control": "runtime.control", "session": "runtime.session", "trials": "runtime.trials",
    "chat": "runtime.chat",
    "record": "records.writer", "replay": "runtime.replay", "compare": "records.compare",
    "figures": "records.figures",
}
"""Old module (under ``chatmpc_core``) -> its new home. ``config``, ``runtime``, ``records`` and
``cli`` became packages of the same name that re-export what the old modules defined."""


class _Alias(importlib.abc.Loader):
    def __init__(self, old: str, new: str) -> None:
        self.old, self.new = old, new

    def create_module(self, spec):
        warnings.warn(
            f"{self.old} moved to {self.new}; the old path works until chatmpc 0.4 "
            f"(import from chatmpc_core or {self.new})",
            PluginAPIDeprecation, stacklevel=4,
        )
        module = importlib.import_module(self.new)
        self._own = (module.__spec__, module.__loader__)
        return module

    def exec_module(self, module) -> None:
        # The module ran under its new name already; the import system stamped the old name's
        # spec on it, which is put back so that the module still knows its real home.
        module.__spec__, module.__loader__ = self._own


class _Finder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path=None, target=None):
        package, _, leaf = fullname.rpartition(".")
        if package != "chatmpc_core" or leaf not in MOVED:
            return None
        new = f"chatmpc_core.{MOVED[leaf]}"
        return importlib.machinery.ModuleSpec(fullname, _Alias(fullname, new))


def install() -> None:
    if not any(isinstance(f, _Finder) for f in sys.meta_path):
        sys.meta_path.append(_Finder())
