"""MPPI of §V-B: virtual obstacles from θ, the paper's cost, and closed-loop behaviour."""

import math

import numpy as np
import pytest

from chatmpc_core.api.interfaces import Context, Environment, Obstacle
from chatmpc_plugins.controllers.mppi import Mppi, MppiParams
from chatmpc_plugins.plants.bicycle import Bicycle, BicycleParams


def build(obstacles=(), goal=(0.0, 60.0), seed=0, plant=None, **params):
    ctx = Context(environment=Environment(tuple(obstacles), goal, 2.0), seed=seed)
    ctx.plant = Bicycle(BicycleParams(**(plant or {"initial_speed": 8.0})), ctx)
    return Mppi(MppiParams(**params), ctx)


def drive(controller, steps):
    plant = controller.context.plant
    x = plant.reset()
    controller.reset(x)
    positions, inputs = [x[:2].copy()], []
    goal = np.asarray(controller.context.environment.goal)
    for _ in range(steps):
        action = controller.act(x)
        inputs.append(float(action.u[0]))
        x = plant.step(action.u)
        positions.append(x[:2].copy())
        if np.linalg.norm(x[:2] - goal) <= controller.context.environment.goal_tolerance:
            break
    return np.array(positions), np.array(inputs)


# --- θ: virtual obstacles ----------------------------------------------------------------------


def test_parameters_are_the_three_reported_directions_from_zero():
    specs = build().parameters()
    assert [s.name for s in specs] == ["left_front", "front", "right_front"]
    assert all(s.initial == 0.0 and s.lower == 0.0 and s.upper == 5.0 for s in specs)


@pytest.mark.parametrize(
    "name, distance, angle",
    [("left_front", 10.0, -0.2), ("front", 20.0, 0.0), ("right_front", 10.0, 0.2)],
)
def test_a_report_places_the_papers_disc_relative_to_the_pose(name, distance, angle):
    c = build()
    pose = np.array([100.0, 50.0, -1.2, 8.0])
    c.set_theta({name: 1.0}, pose)
    (disc,) = [o for o in c.obstacles() if o.name == f"virtual_{name}"]
    expected = (100.0 + distance * math.cos(-1.2 + angle), 50.0 + distance * math.sin(-1.2 + angle))
    assert disc.center == pytest.approx(expected, abs=1e-12)
    assert disc.radius == 4.0


def test_exact_coordinates_for_a_car_heading_along_x():
    c = build()
    pose = np.array([0.0, 0.0, 0.0, 8.0])
    c.set_theta({"left_front": 1.0, "front": 1.0, "right_front": 1.0}, pose)
    discs = {o.name: o.center for o in c.obstacles()}
    assert discs["virtual_front"] == pytest.approx((20.0, 0.0))
    assert discs["virtual_left_front"] == pytest.approx((10 * math.cos(0.2), -10 * math.sin(0.2)))
    assert discs["virtual_right_front"] == pytest.approx((10 * math.cos(0.2), 10 * math.sin(0.2)))


def test_only_a_changed_component_moves_and_a_second_report_grows_it():
    c = build()
    c.set_theta({"front": 1.0}, np.array([0.0, 0.0, 0.0, 8.0]))
    c.set_theta({"front": 1.0, "right_front": 1.0}, np.array([5.0, 0.0, 0.0, 8.0]))
    discs = {o.name: o for o in c.obstacles()}
    assert discs["virtual_front"].center == pytest.approx((20.0, 0.0))  # not re-placed
    assert discs["virtual_right_front"].center[0] == pytest.approx(5.0 + 10 * math.cos(0.2))
    c.set_theta({"front": 2.0, "right_front": 1.0}, np.array([7.0, 1.0, 0.0, 8.0]))
    discs = {o.name: o for o in c.obstacles()}
    assert discs["virtual_front"].center == pytest.approx((27.0, 1.0))
    assert discs["virtual_front"].radius == 8.0


