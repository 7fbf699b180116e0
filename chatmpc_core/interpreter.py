"""The interpreter A = extractor f_int + updater f_up, with θ's history, undo and reset."""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, field
from typing import Sequence

from chatmpc_core.interfaces import (
    Intent,
    IntentExtractor,
    ParameterSpec,
    ParameterUpdater,
    UpdaterState,
)

_UNDO = re.compile(r"^\s*(please\s+)?(undo|undo that|undo the last( change)?|go back|revert)\W*$", re.I)
_RESET = re.compile(r"^\s*(please\s+)?(reset|reset (everything|all|it)|start over|back to defaults?)\W*$", re.I)


@dataclass(frozen=True)
class Interpretation:
    """One prompt's path through the interpreter, as recorded and as answered."""

    prompt: str
    intent: str | None
    marker: dict[str, int]
    confidence: float
    understood: bool
    theta_before: dict[str, float]
    theta_after: dict[str, float]
    reply: str
    command: str | None = None
    """'undo' or 'reset' when the prompt was one of those, else None."""
    latency_ms: float = 0.0
    error: str | None = None

    @property
    def changed(self) -> bool:
        return self.theta_after != self.theta_before

    def as_dict(self) -> dict:
        return {
            "prompt": self.prompt,
            "intent": self.intent,
            "marker": self.marker,
            "confidence": self.confidence,
            "understood": self.understood,
            "command": self.command,
            "theta_before": self.theta_before,
            "theta_after": self.theta_after,
            "reply": self.reply,
            "latency_ms": round(self.latency_ms, 3),
            "error": self.error,
        }


@dataclass
class Interpreter:
    extractor: IntentExtractor
    updater: ParameterUpdater
    specs: Sequence[ParameterSpec]
    history: list[UpdaterState] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not self.history:
            self.history = [self.updater.initial(self.specs)]

    @property
    def state(self) -> UpdaterState:
        return self.history[-1]

    @property
    def theta(self) -> dict[str, float]:
        return dict(self.state.theta)

    def reset(self) -> None:
        """Back to θ0 and η0, forgetting every prompt."""
        self.history = [self.history[0]]

    def interpret(self, prompt: str) -> Interpretation:
        """Extract the intent of ``prompt`` and update θ. Never raises on a bad extractor:
        an extractor error means 'not understood' and nothing changes."""
        start = time.perf_counter()
        before = self.theta
        if _UNDO.match(prompt):
            return self._command(prompt, "undo", before, start)
        if _RESET.match(prompt):
            return self._command(prompt, "reset", before, start)
        error = None
        try:
            intent = self.extractor.extract(prompt)
        except Exception as exc:  # a failing extractor must not stop the control loop
            intent, error = Intent.not_understood(prompt), f"{type(exc).__name__}: {exc}"
        marker = {k: int(v) for k, v in intent.marker.items() if v} if intent.understood else {}
        if marker:
            self.history.append(self.updater.update(self.state, marker))
        after = self.theta
        return Interpretation(
            prompt=prompt,
            intent=intent.name if intent.understood else None,
            marker={s.name: marker.get(s.name, 0) for s in self.specs},
            confidence=float(intent.confidence),
            understood=bool(intent.understood),
            theta_before=before,
            theta_after=after,
            reply=self._reply(intent, marker, before, after, error),
            latency_ms=(time.perf_counter() - start) * 1e3,
            error=error,
        )

    def _command(self, prompt: str, command: str, before: dict, start: float) -> Interpretation:
        if command == "undo" and len(self.history) > 1:
            self.history.pop()
            reply = "Undid the last change: " + _changes(before, self.theta)
        elif command == "undo":
            reply = "Nothing to undo; nothing changed."
        elif len(self.history) > 1:
            self.reset()
            reply = "Back to the initial settings: " + _changes(before, self.theta)
        else:
            reply = "Already at the initial settings; nothing changed."
        return Interpretation(
            prompt=prompt,
            intent=None,
            marker={s.name: 0 for s in self.specs},
            confidence=1.0,
            understood=True,
            theta_before=before,
            theta_after=self.theta,
            reply=reply,
            command=command,
            latency_ms=(time.perf_counter() - start) * 1e3,
        )

    def _reply(self, intent: Intent, marker: dict, before: dict, after: dict, error) -> str:
        if error:
            return f"Sorry, I could not interpret that ({error}); nothing changed."
        if not intent.understood:
            return "Sorry, I did not understand that; nothing changed."
        head = intent.description or (intent.name or "Understood")
        if before == after:
            limits = ", ".join(
                f"θ_{name} is at its {'upper' if marker[name] > 0 else 'lower'} bound "
                f"{_fmt(after[name])}"
                for name in marker
            )
            return f"{head}: {limits}; nothing changed."
        return f"{head}: {_changes(before, after)}"


def _fmt(value: float) -> str:
    return f"{value:.3g}" if abs(value) < 1e-2 or abs(value) >= 1e3 else f"{value:.2f}"


def _changes(before: dict, after: dict) -> str:
    moved = [f"θ_{k} {_fmt(before[k])} → {_fmt(after[k])}" for k in before if before[k] != after[k]]
    return ", ".join(moved) if moved else "nothing changed"
