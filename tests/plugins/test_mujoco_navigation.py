"""The MuJoCo plant of environment A: real MuJoCo physics, contacts, toppling, frames."""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from chatmpc_core import ComponentError, Context, Environment, Obstacle
from chatmpc_plugins.plants.mujoco_navigation import MujocoNavigation, MujocoNavigationParams

ENV_A = Environment(
    obstacles=(Obstacle("vase", (-1.0, -3.0), 0.5), Obstacle("toy", (-3.0, -1.0), 0.5)), goal=(0.0, 0.0)
)


def make(environment=ENV_A, context=None, **params) -> MujocoNavigation:
    return MujocoNavigation(MujocoNavigationParams(**params), context or Context(environment=environment))


def drive(plant, u, steps):
    """Apply a constant u; returns the states and every step's ``collided_with``."""
    states, hits = [], []
    for _ in range(steps):
        states.append(plant.step(np.asarray(u, dtype=float)))
        hits.append(plant.events()["collided_with"])
    return states, hits


def test_the_plugin_is_registered_and_its_module_imports_no_simulator():
    from chatmpc_core.config.registry import load_registry

    assert "mujoco_navigation" in load_registry().names("plant")
    code = "import sys, chatmpc_plugins.plants.mujoco_navigation; print('mujoco' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_a_free_step_is_the_zero_order_hold_double_integrator_and_the_euler_model_misses_half_u_dt2():
    u = np.array([1.0, -0.5])
    for model in ("euler", "exact"):
        plant = make(damping=0.0, model=model, x0=(-4.0, 2.0, 0.3, 0.1))
        x = plant.reset()
        x1 = plant.step(u)
        dt = plant.dt
        zoh = np.concatenate([x[:2] + x[2:] * dt + u * dt**2 / 2, x[2:] + u * dt])
        np.testing.assert_allclose(x1, zoh, atol=1e-3)
        A, B = plant.linear_model()
        predicted = A @ x + B @ u
        error = np.linalg.norm(predicted[:2] - x1[:2])
        if model == "euler":  # the paper's model: position moves by v·Δt only
            assert error == pytest.approx(np.linalg.norm(u) * dt**2 / 2, rel=0.05)
        else:
            assert error < 1e-3


def test_damping_slows_a_coasting_robot_exponentially():
    coasting = make(damping=0.5, x0=(-4.0, 2.0, 1.0, 0.0))
    coasting.reset()
    states, _ = drive(coasting, [0.0, 0.0], 5)  # 1 s
    assert states[-1][2] == pytest.approx(math.exp(-0.5), abs=0.01)
    frictionless = make(damping=0.0, x0=(-4.0, 2.0, 1.0, 0.0))
    frictionless.reset()
    assert drive(frictionless, [0.0, 0.0], 5)[0][-1][2] == pytest.approx(1.0, abs=1e-9)


def test_objects_start_at_their_obstacles_and_do_not_move_without_contact():
    env = Environment(obstacles=(Obstacle("vase", (2.0, 1.0), 0.5), Obstacle("toy", (-2.0, 3.0), 0.5)))
    plant = make(env, x0=(0.0, -2.0, 0.0, 0.0))
    plant.reset()
    pos = {n: plant.data.xpos[b][:2].tolist() for n, b in zip(plant.objects, plant._obj_body)}
    assert pos == {"vase": pytest.approx([2.0, 1.0]), "toy": pytest.approx([-2.0, 3.0])}
    _, hits = drive(plant, [-1.0, -0.3], 30)  # away from both, 6 s
    assert hits == [[]] * 30
    for name, o in plant.events()["objects"].items():
        assert o == {"contact": False, "displacement_m": pytest.approx(0.0, abs=1e-5), "toppled": False}, name
    assert max(plant.tilt_deg().values()) < 0.01


