"""The simulator's frames for whoever wants them: a live view, and the record's video.

A plant that renders (``Plant.render``) is asked for a frame only when a frame is wanted: by a
listener whose ``frames_hz`` is above zero (at most that often, in wall time: the live console
asks for 5 a second; a slow renderer's frames are spaced so that they take at most a fifth of
the wall time: after a frame that took 150 ms the next live one waits 600 ms) and by the record when ``output.video`` is on (every few steps, see
:mod:`chatmpc_core.records.video`); when both are due at one step they share the frame. Frames
are asked for on the control thread, since simulators are rarely thread-safe. A plant that
answers None is not asked again in that trial; one that raises, or answers something that is not
an H×W×3 image, is not asked again in the run (a ``render_error`` event says why); physics
goes on either way.
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np

from chatmpc_core.records.video import TrialVideo
from chatmpc_core.records.writer import FileRecord


class FrameTap:
    """Asks the plant for frames when the listener or the video wants one."""

    def __init__(self, plant, output, listener_hz: float, record,
                 on_error: Callable[[str], None]) -> None:
        self.plant = plant
        self.period = 1.0 / listener_hz if listener_hz and listener_hz > 0 else None
        self.video_on = bool(output.video) and isinstance(record, FileRecord)
        self.output, self.record, self.on_error = output, record, on_error
        self.broken = False
        self.video: TrialVideo | None = None
        self._silent = False
        self._last = -float("inf")
        self._cost = 0.0  # wall seconds the last frame took

    def start(self) -> None:
        """A trial starts (the plant was just reset)."""
        self._silent = False
        self._last = -float("inf")
        if self.video_on:
            self.video = TrialVideo(self.plant.dt, self.output.video_fps, self.output.video_width)
            if not self.broken and (frame := self._render()) is not None:
                self.video.add(frame)  # the trial's first picture: the plant just reset

    def step(self, step: int) -> np.ndarray | None:
        """After control step ``step``: the frame for the listener when one is due for it (the
        video takes its own when due)."""
        if self.broken or self._silent or (self.period is None and self.video is None):
            return None
        now = time.perf_counter()
        live = self.period is not None and now - self._last >= max(self.period, 4 * self._cost)
        film = self.video is not None and self.video.due(step)
        if not (live or film):
            return None
        frame = self._render()
        self._cost = time.perf_counter() - now
        if frame is None:
            return None
        if film:
            self.video.add(frame)
        if live:
            self._last = now
            return frame
        return None

    def _render(self) -> np.ndarray | None:
        try:
            frame = self.plant.render()
        except Exception as exc:  # a view must not stop the loop
            return self._fail(f"{type(exc).__name__}: {exc}")
        if frame is None:
            self._silent = True
            return None
        frame = np.asarray(frame)
        if frame.ndim != 3 or frame.shape[2] not in (3, 4) or frame.dtype != np.uint8:
            return self._fail(f"render() must return an H×W×3 uint8 image, not {frame.dtype} {frame.shape}")
        return np.array(frame[:, :, :3])  # a copy: a renderer may reuse its buffer

    def _fail(self, message: str) -> None:
        self.broken = True
        self.on_error(message)
        return None

    def finish(self, trial: int) -> tuple[str | None, str | None]:
        """Write the trial's video; (its path in the record, None) or (None, why there is none)."""
        video, self.video = self.video, None
        if video is None:
            return None, None
        data = video.gif()
        if data is None:
            return None, "the plant gave no frames (it does not render)"
        rel = f"videos/trial_{trial:02d}.gif"
        with self.record.open(rel, "wb") as f:
            f.write(data)
        return rel, None
