"""Field types shared by every config schema: finite numbers, safe names, confined paths.

Every ``Params`` model refuses NaN and ±inf in its float fields (``allow_inf_nan=False`` on the
base); a field that means "no bound" uses :data:`Bound`, which takes ±inf but never NaN.

* :data:`SafeName` — a name that becomes a folder (a run's ``name``, a sweep's): one path
  component, no separators, no ``..``, not absolute, nothing hidden; also
  :func:`check_safe_name` for code that is not a pydantic model.
* :data:`ConfigPath` — a file a config names (intents, templates, …): non-empty, and confined to
  the allowed roots of the config that names it (see :func:`confine`).
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Annotated, Any, Iterable

from pydantic import AfterValidator, BeforeValidator, Field, ValidationInfo

FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
"""A float that is neither NaN nor ±inf (what every ``Params`` float is by default)."""


def _not_nan(value: float) -> float:
    if math.isnan(value):
        raise ValueError("must be a number (NaN is not allowed)")
    return value


Bound = Annotated[float, Field(allow_inf_nan=True), AfterValidator(_not_nan)]
"""A bound: a finite float, or ±inf for none (``.inf`` / ``-.inf`` in YAML); never NaN."""


# --- names that become folders -------------------------------------------------------------------

NAME_MAX = 120
_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.+=,@-]*")


def check_safe_name(name: str) -> str:
    """``name`` if it can be one folder name inside an output folder; ValueError saying why not."""
    if not isinstance(name, str) or not name:
        raise ValueError("a name must be a non-empty string")
    if len(name) > NAME_MAX:
        raise ValueError(f"a name is at most {NAME_MAX} characters (got {len(name)})")
    if "/" in name or "\\" in name or "\x00" in name:
        raise ValueError("a name must not contain path separators (it names one folder)")
    if name in (".", "..") or ".." in name:
        raise ValueError("a name must not contain '..'")
    if not _NAME.fullmatch(name):
        raise ValueError(
            "a name may use letters, digits and _ . + = , @ - only, and must not start with '.' or '-'"
        )
    return name


SafeName = Annotated[str, AfterValidator(check_safe_name)]
"""A name used as one folder (``runs/NAME-…``): letters, digits and ``_ . + = , @ -``."""


# --- paths a config names --------------------------------------------------------------------------


class PathNotAllowed(ValueError):
    """A config names a file outside the folders it may read."""


def is_within(path: Path, roots: Iterable[Path]) -> bool:
    """Whether ``path`` (symbolic links resolved) lies in one of ``roots`` (resolved too)."""
    real = Path(path).resolve()
    for root in roots:
        r = Path(root).resolve()
        if real == r or r in real.parents:
            return True
    return False


def confine(path: Path, roots: Iterable[Path] | None) -> Path:
    """``path`` if it lies inside one of ``roots`` (after following links); PathNotAllowed else.

    ``roots`` None means no confinement (library use). The message names the path, never its
    contents, and tells how to allow it."""
    path = Path(path)
    if roots is None:
        return path
    roots = tuple(roots)
    if is_within(path, roots):
        return path
    shown = ", ".join(str(r) for r in roots) or "none"
    raise PathNotAllowed(
        f"{path} is outside the folders a config may read ({shown}); "
        "pass --allow-path DIR to allow another folder"
    )


def _nonempty(value: Any) -> Any:
    if isinstance(value, Path):
        value = str(value)
    if value is None or (isinstance(value, str) and not value.strip()):
        raise ValueError("must be a path to a file, not empty")
    return value


def _confined(value: Any, info: ValidationInfo) -> Any:
    context = (info.context or {}).get("context") if isinstance(info.context, dict) else None
    roots = getattr(context, "roots", None)
    if context is not None and roots is not None:
        confine(context.resolve(value), roots)
    return value


ConfigPath = Annotated[str, BeforeValidator(_nonempty), AfterValidator(_confined)]
"""A file a config names, relative to that config (or ``chatmpc:NAME``, a bundled one), kept as
the text given, for ``Context.resolve``: non-empty and inside the allowed roots."""


__all__ = [
    "Bound",
    "ConfigPath",
    "FiniteFloat",
    "NAME_MAX",
    "PathNotAllowed",
    "SafeName",
    "check_safe_name",
    "confine",
    "is_within",
]
