"""The interpreter A = extractor f_int + updater f_up, with θ's history, undo, reset and questions.

The interpreter trusts no component: a prompt longer than ``max_prompt_chars`` is refused, the
extractor runs on its own thread within ``time_budget_s`` (a stuck call is abandoned and its late
answer never read), its marker is checked (known parameter names, signs -1, 0, +1) and so is θ
after the update (finite, within its bounds). Whatever goes wrong, the prompt is answered
"not understood" with the reason, recorded in ``error``, and θ stays as it was.

An extractor that cannot tell its options apart answers with a clarification: θ stays, the reply
is the question, and the person's next words ("more", "the second", or a sentence meaning one
option) pick an option, whose marker is then applied. Anything else drops the question.
"""

from __future__ import annotations

import math
import numbers
import re
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

from chatmpc_core.api.interfaces import (
    Clarification,
    Intent,
    IntentExtractor,
    Option,
    ParameterSpec,
    ParameterUpdater,
    UpdaterState,
)
from chatmpc_core.language import targets as standing
from chatmpc_core.language.intents import pick_option

_UNDO = re.compile(r"^\s*(please\s+)?(undo|undo that|undo the last( change)?|go back|revert)\W*$", re.I)
_RESET = re.compile(r"^\s*(please\s+)?(reset|reset (everything|all|it)|start over|back to defaults?)\W*$", re.I)

DEFAULT_TIME_BUDGET_S = 5.0
DEFAULT_MAX_PROMPT_CHARS = 500

Describer = Callable[[str, float, float], "str | None"]
"""``describe_change(name, before, after)``: a θ change in the world's terms, or None."""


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
    question: str | None = None
    """The question asked back (θ unchanged), when the extractor could not decide."""
    options: tuple[dict, ...] = ()
    """The question's options: {label, marker} each."""
    answered_question: str | None = None
    """The earlier question this prompt answered, when it did."""
    targets: dict = field(default_factory=dict)  # standing requests after it (language.targets)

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
            "question": self.question,
            "options": [dict(o) for o in self.options],
            "answered_question": self.answered_question,
            "targets": self.targets,
        }


class _Refused(Exception):
    """A component's answer the interpreter will not use; the message says why."""


