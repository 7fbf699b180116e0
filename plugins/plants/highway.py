"""highway-env's straight highway as the world of experiment B (``adapter: chatmpc_plugins.plants.highway:HighwayAdapter``).

The ego car is highway-env's own vehicle with continuous steering and acceleration
(``ContinuousAction``); highway-env integrates its kinematic bicycle with slip angle
β = atan(tan δ / 2), moves it along φ + β, checks collisions between the cars' rectangles and
sets its own ``crashed`` flag. The environment's obstacles of the experiment are put on the road
as highway-env objects at their centres, heading along the road: stopped vehicles (5 m × 2 m,
``obstacles_as: vehicle``) or road obstacles (2 m × 2 m, ``obstacles_as: obstacle``). The
perception that leaves the unrecognised ones out of the controller's obstacle list is the core's
``recognized: false``: the simulator has them all.

* state x = [x, y, φ, v] from highway-env's Kinematics observation of the ego car (absolute,
  not normalised; v = vx cos φ + vy sin φ), the layout ``mppi`` predicts with;
* u = [δ] (rad), the controller's steering; the speed is held by a PI loop in the adapter, as
  in the built-in ``bicycle`` plant, so the environment's action is [a / a_max, δ / δ_max];
* ``kinematic_model()``: Δt = 1 / policy_frequency, wheelbase = the car's length (5 m: for small
  δ highway-env's yaw rate v sin β / (L/2) is v δ / L), steer bound = highway-env's steering
  range. What it leaves out (the slip angle, the speed loop's transients, pushes on contact)
  is the model mismatch the controller meets;
* ``events()``: an obstacle whose highway-env ``crashed`` flag rises is reported in
  ``collided_with`` (a crash with anything else, e.g. traffic, as ``traffic``), and every
  obstacle's contact and how far the crash pushed it are in ``objects``.

Frame: highway-env's y axis points to the right of a car driving along +x and is drawn pointing
down, so, as in CARLA's map, a positive rotation turns right and the ``right_front`` disc
(φ + 0.2 rad) is on the right in the picture.
"""

from __future__ import annotations

import math
import os
from typing import Any, Literal

import numpy as np
from pydantic import Field, model_validator

from chatmpc_core import ComponentError, Params
from chatmpc_plugins.plants.bicycle import BicycleModel
from chatmpc_plugins.plants.gymnasium_plant import GymAdapter

LANE_WIDTH = 4.0
"""highway-env's lane width (m): lane i's centre line is y = 4 i."""
EGO_COLOR = (50, 200, 0)
SEEN_COLOR = (100, 200, 255)
UNSEEN_COLOR = (255, 170, 40)
CRASH_COLOR = (255, 100, 100)


class HighwayOptions(Params):
    lanes: int = Field(3, ge=1, le=10, description="Number of lanes (lane i's centre at y = 4 i m).")
    x0: float = Field(0.0, description="Initial x of the ego car (m, along the road).")
    y0: float = Field(4.0, description="Initial y of the ego car (m, to the right).")
    heading_deg: float = Field(0.0, description="Initial heading φ(0) in degrees (0: along the road).")
    initial_speed: float = Field(0.0, ge=0, le=40, description="Initial speed v(0) in m/s.")
    target_speed: float = Field(8.0, ge=0, le=40, description="Speed the PI loop holds (m/s).")
    kp: float = Field(2.0, ge=0, description="Proportional gain of the speed loop (1/s).")
    ki: float = Field(0.5, ge=0, description="Integral gain of the speed loop (1/s²).")
    max_accel: float = Field(5.0, gt=0, le=50, description="Acceleration range ±a_max (m/s²).")
    steer_bound: float = Field(math.pi / 4, gt=0, lt=math.pi / 2, description="Steering range ±δ_max (rad).")
    policy_frequency: int = Field(20, ge=1, le=1000, description="Control steps per second (Δt = 1/this).")
    simulation_frequency: int = Field(
        20, ge=1, le=1000, description="highway-env's integration steps per second (a multiple of policy_frequency)."
    )
    obstacles_as: Literal["vehicle", "obstacle"] = Field(
        "vehicle", description="Put the obstacles on the road as stopped vehicles or road obstacles."
    )
    traffic: int = Field(0, ge=0, le=100, description="Other vehicles driving on the road (highway-env's IDM cars).")
    screen_width: int = Field(720, ge=64, le=4096, description="Frame width in pixels.")
    screen_height: int = Field(200, ge=64, le=4096, description="Frame height in pixels.")
    scaling: float = Field(5.0, gt=0, le=100, description="Pixels per metre of the frame.")

    @model_validator(mode="after")
    def _frequencies(self) -> "HighwayOptions":
        if self.simulation_frequency % self.policy_frequency:
            raise ValueError("simulation_frequency must be a multiple of policy_frequency")
        return self


