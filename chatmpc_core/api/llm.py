"""Language-model backends: the interface an ``llm_backend`` plugin implements.

A backend does two things with a prompt text: it rates continuations by their log-likelihood
(``score``) or picks one of a closed set of labels (``choose``). Extractors build on these and
never read free text from a model. Backends are registered through the ``register_llm_backends``
hook and built like every component, ``Backend(params, context)``.
"""

from __future__ import annotations

import math
import threading
import time
from abc import ABC
from typing import Any, Callable, ClassVar, Sequence

from chatmpc_core.api.interfaces import Component


class LLMError(RuntimeError):
    """The backend failed, or answered something that is not one of the allowed labels."""


class LLMTimeout(LLMError, TimeoutError):
    """The backend did not answer in time."""


class LLMBackend(Component, ABC):
    """A language model behind ``score`` and/or ``choose``.

    ``prompt`` is plain text. A backend with ``chat = True`` hands it to the model as one user
    message in the model's chat format, and a continuation is the start of the model's answer;
    otherwise a continuation is appended to the prompt text as it is.
    """

    can_score: ClassVar[bool] = True
    """Whether ``score`` works; a backend that can only pick labels sets it False."""
    chat: bool = False

    def score(
        self, prompt: str, continuations: Sequence[str], timeout_s: float | None = None
    ) -> list[float]:
        """Natural-log likelihood of each continuation after ``prompt``, summed over its tokens."""
        raise NotImplementedError(f"{type(self).__name__} cannot score continuations")

    def choose(self, prompt: str, labels: Sequence[str], timeout_s: float | None = None) -> str:
        """One of ``labels``: by default the one ``score`` rates highest."""
        scores = self.score(prompt, labels, timeout_s)
        return labels[max(range(len(labels)), key=scores.__getitem__)]

    def close(self) -> None:
        """Free what the backend holds (a model, connections)."""


class Deadline:
    """A point in time a backend's work must finish by; ``None`` seconds means never."""

    def __init__(self, seconds: float | None) -> None:
        self.at = math.inf if seconds is None else time.monotonic() + seconds

    def left(self) -> float:
        return self.at - time.monotonic()

    def check(self, what: str = "the language model") -> None:
        if self.left() <= 0:
            raise LLMTimeout(f"{what} did not answer in time")


def call_with_deadline(fn: Callable[..., Any], timeout_s: float | None, *args: Any, what: str = "the language model") -> Any:
    """``fn(*args)`` on a daemon thread; LLMTimeout if it has not returned after ``timeout_s``.

    The caller is never held longer, and a call that never returns neither blocks the next one
    nor keeps the process from exiting (the thread is a daemon; it ends when ``fn`` does)."""
    box: dict[str, Any] = {}

    def target() -> None:
        try:
            box["value"] = fn(*args)
        except BaseException as exc:  # handed to the caller
            box["error"] = exc

    thread = threading.Thread(target=target, name="chatmpc-llm", daemon=True)
    thread.start()
    thread.join(timeout_s)
    if thread.is_alive():
        raise LLMTimeout(f"{what} did not answer within {timeout_s:g} s")
    if "error" in box:
        raise box["error"]
    return box["value"]


def match_label(answer: str, labels: Sequence[str]) -> str:
    """The label an answer names exactly (letter case, and quotes, spaces and full stops
    around it, aside); LLMError otherwise. A constrained answer is checked, not interpreted."""
    cleaned = answer.strip(" \t\n\"'`.").lower()
    for label in labels:
        if cleaned == label.strip().lower():
            return label
    raise LLMError(f"the model answered {answer[:80]!r}, which is none of {list(labels)}")


__all__ = ["LLMBackend", "LLMError", "LLMTimeout", "Deadline", "call_with_deadline", "match_label"]
