"""The kinematic bicycle of §V-B: the paper's equations, the PI speed loop, the steering bound."""

import math

import numpy as np
import pytest

from chatmpc_core.api.interfaces import Context
from chatmpc_plugins.plants.bicycle import Bicycle, BicycleParams


def make(**params) -> Bicycle:
    return Bicycle(BicycleParams(**params), Context())


def test_one_step_follows_the_papers_equations():
    car = make(x0=3.0, y0=-2.0, heading_deg=30.0, initial_speed=5.0, target_speed=5.0)
    x = car.reset()
    phi, v, dt, L = math.radians(30.0), 5.0, 0.04, 13.90
    np.testing.assert_allclose(x, [3.0, -2.0, phi, v])
    x1 = car.step(np.array([0.4]))
    # Position moves with the heading and speed at k; the heading turns by v/L Δt δ.
    expected = [3.0 + v * dt * math.cos(phi), -2.0 + v * dt * math.sin(phi)]
    np.testing.assert_allclose(x1[:2], expected)
    assert x1[2] == pytest.approx(phi + v / L * dt * 0.4)
    assert x1[3] == pytest.approx(v)  # at the set point the PI loop does nothing


def test_steering_is_clipped_to_the_bound():
    a, b = make(initial_speed=8.0, target_speed=8.0), make(initial_speed=8.0, target_speed=8.0)
    a.reset(), b.reset()
    np.testing.assert_allclose(a.step(np.array([3.0])), b.step(np.array([1.0])))
    np.testing.assert_allclose(a.step(np.array([-7.0])), b.step(np.array([-1.0])))


def test_pi_loop_brings_the_speed_from_rest_to_the_target_with_bounded_acceleration():
    car = make(target_speed=8.0, kp=2.0, ki=0.5, max_accel=3.0)
    speeds = [car.reset()[3]] + [car.step(np.zeros(1))[3] for _ in range(1000)]
    accel = np.diff(speeds) / car.dt
    assert accel.max() <= 3.0 + 1e-9
    assert max(speeds) < 8.0 * 1.03  # anti-windup: little overshoot after the saturated start
    assert speeds[-1] == pytest.approx(8.0, abs=1e-3)


def test_integral_action_removes_the_error_proportional_control_leaves():
    car = make(initial_speed=6.0, target_speed=8.0, kp=1.0, ki=0.0, max_accel=100.0)
    car.reset()
    first = car.step(np.zeros(1))[3]
    assert first == pytest.approx(6.0 + car.dt * 1.0 * 2.0)
    with_i = make(initial_speed=7.0, target_speed=8.0, kp=0.0, ki=1.0, max_accel=100.0)
    with_i.reset()
    v = [with_i.step(np.zeros(1))[3] for _ in range(3)]
    # With ki only, acceleration at step k is ki Σ_{i<k} e_i Δt: zero first, then growing.
    assert v[0] == pytest.approx(7.0)
    assert v[1] == pytest.approx(7.0 + with_i.dt * (1.0 * with_i.dt))


def test_reset_restores_the_initial_pose_and_clears_the_integrator():
    car = make(x0=1.0, y0=2.0, heading_deg=-120.0)
    first = [car.step(np.array([0.3])).copy() for _ in range(50)]
    car.reset()
    again = [car.step(np.array([0.3])).copy() for _ in range(50)]
    np.testing.assert_array_equal(np.array(first), np.array(again))
    np.testing.assert_allclose(car.reset(), [1.0, 2.0, math.radians(-120.0), 0.0])


def test_position_and_the_path_between_samples():
    car = make(initial_speed=8.0, target_speed=8.0)
    x = car.reset()
    x1 = car.step(np.array([1.0]))
    np.testing.assert_array_equal(car.position(x1), x1[:2])
    # Forward Euler moves along the heading at k: the segment between samples is exact.
    path = car.path(x, np.array([1.0]), x1, 5)
    direction = np.diff(path, axis=0)
    cross = direction[:, 0] * math.sin(x[2]) - direction[:, 1] * math.cos(x[2])
    np.testing.assert_allclose(cross, 0.0, atol=1e-12)
    np.testing.assert_allclose(path[-1], x1[:2])


def test_exposes_its_model_to_model_based_controllers():
    model = make(wheelbase=10.0, steer_bound=0.5, dt=0.05).kinematic_model()
    assert (model.dt, model.wheelbase, model.steer_bound) == (0.05, 10.0, 0.5)


def test_registered_through_the_entry_point():
    from chatmpc_core.config.registry import load_registry

    assert load_registry().get("plant", "bicycle").cls is Bicycle
