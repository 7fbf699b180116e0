"""Steering a run from other threads (:class:`RunControl`) and watching it (:class:`RunListener`,
:class:`StepFrame`). A console, a served page or a test holds a ``RunControl`` and a listener and
passes them to :func:`chatmpc_core.runtime.session.run_session` (or :class:`chatmpc_core.runtime.runner.Runner`).

The methods without a leading underscore may be called from any thread; those with one are the
runner's side.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass
from typing import Callable

from chatmpc_core.language.interpreter import Interpretation

__all__ = ["RunControl", "RunListener", "StepFrame"]


class RunControl:
    """Steers a running :class:`Runner`; every method may be called from any thread.

    ``hold_between_trials``: the runner waits before each trial (still interpreting prompts
    said meanwhile) until :meth:`start`, :meth:`next_trial` or :meth:`stop`."""

    SPEED_RANGE = (0.25, 4.0)

    def __init__(self, hold_between_trials: bool = False, speed: float = 1.0) -> None:
        self._cond = threading.Condition()
        self.hold_between_trials = hold_between_trials
        self._speed = self._clamp(speed)
        self._paused = False
        self._go = False
        self._request: str | None = None  # "user" (next trial) or "restart", for the trial now
        self._stop = False
        self._said: deque[tuple[str, str]] = deque()
        self._trial = 0
        self._step = 0
        self._state = "waiting"

    # what a console, a page or a test calls

    def start(self) -> None:
        """Let the next trial begin (when holding between trials)."""
        with self._cond:
            self._go = True
            self._cond.notify_all()

    def pause(self) -> None:
        with self._cond:
            self._paused = True
            self._cond.notify_all()

    def resume(self) -> None:
        with self._cond:
            self._paused = False
            self._cond.notify_all()

    def set_speed(self, factor: float) -> float:
        """Real-time pacing at one step per Δt / factor, factor clamped to 0.25…4; returns it."""
        with self._cond:
            self._speed = self._clamp(factor)
            self._cond.notify_all()
            return self._speed

    def next_trial(self) -> None:
        """End the current trial now (``ended_by: "user"``), or start the next when holding."""
        with self._cond:
            if self._state in ("running", "paused"):
                self._request = "user"
            else:
                self._go = True
            self._cond.notify_all()

    def restart_trial(self) -> None:
        """Abandon the current trial and run the same trial again from x0, θ as it is now."""
        with self._cond:
            if self._state in ("running", "paused"):
                self._request = "restart"
                self._cond.notify_all()

    def stop(self) -> None:
        """End the run cleanly after the current step; the record completes."""
        with self._cond:
            self._stop = True
            self._cond.notify_all()

    def say(self, text: str, source: str = "console") -> None:
        """A prompt said now: submitted at the next control step during a trial (recorded as a
        ``prompt`` event), interpreted at once between trials."""
        with self._cond:
            self._said.append((str(text), str(source)))
            self._cond.notify_all()

    # status

    @property
    def paused(self) -> bool:
        return self._paused

    @property
    def speed(self) -> float:
        return self._speed

    @property
    def trial(self) -> int:
        return self._trial

    @property
    def step(self) -> int:
        return self._step

    @property
    def state(self) -> str:
        """'waiting' (before or between trials), 'running', 'paused' or 'finished'."""
        with self._cond:
            if self._state == "running" and self._paused:
                return "paused"
            return self._state

    @property
    def stopping(self) -> bool:
        return self._stop

    # what the runner calls

    @classmethod
    def _clamp(cls, factor: float) -> float:
        lo, hi = cls.SPEED_RANGE
        factor = float(factor)
        return 1.0 if math.isnan(factor) else min(max(factor, lo), hi)

    def _enter(self, state: str, trial: int | None = None, step: int | None = None) -> None:
        with self._cond:
            self._state = state
            self._trial = self._trial if trial is None else trial
            self._step = self._step if step is None else step
            if state == "running":
                self._request = None

    def _at_step(self, step: int) -> None:
        self._step = step

    def _take_said(self) -> list[tuple[str, str]]:
        if not self._said:  # the loop's fast path: nothing said, no lock taken
            return []
        with self._cond:
            out = list(self._said)
            self._said.clear()
            return out

    def _take_request(self) -> str | None:
        if self._request is None and not self._stop:
            return None
        with self._cond:
            if self._stop:
                return "stop"
            request, self._request = self._request, None
            return request

    def _wait_paused(self, serve: Callable[[list[tuple[str, str]]], None]) -> bool:
        """Block while paused (and no request is pending), serving what is said meanwhile;
        whether it waited."""
        waited = False
        if not self._paused:
            return waited
        with self._cond:
            while self._paused and not self._stop and self._request is None:
                said = list(self._said)
                self._said.clear()
                if said:
                    self._cond.release()
                    try:
                        serve(said)
                    finally:
                        self._cond.acquire()
                    continue
                waited = True
                self._cond.wait(0.25)
        return waited

    def _hold(self, serve: Callable[[list[tuple[str, str]]], None]) -> bool:
        """Wait for start/next/stop when holding, serving what is said; False on stop."""
        with self._cond:
            while self.hold_between_trials and not self._go and not self._stop:
                said = list(self._said)
                self._said.clear()
                if said:
                    self._cond.release()
                    try:
                        serve(said)
                    finally:
                        self._cond.acquire()
                    continue
                self._cond.wait(0.25)
            self._go = False
            return not self._stop


@dataclass
class StepFrame:
    """One control step as a live view sees it. The last frame of a trial (the final sample,
    after which no input is applied) has ``u`` None."""

    trial: int
    step: int
    time: float
    x: list[float]
    position: list[float]
    heading: float | None
    u: list[float] | None
    theta: dict[str, float]
    plan: list[list[float]] | None
    obstacles: list[dict]
    solve_time_ms: float
    fallback: str | None
    interval_ms: float | None
    """Wall time since the previous step's frame (None for a trial's first)."""


class RunListener:
    """Watches a run; every method is called on the control thread and must not block. A
    listener that raises is reported once as a ``listener_error`` event and then ignored for
    that method.

    ``frames_hz`` above zero asks for the simulator's frames (a plant whose ``render`` gives
    them) at most that often: each comes to ``on_image`` as an H×W×3 uint8 array, the listener's
    to keep (see :mod:`chatmpc_core.runtime.frames`)."""

    frames_hz: float = 0.0

    def on_trial_start(self, trial: int, theta: dict, x0: list[float]) -> None: ...
    def on_step(self, frame: StepFrame) -> None: ...
    def on_interpretation(self, trial: int, step: int | None, result: Interpretation) -> None: ...
    def on_trial_end(self, stats: dict) -> None: ...
    def on_run_end(self, summary: dict) -> None: ...
    def on_event(self, kind: str, data: dict) -> None: ...
    def on_image(self, trial: int, step: int, image) -> None: ...
