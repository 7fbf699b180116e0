"""The configs and intents installed with the package, named ``chatmpc:PATH`` in configs.

``extends: chatmpc:navigation_base.yaml`` or ``intents: chatmpc:intents/navigation.yaml`` work
from any folder: they name files of the ``chatmpc_configs`` package (the repository's
``configs/`` folder, installed with the package, editable or not).
"""

from __future__ import annotations

from pathlib import Path

PREFIX = "chatmpc:"


def bundled(path: str | Path) -> Path | None:
    """The installed file ``path`` names when it is ``chatmpc:RELATIVE``; else None.

    The file need not exist (the caller reports a missing file with the name it was given)."""
    if not isinstance(path, str) or not path.startswith(PREFIX):
        return None
    relative = Path(path[len(PREFIX):].lstrip("/"))
    if ".." in relative.parts:
        return root() / "__outside__"  # never leaves the package: a name that is not there
    return root() / relative


def root() -> Path:
    """The folder of the bundled configs."""
    import chatmpc_configs

    return Path(chatmpc_configs.__file__).resolve().parent
