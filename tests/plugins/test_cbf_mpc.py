"""CBF-MPC controller (paper §V-A): compile-once DPP problem, safety, θ response, fallbacks."""

from __future__ import annotations

import subprocess
import sys
from functools import lru_cache

import numpy as np
import pydantic
import pytest

from chatmpc_core import Context, Environment, Obstacle
from chatmpc_plugins.controllers.cbf_mpc import CbfMpc, register_controllers
from chatmpc_plugins.plants.double_integrator import DoubleIntegrator

ENVS = {
    "A": {"vase": (-1.0, -3.0), "toy": (-3.0, -1.0), "x0": (-5.0, -5.0, 0.0, 0.0)},
    "B": {"vase": (-1.0, -4.0), "toy": (1.5, -3.0), "x0": (0.0, -10.0, 0.0, 0.0)},
}
RADIUS = 0.5
THETAS = (0.2, 0.4, 0.8)
STEPS = 200
SETTLE = 20
"""Steps a closed loop goes on after first reaching the goal, to see that it stays there."""


def make(env="A", **params):
    spec = ENVS[env]
    plant = DoubleIntegrator(DoubleIntegrator.Params(dt=0.2, x0=spec["x0"]), Context())
    obstacles = (Obstacle("vase", spec["vase"], RADIUS), Obstacle("toy", spec["toy"], RADIUS))
    ctx = Context(environment=Environment(obstacles=obstacles, goal=(0.0, 0.0)), plant=plant)
    return plant, CbfMpc(CbfMpc.Params(**params), ctx)


def h(p, center):
    return float(np.sum((np.asarray(p) - np.asarray(center)) ** 2) - RADIUS**2)


def segment_distance(points, center):
    """Smallest distance from ``center`` to the polyline through ``points``."""
    a, b = points[:-1], points[1:]
    d = b - a
    t = np.clip(np.sum((center - a) * d, axis=1) / np.maximum(np.sum(d * d, axis=1), 1e-300), 0, 1)
    return float(np.min(np.linalg.norm(a + t[:, None] * d - center, axis=1)))


@lru_cache(maxsize=None)
def closed_loop(env, theta_vase, theta_toy):
    plant, ctrl = make(env, theta0={"vase": theta_vase, "toy": theta_toy})
    x = plant.reset()
    ctrl.reset(x)
    states, inputs, actions = [x], [], []
    reached = None
    for k in range(STEPS):
        action = ctrl.act(x)
        x = plant.step(action.u)
        states.append(x)
        inputs.append(action.u)
        actions.append(action)
        if reached is None and np.linalg.norm(x[:2]) < 0.1:
            reached = k
        if reached is not None and k >= reached + SETTLE:
            break
    return np.array(states), np.array(inputs), actions, ctrl


# --- parameters and construction ------------------------------------------------------------


def test_parameters_are_one_theta_per_obstacle_without_building_the_problem():
    _, ctrl = make(theta0={"toy": 0.6})
    specs = ctrl.parameters()
    assert [s.name for s in specs] == ["vase", "toy"]
    assert [s.initial for s in specs] == [0.4, 0.6]
    assert all((s.lower, s.upper) == (0.01, 1.0) for s in specs)
    assert "smaller keeps more distance" in specs[0].description
    assert ctrl.compile_count == 0


@pytest.mark.parametrize("bounds", [(0.0, 1.0), (-0.1, 0.5), (0.1, 1.01), (0.6, 0.5)])
def test_theta_bounds_outside_the_unit_interval_are_rejected(bounds):
    with pytest.raises(pydantic.ValidationError, match="theta_bounds"):
        CbfMpc.Params(theta_bounds=bounds)


def test_theta0_outside_its_bounds_or_for_an_unknown_obstacle_is_rejected():
    with pytest.raises(pydantic.ValidationError, match="theta0"):
        CbfMpc.Params(theta0=0.9, theta_bounds=(0.1, 0.5))
    with pytest.raises(ValueError, match="lamp"):
        make(theta0={"lamp": 0.3})


