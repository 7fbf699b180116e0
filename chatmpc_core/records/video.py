"""A short video of each trial from the simulator's frames (``output.video``): an animated GIF.

Frames are taken every ``round(1 / (video_fps · Δt))`` control steps, shrunk by a whole factor
(block means) to at most ``video_width`` pixels across, and kept in memory until the trial ends; past
:data:`MAX_FRAMES` every second frame is dropped and frames are taken half as often, so a long
trial still fits (at a lower frame rate). The GIF plays in simulated time and is written with
imageio (the ``sim`` extra) as ``videos/trial_NN.gif`` inside the record's folder, through the
record's own safe ``open``.
"""

from __future__ import annotations

import math

import numpy as np

MAX_FRAMES = 400
"""Frames kept per trial at most (then thinned, see the module's docstring)."""


class TrialVideo:
    """The frames of one trial, and its GIF."""

    def __init__(self, dt: float, fps: float, width: int) -> None:
        self.dt, self.width = float(dt), int(width)
        self.every = max(1, round(1.0 / (fps * self.dt)))
        self.frames: list[np.ndarray] = []

    def due(self, step: int) -> bool:
        return step % self.every == 0

    def add(self, frame: np.ndarray) -> None:
        f = np.asarray(frame)
        small = _shrink(f[:, :, :3], max(1, math.ceil(f.shape[1] / self.width)))
        if self.frames and small.shape != self.frames[0].shape:
            return  # a frame of another size (a resized window): the video keeps the first size
        self.frames.append(small)
        if len(self.frames) > MAX_FRAMES:
            self.frames = self.frames[::2]
            self.every *= 2

    def gif(self) -> bytes | None:
        """The animated GIF (looping, one frame per ``every`` steps of simulated time), or None
        without frames."""
        if not self.frames:
            return None
        import imageio.v3 as iio

        duration_ms = self.every * self.dt * 1000.0
        return iio.imwrite("<bytes>", np.stack(self.frames), extension=".gif",
                           duration=duration_ms, loop=0)


def _shrink(frame: np.ndarray, k: int) -> np.ndarray:
    """``frame`` k times smaller each way, each pixel the mean of its k×k block (a thin line
    stays visible, where taking every k-th pixel may drop it)."""
    if k == 1:
        return np.ascontiguousarray(frame)
    h, w = frame.shape[0] // k * k, frame.shape[1] // k * k
    blocks = frame[:h, :w].reshape(h // k, k, w // k, k, frame.shape[2]).astype(np.uint16)
    return (blocks.sum(axis=(1, 3)) // (k * k)).astype(np.uint8)
