"""How a sweep names things: canonical JSON of inputs, digests, dotted keys, where a value came
from."""

from __future__ import annotations

import copy
import hashlib
import json
from typing import Any, Iterable

import numpy as np
from pydantic import ValidationError

from chatmpc_core.api.errors import Problem
from chatmpc_core.config.loading import RawConfig, problems_from

def canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)


KEY_DIGITS = 12
"""Significant digits of the numbers a run's key and seed are made from."""


def round_significant(values: Any, digits: int = KEY_DIGITS) -> np.ndarray:
    """``values`` rounded to ``digits`` significant digits (0, ±inf and NaN kept as they are)."""
    a = np.array(values, dtype=float)
    ok = np.isfinite(a) & (a != 0)
    scale = 10.0 ** (digits - 1 - np.floor(np.log10(np.abs(a[ok]))))
    a[ok] = np.rint(a[ok] * scale) / scale
    return a


def digest(text: str) -> bytes:
    return hashlib.sha256(text.encode()).digest()


class Locator:
    """Places a problem in a block at the line that set it: the block's own or the defaults'."""

    def __init__(self, raw: RawConfig, index: int | None, grid_keys: Iterable[str] = ()) -> None:
        self.raw, self.index, self.grid = raw, index, [tuple(k.split(".")) for k in grid_keys]

    def path(self, loc: tuple) -> tuple:
        for key in self.grid:
            if tuple(loc[: len(key)]) == key:
                return self._prefer(("grid", ".".join(key)))
        return self._prefer(tuple(loc))

    def _prefer(self, loc: tuple) -> tuple:
        if self.index is not None:
            inner = ("blocks", self.index, *loc)
            if any(inner[:n] in self.raw.locations for n in range(3, len(inner) + 1)):
                return inner
        return loc

    def problem(self, loc: tuple, message: str) -> Problem:
        return self.raw.problem(self.path(loc), message)

    def problems(self, exc: ValidationError, prefix: tuple = ()) -> list[Problem]:
        return problems_from(exc, self, prefix)  # type: ignore[arg-type]  # only .problem is used


def set_dotted(data: dict, key: str, value: Any) -> None:
    parts = key.split(".")
    target = data
    for part in parts[:-1]:
        nxt = target.get(part)
        if not isinstance(nxt, dict):
            nxt = target[part] = {}
        target = nxt
    target[parts[-1]] = copy.deepcopy(value)


def short(value: Any) -> str:
    if isinstance(value, dict) and "type" in value:
        rest = ",".join(f"{k}={short(v)}" for k, v in value.items() if k != "type")
        return f"{value['type']}({rest})" if rest else str(value["type"])
    if isinstance(value, dict):
        return "{" + ",".join(f"{k}:{short(v)}" for k, v in value.items()) + "}"
    return json.dumps(value) if not isinstance(value, str) else value