def test_invalid_solver_option_is_an_error_at_construction():
    with pytest.raises(ValueError, match="no_such_setting"):
        make(solver_options={"no_such_setting": 1})


def test_plant_without_linear_model_is_rejected():
    class Bare:
        dt = 0.2

    with pytest.raises(ValueError, match="needs a plant with a linear model"):
        CbfMpc(CbfMpc.Params(), Context(plant=Bare()))


def test_registered_as_cbf_mpc_and_module_imports_without_the_solvers():
    registered = {}
    register_controllers(lambda name, cls: registered.setdefault(name, cls))
    assert registered == {"cbf_mpc": CbfMpc}
    code = (
        "import sys, chatmpc_plugins.controllers.cbf_mpc; "
        "sys.exit(int('cvxpy' in sys.modules or 'clarabel' in sys.modules))"
    )
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


# --- compile once -----------------------------------------------------------------------------


def test_problem_is_dpp_with_theta_a_parameter():
    _, ctrl = make()
    problem = ctrl.problem
    assert problem.is_dpp()
    names = {p.name() for p in problem.parameters()}
    assert {"theta", "gx", "gy", "bconst", "h0", "e0"} <= names


@pytest.mark.parametrize("backend", ["clarabel", "cvxpy"])
def test_retuning_reuses_the_compiled_problem(backend):
    plant, ctrl = make(backend=backend)
    x = plant.reset()
    ctrl.reset(x)
    problem = ctrl.problem
    assert ctrl.backend == backend
    solver_before = None
    for k in range(30):
        if k % 5 == 0:
            ctrl.set_theta({"vase": THETAS[k % 3], "toy": THETAS[(k + 1) % 3]}, x)
        action = ctrl.act(x)
        assert action.fallback is None
        if backend == "clarabel":
            solver_before = solver_before or ctrl._qp.direct.solver
            assert ctrl._qp.direct.solver is solver_before
        x = plant.step(action.u)
    assert ctrl.compile_count == 1
    assert ctrl.problem is problem


@pytest.mark.parametrize(
    "env, when, theta",
    [("B", 10, {"vase": 0.8, "toy": 0.9}), ("A", 5, {"vase": 0.2})],
    ids=["raise-theta", "lower-theta-relinearised"],
)
def test_direct_clarabel_path_gives_the_same_inputs_as_problem_solve(env, when, theta):
    plant_a, fast = make(env)
    plant_b, reference = make(env, backend="cvxpy")
    x = plant_a.reset()
    plant_b.reset()
    fast.reset(x)
    reference.reset(x)
    assert fast.backend == "clarabel"
    for k in range(40):
        if k == when:
            for ctrl in (fast, reference):
                ctrl.set_theta(theta, x)
        a, b = fast.act(x), reference.act(x)
        assert a.fallback is None and b.fallback is None
        np.testing.assert_allclose(a.u, b.u, atol=1e-6, rtol=0)
        np.testing.assert_allclose(a.plan, b.plan, atol=1e-5, rtol=0)
        x = plant_a.step(a.u)
        plant_b.step(a.u)
    assert fast.relinearisations == reference.relinearisations


# --- closed loop ------------------------------------------------------------------------------


@pytest.mark.parametrize("env", sorted(ENVS))
@pytest.mark.parametrize("theta_vase", THETAS)
@pytest.mark.parametrize("theta_toy", THETAS)
def test_closed_loop_reaches_goal_safely(env, theta_vase, theta_toy):
    states, inputs, actions, _ = closed_loop(env, theta_vase, theta_toy)
    positions = states[:, :2]
    inside = np.linalg.norm(positions, axis=1) < 0.1
    assert inside.any() and np.argmax(inside) <= STEPS
    assert inside[np.argmax(inside) :].all(), "left the goal after reaching it"
    assert all(a.fallback is None and a.status == "optimal" for a in actions)
    assert np.max(np.abs(inputs)) <= 1.0 + 1e-9
    for name, theta in (("vase", theta_vase), ("toy", theta_toy)):
        center = ENVS[env][name]
        hs = np.array([h(p, center) for p in positions])
        assert np.all(hs >= 0), f"{name} entered at a sample"
        # The applied step satisfies the exact (not the linearised) discrete CBF condition.
        assert np.all(hs[1:] >= (1 - theta) * hs[:-1] - 1e-6)
        assert segment_distance(positions, np.asarray(center)) >= RADIUS