def test_zero_means_no_disc_and_reset_forgets_them():
    recognized = Obstacle("cone", (0.0, 30.0), 1.0, True)
    hidden = Obstacle("hole", (0.0, 40.0), 1.0, False)
    c = build(obstacles=[recognized, hidden])
    pose = np.array([0.0, 0.0, math.pi / 2, 8.0])
    c.set_theta({"left_front": 0.0, "front": 0.0, "right_front": 0.0}, pose)
    assert list(c.obstacles()) == [recognized]  # the unrecognised one is not the controller's
    c.set_theta({"front": 1.0}, pose)
    assert [o.name for o in c.obstacles()] == ["cone", "virtual_front"]
    c.set_theta({"front": 0.0}, pose)
    assert [o.name for o in c.obstacles()] == ["cone"]
    c.set_theta({"front": 1.0}, pose)
    c.reset(pose)
    assert [o.name for o in c.obstacles()] == ["cone"]


# --- the cost ----------------------------------------------------------------------------------


def as_numpy(a):
    return a.cpu().numpy() if hasattr(a, "cpu") else np.asarray(a)


def reference_costs(c, deltas, x):
    """The paper's recursion written out step by step, in float64."""
    p, m = c.params, c.model
    discs = [(o.center, o.radius + p.obstacle_margin) for o in c.obstacles()]
    gx, gy = c.goal
    J = np.zeros(deltas.shape[1])
    for n in range(deltas.shape[1]):
        px, py, phi, v = x
        reached = False
        for j in range(deltas.shape[0]):
            px, py = px + v * m.dt * math.cos(phi), py + v * m.dt * math.sin(phi)
            phi += v / m.wheelbase * m.dt * deltas[j, n]
            d = math.hypot(px - gx, py - gy)
            reached = reached or d <= c.goal_radius
            if not reached:
                dist = d - c.goal_radius
                J[n] += dist * dist if p.goal_cost == "squared" else p.goal_weight * dist
            if any(math.hypot(px - cx, py - cy) <= r for (cx, cy), r in discs):
                J[n] += p.w_obs * p.rho ** (j + 1)
    return J


@pytest.mark.parametrize(
    "options",
    [
        dict(dtype="float64"),
        dict(dtype="float32"),
        dict(dtype="float64", goal_cost="distance", goal_weight=100.0, obstacle_margin=2.0,
             rho=0.99),
        dict(dtype="float64", backend="torch"),
        dict(dtype="float32", backend="torch", goal_cost="distance"),
    ],
)
@pytest.mark.parametrize("start", [(0.0, 0.0, 1.5, 8.0), (0.5, 50.0, 1.6, 8.0)])
def test_vectorised_cost_equals_the_papers_recursion(options, start):
    if options.get("backend") == "torch":
        pytest.importorskip("torch")
    # The second start reaches the goal region within the horizon (the recursion stops there).
    discs = [Obstacle("cone", (1.0, 8.0), 1.5), Obstacle("post", (1.0, 56.0), 1.0)]
    c = build(obstacles=discs, samples=64, **options)
    x = np.array(start)
    c.reset(x)
    c.set_theta({"front": 1.0}, np.array([0.0, 0.0, math.pi / 2, 8.0]))
    deltas = c.kernel.sample(np.zeros(c.params.horizon), 0.5, 1.0)
    deltas = as_numpy(deltas).astype(float)
    J, _ = c.kernel.costs(deltas.astype(options["dtype"]), c.problem(x), c.params, c.goal_radius)
    J = as_numpy(J).astype(float)
    expected = reference_costs(c, deltas, x)
    rtol = 1e-9 if options["dtype"] == "float64" else 2e-5
    np.testing.assert_allclose(J, expected, rtol=rtol)
    assert (expected >= c.params.w_obs * c.params.rho**c.params.horizon).any()  # some samples hit