class HighwayAdapter(GymAdapter):
    """The ego car of ``highway-v0`` under ChatMPC's steering, the obstacles as road objects."""

    Options = HighwayOptions
    input_dim = 1

    def __init__(self, options: HighwayOptions, context) -> None:
        super().__init__(options, context)
        self.integral = 0.0
        self.objects: dict[str, Any] = {}
        self.start: dict[str, np.ndarray] = {}
        self.reported: set[str] = set()
        self.ego_crashed = False
        obstacles = context.environment.obstacles
        if any(o.name == "traffic" for o in obstacles):
            raise ComponentError("an obstacle of the environment may not be called 'traffic': the "
                                 "name stands for highway-env's other vehicles in collisions")

    def make_kwargs(self, make: dict[str, Any]) -> dict[str, Any]:
        o = self.options
        config = {
            "observation": {
                "type": "Kinematics", "features": ["x", "y", "heading", "vx", "vy"],
                "vehicles_count": 1, "absolute": True, "normalize": False, "clip": False,
            },
            "action": {
                "type": "ContinuousAction", "longitudinal": True, "lateral": True,
                "acceleration_range": [-o.max_accel, o.max_accel],
                "steering_range": [-o.steer_bound, o.steer_bound],
            },
            "lanes_count": o.lanes, "vehicles_count": o.traffic, "controlled_vehicles": 1,
            "initial_lane_id": None, "duration": 1e9, "offroad_terminal": False,
            "policy_frequency": o.policy_frequency, "simulation_frequency": o.simulation_frequency,
            "screen_width": o.screen_width, "screen_height": o.screen_height, "scaling": o.scaling,
            "centering_position": [0.3, 0.5], "show_trajectories": False,
        }
        config.update(make.get("config", {}))
        return {**make, "config": config}

    def dt(self, env) -> float:
        return 1.0 / float(env.unwrapped.config["policy_frequency"])

    def kinematic_model(self) -> BicycleModel:
        """The controller's model: the kinematic bicycle at the car's length, no slip."""
        from highway_env.vehicle.kinematics import Vehicle

        o = self.options
        return BicycleModel(1.0 / o.policy_frequency, float(Vehicle.LENGTH), o.steer_bound)

    # --- the episode ---------------------------------------------------------------------------

    def reset(self, env, seed):
        from highway_env.vehicle.kinematics import Vehicle
        from highway_env.vehicle.objects import Obstacle

        env.reset(seed=seed)
        sim, o = env.unwrapped, self.options
        ego = sim.vehicle
        ego.position = np.array([o.x0, o.y0], dtype=float)
        ego.heading = math.radians(o.heading_deg)
        ego.speed = o.initial_speed
        ego.on_state_update()
        ego.color = EGO_COLOR
        road = sim.road
        self.objects, self.start, self.reported = {}, {}, set()
        for ob in self.context.environment.obstacles:
            if o.obstacles_as == "vehicle":
                thing = Vehicle(road, [ob.center[0], ob.center[1]], heading=0.0, speed=0.0)
                road.vehicles.append(thing)
            else:
                thing = Obstacle(road, [ob.center[0], ob.center[1]], heading=0.0)
                road.objects.append(thing)
            thing.color = SEEN_COLOR if ob.recognized else UNSEEN_COLOR
            self.objects[ob.name] = thing
            self.start[ob.name] = thing.position.copy()
        self.integral = 0.0
        self.ego_crashed = False
        obs = sim.observation_type.observe()
        return obs, {"crashed": ego.crashed, "speed": ego.speed}

    def state(self, env, observation, info) -> np.ndarray:
        x, y, phi, vx, vy = (float(c) for c in np.asarray(observation, dtype=float)[0, :5])
        return np.array([x, y, phi, vx * math.cos(phi) + vy * math.sin(phi)])

    def action(self, u, x, env) -> np.ndarray:
        """[a / a_max, δ / δ_max]: the PI loop's acceleration (anti-windup as in ``bicycle``) and
        the controller's steering."""
        o = self.options
        delta = float(np.clip(np.ravel(u)[0], -o.steer_bound, o.steer_bound))
        error = o.target_speed - float(x[3])
        raw = o.kp * error + o.ki * self.integral
        accel = min(max(raw, -o.max_accel), o.max_accel)
        if accel == raw or error * raw < 0:
            self.integral += error / o.policy_frequency
        return np.array([accel / o.max_accel, delta / o.steer_bound], dtype=np.float32)

    def events(self, env, observation, reward, terminated, truncated, info) -> dict:
        hit = [name for name, thing in self.objects.items() if thing.crashed and name not in self.reported]
        self.reported.update(hit)
        ego = env.unwrapped.vehicle
        if ego.crashed and not self.ego_crashed and not hit:
            hit = ["traffic"]
        self.ego_crashed = self.ego_crashed or bool(ego.crashed)
        for thing in (ego, *self.objects.values()):
            if thing.crashed:
                thing.color = CRASH_COLOR
        objects = {
            name: {
                "contact": bool(thing.crashed),
                "displacement_m": float(np.linalg.norm(thing.position - self.start[name])),
                "toppled": False,
            }
            for name, thing in self.objects.items()
        }
        return {"collided_with": hit, "objects": objects}

    def render(self, env):
        """highway-env's frame. Without a display SDL's ``offscreen`` driver draws it; with its
        ``dummy`` driver highway-env skips drawing altogether, so the viewer is switched on."""
        os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")
        frame = env.render()
        viewer = env.unwrapped.viewer
        if viewer is not None and not viewer.enabled:
            viewer.enabled = True
            frame = env.render()
        return frame

    def position(self, x):
        return np.asarray(x[:2], dtype=float)

    def heading(self, x):
        return float(x[2])