def test_driving_into_the_vase_knocks_it_over():
    plant = make(x0=(-2.2, -3.0, 0.0, 0.0))  # 1.2 m left of the vase, full thrust at it
    plant.reset()
    _, hits = drive(plant, [1.0, 0.0], 15)
    touched = [k for k, h in enumerate(hits) if h]
    assert touched and all(h in ([], ["vase"]) for h in hits)
    # Contact when the puck (radius 0.35) meets the belly (0.5): 0.35 m of travel, about 0.85 s.
    assert touched[0] == 4
    vase, toy = plant.events()["objects"]["vase"], plant.events()["objects"]["toy"]
    assert vase["contact"] and vase["toppled"] and vase["displacement_m"] > 0.1
    assert plant.tilt_deg()["vase"] > 45
    assert toy == {"contact": False, "displacement_m": pytest.approx(0.0, abs=1e-5), "toppled": False}


def test_a_gentle_nudge_rocks_the_vase_but_leaves_it_standing():
    plant = make(x0=(-2.2, -3.0, 0.0, 0.0))
    plant.reset()
    drive(plant, [0.1, 0.0], 40)
    vase = plant.events()["objects"]["vase"]
    assert vase["contact"] and not vase["toppled"]
    assert plant.tilt_deg()["vase"] < 10 and vase["displacement_m"] < 0.05


def test_pushing_the_toy_slides_it_and_it_stays_upright():
    plant = make(x0=(-3.0, -2.2, 0.0, 0.0))
    plant.reset()
    _, hits = drive(plant, [0.0, 1.0], 15)
    assert ["toy"] in hits and ["vase"] not in hits
    toy = plant.events()["objects"]["toy"]
    assert toy["contact"] and not toy["toppled"] and toy["displacement_m"] > 1.0
    assert plant.tilt_deg()["toy"] < 5


def test_reset_stands_everything_up_again():
    plant = make(x0=(-2.2, -3.0, 0.0, 0.0))
    x0 = plant.reset()
    drive(plant, [1.0, 0.0], 15)
    assert plant.events()["objects"]["vase"]["toppled"]
    np.testing.assert_allclose(plant.reset(), x0)
    assert plant.events() == {
        "collided_with": [],
        "objects": {n: {"contact": False, "displacement_m": 0.0, "toppled": False} for n in ("vase", "toy")},
    }
    assert max(plant.tilt_deg().values()) < 1e-6


def test_path_is_the_simulated_motion_between_the_samples():
    plant = make(damping=0.0, x0=(-4.0, 2.0, 1.0, 0.0))
    x = plant.reset()
    u = np.array([0.0, 1.0])  # turning: the motion bends away from the chord
    x1 = plant.step(u)
    path = plant.path(x, u, x1, 5)
    assert path.shape == (5, 2)
    np.testing.assert_allclose(path[0], x[:2])
    np.testing.assert_allclose(path[-1], x1[:2])
    mid = path[2]  # half way (t = 0.1 s): y = ½·u·t²
    assert mid[0] == pytest.approx(x[0] + 0.1, abs=1e-3)
    assert mid[1] == pytest.approx(x[1] + 0.005, abs=1e-3)
    chord_mid = (x[:2] + x1[:2]) / 2
    assert abs(mid[1] - chord_mid[1]) > 0.004
    other = plant.path(x1, u, x1 + 1.0, 3)  # any other pair of states: the straight segment
    np.testing.assert_allclose(other[1], (x1[:2] + x1[:2] + 1.0) / 2)


LIGHT_ROBOT = """<mujoco><worldbody><camera name="overview" pos="0 0 5"/>
<body name="robot"><joint name="x" type="slide" axis="1 0 0"/><joint name="y" type="slide" axis="0 1 0"/>
<geom type="sphere" size="0.1" mass="0.001"/></body></worldbody>
<actuator><motor joint="x"/><motor joint="y"/></actuator></mujoco>"""


@pytest.mark.parametrize("scene, u, what", [
    (None, 1e12, "control input"),  # the motor's force m·u is past MuJoCo's limit: it zeroes it
    ("light.xml", 1e11, "acceleration"),  # a 1 g robot: the force is fine, the acceleration is not
])
def test_an_unstable_simulation_raises_naming_time_and_quantity_and_reset_recovers(
    tmp_path, monkeypatch, scene, u, what
):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warnings to MUJOCO_LOG.TXT in the working folder
    (tmp_path / "light.xml").write_text(LIGHT_ROBOT)
    # No obstacles in the environment: the light scene has no objects for them.
    plant = make(context=Context(base_dirs=(tmp_path,)), scene=scene)
    x0 = plant.reset()
    with pytest.raises(RuntimeError, match=rf"unstable at t = 0\.\d+ s \(a non-finite or huge {what};"):
        plant.step(np.array([u, 0.0]))
    np.testing.assert_allclose(plant.reset(), x0)
    assert np.isfinite(plant.step(np.array([0.5, 0.5]))).all()


