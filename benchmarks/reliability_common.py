"""What the reliability parts share: where the repository and its configs are."""

from __future__ import annotations

import os
import signal
from contextlib import contextmanager
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"
os.environ.setdefault("OMP_NUM_THREADS", "1")

# Configs that validate without model weights (the learned extractors' are loaded once, slowly).
FUZZ_BASES = (
    "navigation_env_a_regex.yaml",
    "navigation_env_b_regex.yaml",
    "driving_case1_regex.yaml",
    "driving_case2_regex.yaml",
)

HOSTILE_VALUES: tuple[Any, ...] = (
    float("nan"), float("inf"), float("-inf"), -1, 0, -(2**63), 2**64, 10**30, 1e308, -1e308,
    "", " ", "../../../escape", "/etc/passwd", "/dev/zero", "x" * 5000, "\x00", "é\u2028",
    None, True, [], {}, [1, 2, 3], [float("nan"), 1], {"a": 1}, {"type": "nope"}, 0.5, -0.5, "1e999",
)

TEXT_ATTACKS = (
    "tag_list", "tag_map", "tag_scalar", "alias_cycle", "alias_bomb", "deep", "not_utf8",
    "truncate", "merge_key", "huge_int", "tab_indent", "duplicate",
)


def _no_constant(name: str):
    raise ValueError(f"{name} is not JSON")


class Hang(Exception):
    pass


@contextmanager
def time_limit(seconds: int):
    """Raise Hang in the main thread after ``seconds`` (SIGALRM; POSIX)."""

    def fire(signum, frame):
        raise Hang(f"no answer within {seconds} s")

    old = signal.signal(signal.SIGALRM, fire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
