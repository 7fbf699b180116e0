"""What a trial did: distances, collisions, solve times, how it ended; and the trajectory schema.

The runtime feeds a :class:`TrialStats` one sample per control step (the plant's position) and
one continuous path per step (the plant's motion between two samples); the summary and the
``trial_end`` event are its :meth:`TrialStats.as_dict`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from chatmpc_core.api.interfaces import Environment, Obstacle

ENDINGS = ("goal", "max_steps", "user", "stop", "error")
"""How a trial ends: at the goal, after ``max_steps``, ``RunControl.next_trial()``,
``RunControl.stop()``, or an error (a plant state that is not finite, a controller that keeps
failing)."""


class ObstacleField:
    """The environment's obstacles as arrays, for distances from positions and paths."""

    def __init__(self, obstacles: Sequence[Obstacle]) -> None:
        self.names = [o.name for o in obstacles]
        self.centers = np.array([o.center for o in obstacles], dtype=float).reshape(-1, 2)
        self.radii = np.array([o.radius for o in obstacles], dtype=float)

    def distances(self, position: np.ndarray) -> np.ndarray:
        """Distance from ``position`` to each obstacle's centre."""
        if not len(self.radii):
            return np.zeros(0)
        return np.linalg.norm(self.centers - position, axis=1)

    def path_distances(self, path: np.ndarray) -> np.ndarray:
        """Smallest distance from the points of ``path`` (n, 2) to each obstacle's centre."""
        if not len(self.radii):
            return np.zeros(0)
        return np.linalg.norm(path[:, None, :] - self.centers[None, :, :], axis=2).min(axis=0)


@dataclass
class TrialStats:
    """What a trial did, accumulated step by step."""

    index: int
    prompts: list[str]
    theta: dict[str, float]
    obstacles: list[str]
    radii: dict[str, float] = field(default_factory=dict)
    steps: int = 0
    reached_goal: bool = False
    min_distance: dict[str, float] = field(default_factory=dict)
    min_path_distance: dict[str, float] = field(default_factory=dict)
    collided_with: set[str] = field(default_factory=set)
    solve_times: list[float] = field(default_factory=list)
    fallbacks: int = 0
    prompts_during: list[str] = field(default_factory=list)
    positions: list[np.ndarray] = field(default_factory=list)
    complete: bool = False
    final_theta: dict[str, float] = field(default_factory=dict)
    controller_obstacles: list[dict] = field(default_factory=list)
    ended_by: str | None = None
    error: str | None = None
    objects: dict[str, dict] = field(default_factory=dict)
    video: str | None = None

    @classmethod
    def start(cls, index: int, prompts: list[str], theta: dict, environment: Environment) -> "TrialStats":
        obstacles = environment.obstacles
        return cls(index, list(prompts), dict(theta), [o.name for o in obstacles],
                   {o.name: o.radius for o in obstacles})

    def sample(self, position: np.ndarray, distances: np.ndarray) -> None:
        """One sample of the plant's position, with its distances to the obstacles' centres."""
        self.positions.append(np.asarray(position, dtype=float).copy())
        for name, d in zip(self.obstacles, distances):
            self.min_distance[name] = min(self.min_distance.get(name, np.inf), float(d))
            if d < self.radii[name]:
                self.collided_with.add(name)

    def path(self, distances: np.ndarray) -> None:
        """The smallest distances of one step's continuous path to the obstacles' centres."""
        for name, d in zip(self.obstacles, distances):
            self.min_path_distance[name] = min(self.min_path_distance.get(name, np.inf), float(d))
            if d < self.radii[name]:
                self.collided_with.add(name)

    def simulator(self, events: Any) -> None:
        """What the plant's simulator said about a step (``Plant.events``): the obstacles it says
        were hit join the collisions, the objects' outcomes (cumulative) replace the last ones.
        ValueError for anything but that shape."""
        if events is None:
            return
        if not isinstance(events, Mapping):
            raise ValueError(f"events() must return a dict or None, not {type(events).__name__}")
        hit = events.get("collided_with") or []
        if isinstance(hit, str) or not all(isinstance(n, str) for n in hit):
            raise ValueError(f"events()['collided_with'] must be a list of names, not {hit!r}")
        self.collided_with.update(hit)
        objects = events.get("objects")
        if objects is None:
            return
        if not isinstance(objects, Mapping):
            raise ValueError("events()['objects'] must map object names to their outcome")
        out = {}
        for name, o in objects.items():
            if not isinstance(o, Mapping):
                raise ValueError(f"events()['objects'][{name!r}] must be a dict")
            moved = float(o.get("displacement_m", 0.0))
            out[str(name)] = {"contact": bool(o.get("contact", False)),
                              "displacement_m": moved if math.isfinite(moved) else None,
                              "toppled": bool(o.get("toppled", False))}
        self.objects = out

    def stepped(self, solve_time_ms: float, fallback: bool) -> None:
        self.steps += 1
        self.solve_times.append(solve_time_ms)
        self.fallbacks += bool(fallback)

    def finish(self, ended_by: str, reached_goal: bool, theta: dict, controller_obstacles: list[dict]) -> None:
        self.ended_by = ended_by
        self.reached_goal = reached_goal
        self.complete = ended_by != "error"
        self.final_theta = dict(theta)
        self.controller_obstacles = controller_obstacles

    def as_dict(self) -> dict:
        times = np.asarray(self.solve_times) if self.solve_times else np.zeros(1)
        return {
            "index": self.index,
            "prompts": self.prompts,
            "prompts_during": self.prompts_during,
            "theta": self.theta,
            "theta_final": self.final_theta,
            "reached_goal": self.reached_goal,
            "collided": bool(self.collided_with),
            "collided_with": sorted(self.collided_with),
            "min_distance": self.min_distance,
            "min_path_distance": self.min_path_distance,
            "min_clearance": {k: v - self.radii[k] for k, v in self.min_path_distance.items()},
            "steps": self.steps,
            "solve_time_ms": {
                "median": float(np.median(times)),
                "p90": float(np.percentile(times, 90)),
                "max": float(times.max()),
            },
            "fallbacks": self.fallbacks,
            "controller_obstacles": self.controller_obstacles,
            "ended_by": self.ended_by,
            "error": self.error,
            "complete": self.complete,
            **({"objects": self.objects} if self.objects else {}),
            **({"video": self.video} if self.video else {}),
        }


