"""The top-level schema of an experiment config: environment, runtime, output, component blocks."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, Field, field_validator

from chatmpc_core.api.fields import SafeName
from chatmpc_core.api.interfaces import Params

# --- the top-level schema ------------------------------------------------------------------------


class ObstacleConfig(Params):
    name: str = Field(description="Name users call it by, e.g. 'vase'.")
    center: tuple[float, float] = Field(description="Centre (x, y) in metres.")
    radius: float = Field(gt=0, description="Radius in metres (the safety margin R).")
    recognized: bool = Field(True, description="Whether the controller's sensors know it.")


class EnvironmentConfig(Params):
    goal: tuple[float, float] = Field((0.0, 0.0), description="Goal position (x, y).")
    goal_tolerance: float = Field(0.1, gt=0, description="Goal reached within this distance.")
    obstacles: list[ObstacleConfig] = Field(default_factory=list)

    @field_validator("obstacles")
    @classmethod
    def _unique_names(cls, obstacles: list[ObstacleConfig]) -> list[ObstacleConfig]:
        names = [o.name for o in obstacles]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"obstacle names must be unique; repeated: {', '.join(dup)}")
        return obstacles


class RuntimeConfig(Params):
    trials: int = Field(1, ge=1, le=1_000_000, description="Episodes to run; users may speak between them.")
    max_steps: int = Field(300, ge=1, le=100_000_000, description="Control steps per trial at most.")
    stop_at_goal: bool = Field(True, description="End a trial when the goal is reached.")
    realtime: bool = Field(
        False,
        description="Pace the loop at one step per Δt of wall time; a prompt's update applies "
        "at the first step after it is ready. Off: simulated time, and an update applies at the "
        "step after its prompt (reproducible).",
    )
    reset_theta_each_trial: bool = Field(
        False, description="Start every trial from θ0 (independent trials) instead of carrying θ."
    )
    path_samples: int = Field(
        20, ge=2, le=10_000, description="Points per step on the continuous path for collision checks."
    )


class OutputConfig(Params):
    figures: bool = Field(True, description="Draw trajectory and θ figures (PNG).")
    invert_y: bool = Field(
        False, description="Draw y downwards (left-handed maps such as CARLA's, where headings turn clockwise)."
    )
    video: bool = Field(
        False, description="Save a short video of each trial from the simulator's frames "
        "(videos/trial_NN.gif; a plant that renders, and imageio: the sim extra)."
    )
    video_fps: float = Field(10.0, gt=0, le=60, description="Video frames per second of simulated time.")
    video_width: int = Field(480, ge=32, le=4096, description="Video width at most, in pixels.")

    @field_validator("video")
    @classmethod
    def _video_writer(cls, on: bool) -> bool:
        import importlib.util

        if on and importlib.util.find_spec("imageio") is None:
            raise ValueError("needs imageio to write videos: pip install 'chatmpc[sim]'")
        return on


class ComponentBlock(BaseModel):
    """``type`` names a registered component; the rest are its parameters."""

    model_config = {"extra": "allow", "frozen": True}
    type: str

    def params(self) -> dict[str, Any]:
        return dict(self.model_extra or {})


class ExperimentConfig(Params):
    name: SafeName = Field(
        "experiment", description="Name of the experiment: its record goes to runs/NAME-TIME (one folder name)."
    )
    description: str = ""
    seed: int = Field(0, ge=0, lt=2**63, description="Seed from which every component's randomness derives.")
    environment: EnvironmentConfig = Field(default_factory=EnvironmentConfig)
    plant: ComponentBlock
    controller: ComponentBlock
    extractor: ComponentBlock = ComponentBlock(type="regex")
    updater: ComponentBlock = ComponentBlock(type="additive")
    user: ComponentBlock = ComponentBlock(type="scripted")
    runtime: RuntimeConfig = Field(default_factory=RuntimeConfig)
    output: OutputConfig = Field(default_factory=OutputConfig)