@dataclass
class Interpreter:
    extractor: IntentExtractor
    updater: ParameterUpdater
    specs: Sequence[ParameterSpec]
    history: list[UpdaterState] = field(default_factory=list)
    time_budget_s: float | None = None
    """Longest wait for the extractor per prompt; None: the extractor's own ``time_budget_s``
    attribute if it has one, else 5 s."""
    max_prompt_chars: int = DEFAULT_MAX_PROMPT_CHARS
    describe_change: Describer | None = None
    """The controller's describer of a θ change (``Controller.describe_change``), if any."""
    pending: Clarification | None = None
    """The question asked last and not answered yet."""

    def __post_init__(self) -> None:
        if self.time_budget_s is None:
            own = self.extractor.time_budget_s
            self.time_budget_s = float(own) if own else DEFAULT_TIME_BUDGET_S
        if not self.history:
            self.history = [self.updater.initial(self.specs)]
        self._bounds = {s.name: s for s in self.specs}

    @property
    def state(self) -> UpdaterState:
        return self.history[-1]

    @property
    def theta(self) -> dict[str, float]:
        return dict(self.state.theta)

    def reset(self) -> None:
        """Back to θ0 and η0, forgetting every prompt (and an open question)."""
        self.history = [self.history[0]]
        self.pending = None

    # --- one prompt --------------------------------------------------------------------------

    def interpret(self, prompt: str) -> Interpretation:
        """Extract the intent of ``prompt`` and update θ. Never raises: any failure of a
        component means 'not understood', the reason in ``error``, and nothing changes."""
        start = time.perf_counter()
        before = self.theta
        try:
            return self._interpret(str(prompt), before, start)
        except Exception as exc:  # the control loop must outlive any component
            return self._failed(str(prompt), before, start, f"{type(exc).__name__}: {exc}")

    def _interpret(self, prompt: str, before: dict, start: float) -> Interpretation:
        if len(prompt) > self.max_prompt_chars:
            self.pending = None
            return self._failed(
                prompt, before, start,
                f"prompt too long ({len(prompt)} characters; at most {self.max_prompt_chars})",
                reply=f"That message is too long ({len(prompt)} characters; please keep it under "
                f"{self.max_prompt_chars}); nothing changed.",
            )
        if _UNDO.match(prompt):
            self.pending = None
            return self._command(prompt, "undo", before, start)
        if _RESET.match(prompt):
            self.pending = None
            return self._command(prompt, "reset", before, start)
        asked, self.pending = self.pending, None
        try:
            intent = self._extract(prompt)
        except _Refused as exc:
            intent, error = Intent.not_understood(prompt), str(exc)
        else:
            error = None
        option = self._answer(asked, prompt, intent) if asked is not None else None
        if option is not None:
            return self._apply(
                prompt, before, start, dict(option.marker), head=option.label, name=option.label,
                confidence=1.0, answered=asked.question,
            )
        if error:
            return self._failed(prompt, before, start, error)
        if intent.clarification is not None:
            self.pending = intent.clarification
            return Interpretation(
                prompt=prompt,
                intent=None,
                marker={s.name: 0 for s in self.specs},
                confidence=_finite(intent.confidence),
                understood=False,
                theta_before=before,
                theta_after=self.theta,
                reply=intent.clarification.question,
                latency_ms=(time.perf_counter() - start) * 1e3,
                question=intent.clarification.question,
                options=tuple({"label": o.label, "marker": dict(o.marker)} for o in intent.clarification.options),
            )
        if not intent.understood:
            return self._failed(prompt, before, start, None, confidence=_finite(intent.confidence))
        marker = {k: int(v) for k, v in intent.marker.items() if v}
        head = intent.description or (intent.name or "Understood")
        return self._apply(prompt, before, start, marker, head, intent.name, _finite(intent.confidence),
                           targets=dict(intent.targets or {}))

    def _answer(self, asked: Clarification, prompt: str, intent: Intent) -> Option | None:
        """The option ``prompt`` picks: a sentence the extractor reads as one option's marker, or
        short answer words; None when the person moved on to something else."""
        if intent.understood and intent.marker:
            said = {k: v for k, v in intent.marker.items() if v}
            return next((o for o in asked.options if {k: v for k, v in o.marker.items() if v} == said), None)
        return pick_option(asked, prompt)

    def _apply(
        self, prompt, before, start, marker: dict[str, int], head: str, name, confidence: float,
        answered: str | None = None, targets: dict | None = None,
    ) -> Interpretation:
        error, previous = None, self.state
        if marker or targets:
            try:
                self.history.append(self._checked_update(marker, targets))
            except _Refused as exc:
                error = str(exc)
        after = self.theta
        said = standing.prompt_reply(previous, self.state, targets or {}) if not error else None
        if error:
            reply = f"Sorry, I could not apply that ({error}); nothing changed."
        elif before == after and not said:
            limits = ", ".join(
                f"θ_{k} is at its {'upper' if marker[k] > 0 else 'lower'} bound {_fmt(after[k])}"
                for k in marker
            ) or "this updater keeps no standing requests"
            reply = f"{head}: {limits}; nothing changed."
        else:
            reply = f"{head}: {self._changes(before, after)}" + (f"; {said}." if said else "")
        return Interpretation(
            prompt=prompt,
            intent=name if not error else None,
            marker={s.name: (marker.get(s.name, 0) if not error else 0) for s in self.specs},
            confidence=confidence,
            understood=not error,
            theta_before=before,
            theta_after=after,
            reply=reply,
            latency_ms=(time.perf_counter() - start) * 1e3,
            error=error,
            answered_question=answered,
            targets=standing.targets_dict(self.state),
        )

    def _failed(
        self, prompt, before, start, error: str | None, reply: str | None = None, confidence: float = 0.0
    ) -> Interpretation:
        if reply is None:
            reply = (
                f"Sorry, I could not interpret that ({error}); nothing changed." if error
                else "Sorry, I did not understand that; nothing changed."
            )
        return Interpretation(
            prompt=prompt,
            intent=None,
            marker={s.name: 0 for s in self.specs},
            confidence=confidence,
            understood=False,
            theta_before=before,
            theta_after=self.theta,
            reply=reply,
            latency_ms=(time.perf_counter() - start) * 1e3,
            error=error,
        )

    # --- the components, checked --------------------------------------------------------------

    def _extract(self, prompt: str) -> Intent:
        """The extractor's answer within the time budget, checked; _Refused otherwise."""
        box: dict = {}
        done = threading.Event()

        def call() -> None:
            try:
                box["intent"] = self.extractor.extract(prompt)
            except BaseException as exc:  # noqa: BLE001 - reported, never raised in this thread
                box["error"] = exc
            finally:
                done.set()

        # A fresh daemon thread per prompt: a stuck call is abandoned (its late answer lands in
        # a box nobody reads) and neither blocks the next prompt nor the process's exit.
        threading.Thread(target=call, name="chatmpc-extract", daemon=True).start()
        if not done.wait(self.time_budget_s):
            raise _Refused(f"the intent extractor took too long (more than {self.time_budget_s:g} s)")
        if "error" in box:
            exc = box["error"]
            raise _Refused(f"{type(exc).__name__}: {exc}")
        intent = box.get("intent")
        if not isinstance(intent, Intent):
            raise _Refused(f"the extractor returned {type(intent).__name__}, not an Intent")
        if intent.understood:
            self._check_marker(intent.marker, "the extractor's marker")
        if why := standing.target_problem(intent.targets or {}, self._bounds):
            raise _Refused(why)
        if intent.clarification is not None:
            options = intent.clarification.options
            if len(options) < 2 or not isinstance(intent.clarification.question, str):
                raise _Refused("the extractor asked a question without two options")
            for o in options:
                self._check_marker(o.marker, f"option {o.label!r}")
        return intent

    def _check_marker(self, marker, what: str) -> None:
        if not isinstance(marker, dict):
            raise _Refused(f"{what} is {type(marker).__name__}, not a mapping")
        unknown = sorted(str(k) for k in marker if k not in self._bounds)
        if unknown:
            known = ", ".join(self._bounds) or "none"
            raise _Refused(f"{what} names unknown parameter(s) {', '.join(unknown)} (known: {known})")
        bad = {k: v for k, v in marker.items()
               if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v not in (-1, 0, 1)}
        if bad:
            raise _Refused(f"{what} has values other than -1, 0, +1: {bad}")

    def _checked_update(self, marker: dict[str, int], targets: dict | None = None, state=None) -> UpdaterState:
        try:  # ``state``: one the updater gave otherwise (after a trial), to be checked alone
            state = state if state is not None else (self.updater.update_with_targets(
                self.state, marker, targets) if targets else self.updater.update(self.state, marker))
        except Exception as exc:
            raise _Refused(f"the updater failed: {type(exc).__name__}: {exc}") from None
        theta = getattr(state, "theta", None)
        if not isinstance(theta, dict) or set(theta) != set(self._bounds):
            raise _Refused("the updater returned θ without the controller's parameters")
        for name, value in theta.items():
            spec = self._bounds[name]
            try:
                ok = math.isfinite(value) and spec.lower <= value <= spec.upper
            except TypeError:
                ok = False
            if not ok:
                raise _Refused(
                    f"the updater gave θ_{name} = {value}, not a finite number within "
                    f"[{spec.lower:g}, {spec.upper:g}]; update refused"
                )
        return state

    def after_trial(self, outcome: dict) -> Interpretation | None:
        """The updater's answer to a trial's outcome (standing requests), or None."""
        return standing.interpreter_after_trial(self, outcome, Interpretation)

    # --- answers -------------------------------------------------------------------------------

    def _command(self, prompt: str, command: str, before: dict, start: float) -> Interpretation:
        state_before = self.state
        if command == "undo" and len(self.history) > 1:
            self.history.pop()
            reply = "Undid the last change: " + self._changes(before, self.theta)
        elif command == "undo":
            reply = "Nothing to undo; nothing changed."
        elif len(self.history) > 1:
            self.reset()
            reply = "Back to the initial settings: " + self._changes(before, self.theta)
        else:
            reply = "Already at the initial settings; nothing changed."
        reply += standing.aside(state_before, self.state)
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
            targets=standing.targets_dict(self.state),
        )

    def _changes(self, before: dict, after: dict) -> str:
        moved = []
        for k in before:
            if before[k] == after[k]:
                continue
            text = f"θ_{k} {_fmt(before[k])} → {_fmt(after[k])}"
            said = self._describe(k, before[k], after[k])
            moved.append(f"{text} ({said})" if said else text)
        return ", ".join(moved) if moved else "nothing changed"

    def _describe(self, name: str, before: float, after: float) -> str | None:
        if self.describe_change is None:
            return None
        try:
            said = self.describe_change(name, before, after)
        except Exception:  # a description is a courtesy; its failure must not cost the reply
            return None
        return " ".join(said.split())[:200] if isinstance(said, str) and said.strip() else None


def _finite(value) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        return 0.0
    return value if math.isfinite(value) else 0.0


def _fmt(value: float) -> str:
    return f"{value:.3g}" if abs(value) < 1e-2 or abs(value) >= 1e3 else f"{value:.2f}"