def test_samples_are_gaussian_around_the_warm_start_and_clipped():
    c = build(samples=4000, chunk=4000)
    plan = np.linspace(-0.9, 0.9, c.params.horizon)
    d = c.kernel.sample(plan, 0.5, 1.0)
    assert d.shape == (c.params.horizon, 4000) and np.abs(d).max() <= 1.0
    middle = d[c.params.horizon // 2]  # plan ≈ 0 there: clipping at 2σ barely matters
    assert abs(middle.mean()) < 0.03 and abs(middle.std() - 0.5) < 0.03
    assert abs(np.median(d[-1]) - 0.9) < 0.05


def test_averaging_in_chunks_equals_averaging_all_samples_at_once():
    from chatmpc_plugins.controllers.mppi import _WeightedMean

    rng = np.random.default_rng(0)
    deltas = rng.uniform(-1, 1, (50, 300))
    J = rng.uniform(0, 400, 300)
    J[250] = -5.0  # the best sample comes last: earlier sums must be rescaled
    w = np.exp(-(J - J.min()) / 50.0)
    mean = _WeightedMean(50.0)
    for part in (slice(0, 100), slice(100, 200), slice(200, 300)):
        mean.add(deltas[:, part], J[part])
    np.testing.assert_allclose(mean.value(), deltas @ w / w.sum(), rtol=1e-12)


def test_samples_split_into_equal_chunks_and_the_extra_ones_get_no_weight(monkeypatch):
    c = build(samples=250, chunk=100)
    assert (c.chunks, c.kernel.N, c.last_chunk) == (3, 84, 82)
    # Every real sample steers -0.5; the two past N (end of the last chunk) would steer +1.
    calls = []

    def sample(*args):
        calls.append(1)
        deltas = np.full((c.params.horizon, 84), -0.5, np.float32)
        if len(calls) == 3:
            deltas[:, 82:] = 1.0
        return deltas

    monkeypatch.setattr(c.kernel, "sample", sample)
    monkeypatch.setattr(c.kernel, "costs", lambda *args: (np.zeros(84, np.float32), None))
    x = c.context.plant.reset()
    c.reset(x)
    assert c.act(x).u[0] == pytest.approx(-0.5)


# --- closed loop -------------------------------------------------------------------------------


def test_reaches_a_goal_on_an_empty_map_from_a_sideways_start():
    c = build(goal=(0.0, 60.0), plant={"heading_deg": 0.0, "initial_speed": 0.0})
    positions, inputs = drive(c, 800)
    assert np.linalg.norm(positions[-1] - [0.0, 60.0]) <= 2.0
    assert np.abs(inputs).max() <= 1.0


def test_avoids_a_recognised_obstacle_on_the_straight_line():
    cone = Obstacle("cone", (0.0, 30.0), 2.0)
    c = build(obstacles=[cone], goal=(0.0, 60.0), plant={"heading_deg": 90.0, "initial_speed": 8.0},
              rho=0.99, goal_cost="distance", goal_weight=100.0, obstacle_margin=1.5)
    positions, _ = drive(c, 600)
    assert np.linalg.norm(positions - cone.center, axis=1).min() > cone.radius + 1.0
    assert np.linalg.norm(positions[-1] - [0.0, 60.0]) <= 2.0


def test_same_seed_same_steering_other_seed_other_steering():
    runs = [drive(build(seed=s, plant={"heading_deg": 0.0}), 40)[1] for s in (1, 1, 2)]
    np.testing.assert_array_equal(runs[0], runs[1])
    assert not np.array_equal(runs[0], runs[2])


def test_the_next_warm_start_is_the_plan_shifted_by_one_step(monkeypatch):
    c = build(plant={"heading_deg": 0.0}, predict_plan=True)
    x = c.context.plant.reset()
    c.reset(x)
    H = c.params.horizon
    chosen = np.linspace(-0.5, 0.5, H)
    monkeypatch.setattr(c, "optimise", lambda prob: chosen.copy())
    action = c.act(x)
    assert action.u[0] == chosen[0]
    np.testing.assert_allclose(c.plan, np.append(chosen[1:], chosen[-1]))
    assert action.plan.shape == (H, 2)
    c.reset(x)
    np.testing.assert_array_equal(c.plan, np.zeros(H))


def test_a_bad_state_gives_a_fallback_not_an_exception():
    c = build()
    c.reset(np.zeros(4))
    action = c.act(np.array([np.nan, 0.0, 0.0, 8.0]))
    assert action.fallback == "shifted_plan" and np.isfinite(action.u).all()


def test_torch_backend_drives_like_numpy():
    pytest.importorskip("torch")
    c = build(goal=(0.0, 60.0), plant={"heading_deg": 0.0}, backend="torch", device="auto")
    positions, _ = drive(c, 800)
    assert np.linalg.norm(positions[-1] - [0.0, 60.0]) <= 2.0


def test_needs_a_plant_with_a_kinematic_model():
    from chatmpc_core.api.errors import ComponentError

    with pytest.raises(ComponentError, match="kinematic_model"):
        Mppi(MppiParams(), Context())