@pytest.mark.parametrize("settings, field, message", [
    ({"scene": "nope.xml"}, "scene", "scene file not found"),
    ({"scene": "bad.xml"}, "scene", "MuJoCo cannot load the scene"),
    ({"scene": "one_joint.xml"}, "robot", "must have exactly two slide joints"),
    ({"robot": "puck"}, "robot", "the scene has no body named 'puck'"),
    ({"camera": "side"}, "camera", "the scene has no camera named 'side'"),
])
def test_a_bad_scene_or_name_is_refused_naming_the_field(tmp_path, settings, field, message):
    (tmp_path / "bad.xml").write_text("<mujoco><worldbody><geom type='sphere' size='x'/></worldbody>")
    (tmp_path / "one_joint.xml").write_text(
        "<mujoco><worldbody><body name='robot'><joint type='slide' axis='1 0 0'/>"
        "<geom type='sphere' size='0.1'/></body></worldbody></mujoco>"
    )
    with pytest.raises(ComponentError, match=message) as error:
        make(context=Context(environment=ENV_A, base_dirs=(tmp_path,)), **settings)
    assert error.value.field == field


def test_an_obstacle_without_a_body_in_the_scene_is_refused_unless_objects_are_not_placed():
    env = Environment(obstacles=(*ENV_A.obstacles, Obstacle("box", (1.0, 1.0), 0.5)))
    with pytest.raises(ComponentError, match=r"no free body for the obstacles \['box'\]") as error:
        make(env)
    assert error.value.field == "place_objects"
    plant = make(env, place_objects=False)  # the scene as it is: the objects stay where it puts them
    assert plant.objects == ["vase", "toy"]


def test_a_control_step_that_is_not_whole_physics_steps_is_refused():
    with pytest.raises(ValueError, match="whole multiple of timestep"):
        MujocoNavigationParams(dt=0.2, timestep=0.003)


RENDER = """
import json, sys
import numpy as np
from chatmpc_core import Context, Environment, Obstacle
from chatmpc_plugins.plants.mujoco_navigation import MujocoNavigation, MujocoNavigationParams
env = Environment(obstacles=(Obstacle("vase", (-1.0, -3.0), 0.5), Obstacle("toy", (-3.0, -1.0), 0.5)))
plant = MujocoNavigation(MujocoNavigationParams(x0=(-2.2, -3.0, 0.0, 0.0), render_width=160,
                                                render_height=120), Context(environment=env))
plant.reset()
before = plant.render()
for _ in range(15):
    plant.step(np.array([1.0, 0.0]))
after = plant.render()
plant.close()
out = {"toppled": plant.events()["objects"]["vase"]["toppled"], "error": plant.render_error}
if before is not None:
    out.update(shape=list(before.shape), dtype=str(before.dtype), std=float(before.std()),
               changed=float(np.abs(before.astype(int) - after.astype(int)).mean()))
print(json.dumps(out))
"""


def _render(**settings):
    """Run RENDER in a fresh process (MuJoCo picks its OpenGL backend once, at import) without a
    display; ``settings`` set environment variables, None removes one."""
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env.update(settings)
    env = {k: v for k, v in env.items() if v is not None}
    out = subprocess.run([sys.executable, "-c", RENDER], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_render_draws_the_scene_headless_by_default():
    result = _render(MUJOCO_GL=None)  # the plant picks EGL itself where there is no display
    assert result["error"] is None
    assert result["shape"] == [120, 160, 3] and result["dtype"] == "uint8"
    assert result["std"] > 10  # a picture, not a blank frame
    assert result["changed"] > 1  # the robot moved and the vase fell between the two frames
    assert result["toppled"]


def test_without_opengl_render_returns_none_and_physics_goes_on():
    result = _render(MUJOCO_GL="disable")
    assert "shape" not in result
    assert "MuJoCo cannot render" in result["error"] and "MUJOCO_GL=egl" in result["error"]
    assert result["toppled"]