def test_plan_is_predicted_positions_from_the_current_one():
    states, _, actions, ctrl = closed_loop("A", 0.4, 0.4)
    H = ctrl.params.horizon
    for k in (0, 5, 12):
        assert actions[k].plan.shape == (H + 1, 2)
        np.testing.assert_allclose(actions[k].plan[0], states[k, :2])
        # The model is exact, so the first predicted step is where the robot goes.
        np.testing.assert_allclose(actions[k].plan[1], states[k + 1, :2], atol=1e-8)


def min_distance(env, theta_vase, theta_toy=0.4, name="vase"):
    states, _, _, _ = closed_loop(env, theta_vase, theta_toy)
    return float(np.min(np.linalg.norm(states[:, :2] - np.asarray(ENVS[env][name]), axis=1)))


def test_smaller_theta_keeps_more_distance():
    for env in ENVS:
        d = [min_distance(env, t) for t in THETAS]
        assert d[0] > d[1] + 0.05, (env, d)
        assert d[1] >= d[2] - 1e-6, (env, d)
    # In B the vase constraint is active for all three θ, so the order is strict.
    d = [min_distance("B", t) for t in THETAS]
    assert d[1] > d[2] + 0.05, d
    d_toy = [min_distance("B", 0.4, t, name="toy") for t in THETAS]
    assert d_toy[0] > d_toy[1] > d_toy[2], d_toy


def test_set_theta_takes_effect_at_the_next_act():
    plant, steady = make("B")
    _, retuned = make("B")
    x = plant.reset()
    steady.reset(x)
    retuned.reset(x)
    for _ in range(3):
        a, b = steady.act(x), retuned.act(x)
        np.testing.assert_allclose(a.u, b.u, atol=1e-9)
        x = plant.step(a.u)
    retuned.set_theta({"vase": 0.2}, x)
    assert retuned.theta == {"vase": 0.2, "toy": 0.4}
    a, b = steady.act(x), retuned.act(x)
    assert a.fallback is None and b.fallback is None
    assert np.linalg.norm(a.u - b.u) > 0.1


def test_set_theta_clamps_to_bounds_and_rejects_unknown_names():
    _, ctrl = make()
    ctrl.set_theta({"vase": 5.0, "toy": -1.0}, np.zeros(4))
    assert ctrl.theta == {"vase": 1.0, "toy": 0.01}
    with pytest.raises(KeyError):
        ctrl.set_theta({"lamp": 0.3}, np.zeros(4))
    with pytest.raises(ValueError, match="finite"):
        ctrl.set_theta({"vase": 0.3, "toy": float("nan")}, np.zeros(4))
    assert ctrl.theta == {"vase": 1.0, "toy": 0.01}


def test_direct_path_that_disagrees_with_cvxpy_is_not_used(monkeypatch):
    from chatmpc_plugins.controllers import cbf_mpc

    monkeypatch.setattr(cbf_mpc._DirectClarabel, "matches_cvxpy", lambda self: False)
    plant, ctrl = make()
    x = plant.reset()
    ctrl.reset(x)
    assert ctrl.backend == "cvxpy"
    assert ctrl.act(x).fallback is None


def run_with_retune(env, when, theta, **params):
    plant, ctrl = make(env, **params)
    x = plant.reset()
    ctrl.reset(x)
    states, actions = [x], []
    for k in range(STEPS):
        if k == when:
            ctrl.set_theta(theta, x)
        actions.append(ctrl.act(x))
        x = plant.step(actions[-1].u)
        states.append(x)
    return np.array(states)[:, :2], actions, ctrl


