"""The ``gymnasium`` plant on real simulators: highway-env (experiment B) and Gymnasium's Pendulum.

No stand-ins: every test steps the real environment. Kept short (a few hundred steps at most).
"""

import math

import numpy as np
import pytest
from conftest import CONFIGS

from chatmpc_core import KinematicModelPlant, LinearModelPlant
from chatmpc_core.api.errors import ConfigError
from chatmpc_core.api.interfaces import Context, Environment, Obstacle
from chatmpc_core.runtime.experiment import load_experiment

from chatmpc_plugins.plants.gymnasium_plant import GymnasiumParams, GymnasiumPlant

HIGHWAY = "chatmpc_plugins.plants.highway:HighwayAdapter"


def highway(obstacles=(), render=False, **options) -> GymnasiumPlant:
    env = Environment(obstacles=tuple(obstacles), goal=(200.0, 4.0), goal_tolerance=2.0)
    params = GymnasiumParams(env_id="highway-v0", modules=["highway_env"], adapter=HIGHWAY,
                             options=options, render=render, seed=3)
    return GymnasiumPlant(params, Context(environment=env, seed=0))


def pendulum(**options) -> GymnasiumPlant:
    params = GymnasiumParams(env_id="Pendulum-v1", dt=0.05, seed=1, options=options)
    return GymnasiumPlant(params, Context())


def test_highway_state_action_and_the_controllers_model():
    plant = highway(x0=10.0, y0=4.0, heading_deg=5.0, initial_speed=8.0, target_speed=8.0)
    x = plant.reset()
    np.testing.assert_allclose(x, [10.0, 4.0, math.radians(5.0), 8.0], atol=1e-5)
    assert plant.dt == pytest.approx(0.05) and plant.input_dim == 1
    assert isinstance(plant, KinematicModelPlant) and not isinstance(plant, LinearModelPlant)
    model = plant.kinematic_model()
    assert (model.dt, model.wheelbase, model.steer_bound) == pytest.approx((0.05, 5.0, math.pi / 4))
    # Steering left (negative δ) turns the heading down; the simulator integrates with slip.
    for _ in range(10):
        x = plant.step(np.array([-0.3]))
    assert x[2] < math.radians(5.0) - 0.2
    assert x[3] == pytest.approx(8.0, abs=0.05)  # the PI loop holds the set point
    plant.close()


def test_highway_one_step_model_mismatch_is_real_but_small():
    """The controller's kinematic bicycle against highway-env's slip model, one step ahead."""
    plant = highway(initial_speed=8.0, target_speed=8.0)
    model = plant.kinematic_model()
    x = plant.reset()
    errors = []
    for k in range(60):
        delta = 0.3 * math.sin(k / 6)
        px, py, phi, v = x
        predicted = np.array([px + v * model.dt * math.cos(phi), py + v * model.dt * math.sin(phi)])
        x = plant.step(np.array([delta]))
        errors.append(float(np.linalg.norm(x[:2] - predicted)))
    # highway-env moves the car along φ + β (β = atan(tan δ / 2)): a few centimetres per step.
    assert 1e-3 < max(errors) < 0.1
    plant.close()


@pytest.mark.parametrize("kind", ["vehicle", "obstacle"])
def test_highway_reports_its_own_crash_flag_and_then_holds(kind):
    rec = Obstacle("parked", (30.0, 4.0), 2.5, True)
    far = Obstacle("far", (300.0, 8.0), 2.5, False)
    plant = highway([rec, far], initial_speed=8.0, target_speed=8.0, obstacles_as=kind)
    plant.reset()
    hits, k = [], 0
    while not hits and k < 200:
        plant.step(np.zeros(1))
        hits = (plant.events() or {}).get("collided_with", [])
        k += 1
    assert hits == ["parked"], f"driving straight into the parked {kind} must crash"
    # highway-env's rectangles touch: a 5 m car's nose at 2.5 m (a car) or 1 m (a road obstacle).
    gap = {"vehicle": 5.0, "obstacle": 3.5}[kind]
    assert plant.x[0] == pytest.approx(30.0 - gap, abs=0.5)
    events = plant.events()
    assert events["objects"]["parked"]["contact"] is True
    assert events["objects"]["far"] == {"contact": False, "displacement_m": 0.0, "toppled": False}
    # The crash ended highway-env's episode: the plant holds the last state, reports nothing new.
    held = plant.step(np.zeros(1))
    np.testing.assert_array_equal(plant.step(np.array([0.5])), held)
    assert plant.events() is None
    # A reset starts a new episode with the scene in place again.
    assert plant.reset()[0] == pytest.approx(0.0)
    plant.step(np.zeros(1))
    assert plant.events()["collided_with"] == []
    plant.close()