def obstacle_dicts(obstacles: Sequence[Obstacle]) -> list[dict]:
    """Obstacles as the record and the listeners see them."""
    return [
        {"name": o.name, "center": [float(c) for c in o.center], "radius": float(o.radius),
         "recognized": bool(o.recognized)}
        for o in obstacles
    ]


class TrajectorySchema:
    """The columns of ``trajectories/trial_NN.csv``: one row per control step.

    ``step, time, x0..x{n-1}, px, py, u0..u{m-1}, theta_NAME..., solve_time_ms, fallback``
    (``fallback`` is empty when the controller's own answer was applied)."""

    def __init__(self, state_dim: int, input_dim: int, names: Sequence[str]) -> None:
        self.names = list(names)
        self.columns = [
            "step", "time", *[f"x{i}" for i in range(state_dim)], "px", "py",
            *[f"u{i}" for i in range(input_dim)], *[f"theta_{n}" for n in self.names],
            "solve_time_ms", "fallback",
        ]

    def row(self, step: int, time: float, x, position, u, theta: dict, solve_time_ms: float,
            fallback: str | None) -> list:
        return [step, round(time, 6), *np.asarray(x).tolist(), *np.asarray(position).tolist(),
                *np.asarray(u).tolist(), *[theta[n] for n in self.names],
                round(solve_time_ms, 4), fallback or ""]


def _plan_points(plan) -> list[list[float]] | None:
    """A controller's predicted positions as [[x, y], ...], or None if it gave none usable."""
    if plan is None:
        return None
    try:
        points = np.asarray(plan, dtype=float)
    except (TypeError, ValueError):
        return None
    return points.tolist() if points.ndim == 2 and points.shape[1] == 2 and _finite(points) else None


def _finite(values) -> bool:
    return bool(np.isfinite(np.asarray(values, dtype=float)).all())


def _describe(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"