def test_lowering_theta_mid_run_relinearises_and_moves_away():
    positions, actions, ctrl = run_with_retune("A", 5, {"vase": 0.2})
    assert ctrl.relinearisations >= 1
    assert all(a.fallback is None for a in actions)
    vase = np.asarray(ENVS["A"]["vase"])
    assert np.min(np.linalg.norm(positions - vase, axis=1)) > min_distance("A", 0.4) + 0.2
    assert np.linalg.norm(positions[-1]) < 0.1


@pytest.mark.parametrize("rescue, used", [(False, "shifted_plan"), (True, "soft_barrier")])
def test_lowering_theta_too_late_falls_back_and_stays_safe(rescue, used):
    positions, actions, _ = run_with_retune("A", 8, {"vase": 0.2}, rescue=rescue)
    fallbacks = [a.fallback for a in actions]
    assert used in fallbacks and "safe_stop" not in fallbacks
    for name in ("vase", "toy"):
        assert segment_distance(positions, np.asarray(ENVS["A"][name])) >= RADIUS
    assert np.linalg.norm(positions[-1]) < 0.1


# --- fallbacks --------------------------------------------------------------------------------


class BrokenSolver:
    """Stands in for Clarabel's solver object: raises, or reports a numerical failure."""

    def __init__(self, raises):
        self.raises = raises

    def is_data_update_allowed(self):
        return True

    def update(self, **data):
        pass

    def solve(self):
        if self.raises:
            raise RuntimeError("solver crashed")

        class Result:
            status = "NumericalError"
            x = [float("nan")]

        return Result()


def break_solver(ctrl, monkeypatch, how):
    if how == "cvxpy raises":
        import cvxpy as cp

        def fail(*args, **kwargs):
            raise cp.SolverError("forced")

        monkeypatch.setattr(ctrl.problem, "solve", fail)
    else:
        monkeypatch.setattr(ctrl._qp.direct, "solver", BrokenSolver(how == "clarabel raises"))


@pytest.mark.parametrize(
    "backend, how",
    [("cvxpy", "cvxpy raises"), ("clarabel", "clarabel raises"), ("clarabel", "clarabel status")],
)
def test_solver_failure_uses_shifted_plan_then_safe_stop(backend, how, monkeypatch):
    plant, ctrl = make(backend=backend, rescue=False)
    x = plant.reset()
    ctrl.reset(x)
    for _ in range(10):
        good = ctrl.act(x)
        x = plant.step(good.u)
    H = ctrl.params.horizon
    break_solver(ctrl, monkeypatch, how)

    for shift in range(1, H):
        action = ctrl.act(x)
        assert action.fallback == "shifted_plan"
        assert action.status not in ("optimal", "optimal_inaccurate")
        # The old plan's inputs drive the exact model along the old plan's positions.
        np.testing.assert_allclose(action.plan[0], good.plan[shift], atol=1e-8)
        x = plant.step(action.u)
        np.testing.assert_allclose(x[:2], good.plan[shift + 1], atol=1e-8)

    x = x + np.array([0.0, 0.0, 0.1, -0.5])
    action = ctrl.act(x)
    assert action.fallback == "safe_stop"
    np.testing.assert_allclose(action.u, np.clip(-x[2:] / 0.2, -1, 1))
    assert ctrl.act(x).fallback == "safe_stop"


def test_failure_right_after_reset_is_a_safe_stop(monkeypatch):
    plant, ctrl = make(rescue=False)
    x = plant.reset()
    ctrl.reset(x)
    break_solver(ctrl, monkeypatch, "clarabel raises")
    action = ctrl.act(np.array([-5.0, -5.0, 0.1, 0.3]))
    assert action.fallback == "safe_stop"
    assert "solver_error" in action.status
    np.testing.assert_allclose(action.u, [-0.5, -1.0])