def test_highway_frames_only_when_rendering_is_on():
    plant = highway([Obstacle("parked", (20.0, 4.0), 2.5, False)], render=True,
                    screen_width=320, screen_height=120)
    plant.reset()
    frame = plant.render()
    assert frame.shape == (120, 320, 3) and frame.dtype == np.uint8
    assert frame.std() > 5  # the road, its lines and the cars, not a blank surface
    plant.close()
    quiet = highway(render=False)
    quiet.reset()
    assert quiet.render() is None
    quiet.close()


def test_highway_frames_under_sdls_dummy_driver(monkeypatch):
    # highway-env's viewer switches itself off under SDL's dummy driver; the adapter turns it on.
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    plant = highway([Obstacle("parked", (20.0, 4.0), 2.5, False)], render=True)
    plant.reset()
    assert plant.render().std() > 5
    plant.close()


def test_the_yaml_adapter_on_pendulum():
    """Observation indices, an affine action and a linear model given in YAML alone."""
    plant = pendulum(position=[1, 0], heading=None, action_scale=[2.0])
    x = plant.reset()
    assert x.shape == (3,) and plant.input_dim == 1
    assert not isinstance(plant, LinearModelPlant)
    # The pendulum's tip (sin θ, cos θ) is its position in the plane.
    np.testing.assert_allclose(plant.position(x), [x[1], x[0]])
    x1 = plant.step(np.array([0.5]))  # torque 1.0 = 2 · 0.5
    assert not np.allclose(x1, x)
    assert plant.events() is None and plant.heading(x1) is None
    frame = plant.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    plant.close()
    assert plant.render() is None  # closed: no simulator to draw
    assert plant.reset().shape == (3,)  # a closed plant opens its simulator again on reset
    plant.close()
    linear = pendulum(state=[0, 1], linear_model={"A": [[1, 0], [0, 1]], "B": [[0], [0.1]]})
    assert isinstance(linear, LinearModelPlant)
    A, B = linear.linear_model()
    assert A.shape == (2, 2) and B.shape == (2, 1)
    assert linear.reset().shape == (2,)
    linear.close()


def test_same_seed_same_world_across_plants():
    a, b = pendulum(), pendulum()
    np.testing.assert_array_equal(a.reset(), b.reset())
    np.testing.assert_array_equal(a.step(np.array([0.2])), b.step(np.array([0.2])))
    # The second reset is seeded differently from the first (each trial its own episode).
    assert not np.array_equal(a.reset(), pendulum().reset())


@pytest.mark.parametrize(
    "override, field, words",
    [
        ("plant.env_id=highwy-v0", "plant.env_id", ["unknown Gymnasium environment", "highway-v0"]),
        ("plant.modules=[no_such_module_xyz]", "plant.modules[0]", ["cannot import", "no_such_module_xyz"]),
        ("plant.adapter=chatmpc_plugins.plants.highway:Nothing", "plant.adapter", ["not a GymAdapter"]),
        ("plant.adapter=no.such.module:Adapter", "plant.adapter", ["cannot import"]),
        ("plant.options.lanes=0", "plant.options.lanes", ["greater than or equal to 1"]),
        ("plant.options.lanse=3", "plant.options.lanse", ["unknown field"]),
        ("plant.options.simulation_frequency=30", "plant.options", ["multiple of policy_frequency"]),
        ("plant.dt=0.1", "plant.dt", ["differs from the environment's 0.05"]),
        # The adapter gives a kinematic model, not a linear one: the capability check says so.
        ("controller.type=cbf_mpc", "controller.type", ["needs a plant with a linear model", "plant 'gymnasium' has none"]),
    ],
)
def test_bad_plant_blocks_name_the_field(override, field, words):
    with pytest.raises(ConfigError) as err:
        load_experiment(CONFIGS / "highway_case1.yaml", [override])
    text = str(err.value)
    assert field in text, text
    for word in words:
        assert word in text, text


def test_the_yaml_adapter_checks_its_fields():
    with pytest.raises(Exception, match="give 2 numbers"):
        pendulum(input_dim=2, action_scale=[1.0])
    with pytest.raises(Exception, match="A must be square"):
        pendulum(linear_model={"A": [[1, 0]], "B": [[0]]})
    with pytest.raises(Exception, match="give Δt"):
        GymnasiumPlant(GymnasiumParams(env_id="Pendulum-v1"), Context())