def test_infeasible_state_is_reported_and_falls_back():
    plant, ctrl = make(theta0=0.01, rescue=False)
    x = plant.reset()
    ctrl.reset(x)
    ctrl.act(x)
    # Rushing at the vase: braking at |u| ≤ 1 cannot keep h within 1% of its value.
    rushing = np.array([-1.0, -3.8, 0.0, 3.0])
    action = ctrl.act(rushing)
    assert action.status in ("infeasible", "infeasible_inaccurate")
    assert action.fallback == "shifted_plan"
    ctrl.reset(rushing)
    action = ctrl.act(rushing)
    assert action.fallback == "safe_stop"
    np.testing.assert_allclose(action.u, [0.0, -1.0])


# --- rescue: a way out beyond the horizon -------------------------------------------------------


def drive(env, theta, steps=120, **params):
    """Closed loop from the environment's start with θ fixed; positions and actions."""
    plant, ctrl = make(env, theta0=theta, **params)
    x = plant.reset()
    ctrl.reset(x)
    positions, actions = [x[:2]], []
    for _ in range(steps):
        actions.append(ctrl.act(x))
        x = plant.step(actions[-1].u)
        positions.append(x[:2])
    return np.array(positions), actions


def test_short_horizon_enters_the_toy_bare_and_stays_out_with_rescue():
    # Environment B, trial 3 of the paper's session (θ_vase 0.2, θ_toy 0.8) with horizon 6: the
    # plan is safe for 6 steps but ends too fast to swerve round the toy.
    theta = {"vase": 0.2, "toy": 0.8}
    bare, bare_actions = drive("B", theta, horizon=6, rescue=False)
    assert segment_distance(bare, np.asarray(ENVS["B"]["toy"])) < RADIUS - 0.05
    assert any(a.fallback for a in bare_actions)
    safe, actions = drive("B", theta, horizon=6)
    for name in ("vase", "toy"):
        assert segment_distance(safe, np.asarray(ENVS["B"][name])) >= RADIUS
    assert "soft_barrier" in [a.fallback for a in actions]
    assert np.linalg.norm(safe[-1]) < 0.1


def test_rescue_changes_nothing_where_plans_can_stop():
    theta = {"vase": 0.4, "toy": 0.4}
    bare, _ = drive("A", theta, steps=60, horizon=8, rescue=False)
    checked, actions = drive("A", theta, steps=60, horizon=8)
    assert all(a.fallback is None for a in actions)
    np.testing.assert_allclose(checked, bare, atol=1e-9)


def test_solver_failure_with_rescue_uses_an_entry_free_slack_plan(monkeypatch):
    plant, ctrl = make()
    x = plant.reset()
    ctrl.reset(x)
    for _ in range(10):
        x = plant.step(ctrl.act(x).u)
    break_solver(ctrl, monkeypatch, "clarabel raises")
    positions = [x[:2]]
    for _ in range(60):
        action = ctrl.act(x)
        assert action.fallback == "soft_barrier"
        assert "solver_error" in action.status
        x = plant.step(action.u)
        positions.append(x[:2])
    for name in ("vase", "toy"):
        assert segment_distance(np.array(positions), np.asarray(ENVS["A"][name])) >= RADIUS
    assert ctrl.rescues >= 60


def test_rushing_at_an_obstacle_rescue_minimises_the_entry():
    plant, ctrl = make(theta0=0.01)
    rushing = np.array([-1.0, -3.8, 0.0, 3.0])
    ctrl.reset(rushing)
    action = ctrl.act(rushing)
    # Entry cannot be avoided: p(k+1) is already fixed inside the vase's margin; the slack QP's
    # plan brakes as hard as allowed (u_y = -1) instead of failing.
    assert action.fallback == "soft_barrier"
    assert "enters by" in action.status
    assert action.u[1] == pytest.approx(-1.0, abs=1e-6)
