"""CBF-MPC controller (paper §V-A): compile-once DPP problem, safety, θ response, fallbacks."""

from __future__ import annotations

import subprocess
import sys
from functools import lru_cache
from pathlib import Path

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


@pytest.mark.parametrize("solver", ["daqp", "osqp", "clarabel"])
def test_invalid_solver_option_is_an_error_at_construction(solver):
    with pytest.raises(ValueError, match="no_such_setting") as error:
        make(solver=solver, solver_options={"no_such_setting": 1})
    assert getattr(error.value, "field", "solver_options.no_such_setting") == "solver_options.no_such_setting"


def test_plant_without_linear_model_is_rejected():
    class Bare:
        dt = 0.2

    with pytest.raises(ValueError, match="needs a plant with a linear model"):
        CbfMpc(CbfMpc.Params(), Context(plant=Bare()))


SOLVER_MODULES = ("cvxpy", "clarabel", "daqp", "osqp")


def test_registered_as_cbf_mpc_and_module_imports_without_the_solvers():
    registered = {}
    register_controllers(lambda name, cls: registered.setdefault(name, cls))
    assert registered == {"cbf_mpc": CbfMpc}
    code = (
        "import sys, chatmpc_plugins.controllers.cbf_mpc; "
        f"sys.exit(sum(m in sys.modules for m in {SOLVER_MODULES!r}))"
    )
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_default_daqp_runs_a_closed_loop_without_importing_cvxpy():
    # Start-up: the condensed QP needs neither cvxpy nor Clarabel (the slack QP would, and is
    # not needed here: every plan can stop).
    code = (
        "import sys; sys.path.insert(0, sys.argv[1]); import test_cbf_mpc as t; "
        "states, _, actions, ctrl = t.closed_loop('A', 0.4, 0.4); "
        "assert ctrl.backend == 'daqp' and ctrl.rescues == 0 and all(a.fallback is None for a in actions); "
        f"print(sorted(m for m in {SOLVER_MODULES!r} if m in sys.modules))"
    )
    done = subprocess.run([sys.executable, "-c", code, str(Path(__file__).parent)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "['daqp']"


# --- compile once -----------------------------------------------------------------------------


def test_problem_is_dpp_with_theta_a_parameter():
    _, ctrl = make()
    problem = ctrl.problem
    assert problem.is_dpp()
    names = {p.name() for p in problem.parameters()}
    assert {"theta", "gx", "gy", "bconst", "h0", "e0"} <= names


def workspace(ctrl):
    """The solver object the direct path keeps between steps (None: a fresh solve each step)."""
    if ctrl.backend == "clarabel":
        return ctrl._qp.direct.solver
    return getattr(ctrl._qp.adapter, "model" if ctrl.backend == "daqp" else "solver")


def solver_params(solver):
    """Controller fields for a solver name; 'daqp-warm' keeps one DAQP workspace per episode."""
    if solver == "daqp-warm":
        return {"solver": "daqp", "solver_options": {"warm_start": True}}
    return {"solver": solver}


@pytest.mark.parametrize(
    "env, when, theta",
    [("B", 10, {"vase": 0.8, "toy": 0.9}), ("A", 5, {"vase": 0.2})],
    ids=["raise-theta", "lower-theta-relinearised"],
)
def test_direct_clarabel_path_gives_the_same_inputs_as_problem_solve(env, when, theta):
    plant_a, fast = make(env, solver="clarabel")
    plant_b, reference = make(env, backend="cvxpy", solver="clarabel")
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
    plant, ctrl = make(solver="clarabel")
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




# --- every solver: the same closed loop ------------------------------------------------------

# The reference is Clarabel with tight tolerances: with its defaults, Clarabel's own plans end up
# to 1.2e-4 m from the exact optimum (environment B, horizon 8), while an active-set solution
# (DAQP) is exact to rounding.
TIGHT_CLARABEL = {"tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-12, "tol_ktratio": 1e-10, "max_iter": 400}
SCENARIOS = {
    "A-H20": ("A", {"horizon": 20}, None),
    "B-H20": ("B", {"horizon": 20}, None),
    "A-H8-paper-trial-2": ("A", {"horizon": 8, "theta0": {"vase": 0.2, "toy": 0.4}}, None),
    "B-H8-paper-trial-3": ("B", {"horizon": 8, "theta0": {"vase": 0.2, "toy": 0.8}}, None),
    # The plan cannot stop in time: the slack QP's plan is applied ("soft_barrier").
    "B-H6-rescue": ("B", {"horizon": 6, "theta0": {"vase": 0.2, "toy": 0.8}}, None),
    # θ lowered mid-run: the retry linearised at the current position.
    "A-H20-retune": ("A", {"horizon": 20}, (5, {"vase": 0.2})),
    # θ lowered too late: infeasible steps, the slack QP's plan.
    "A-H8-late": ("A", {"horizon": 8}, (8, {"vase": 0.2})),
}
# Largest distance (m) from the reference's positions at the same step.
TOLERANCE = {"daqp": 1e-6, "daqp-warm": 1e-6, "osqp": 1e-4, "clarabel": 2e-4}


@lru_cache(maxsize=None)
def episode(scenario, solver, **extra):
    env, params, retune = SCENARIOS[scenario]
    fields = {"solver": "clarabel", "solver_options": TIGHT_CLARABEL} if solver == "clarabel-tight" else solver_params(solver)
    plant, ctrl = make(env, **fields, **params, **extra)
    x = plant.reset()
    ctrl.reset(x)
    positions, fallbacks = [x[:2]], []
    for k in range(STEPS):
        if retune and k == retune[0]:
            ctrl.set_theta(retune[1], x)
        action = ctrl.act(x)
        x = plant.step(action.u)
        positions.append(x[:2])
        fallbacks.append(action.fallback)
    positions = np.array(positions)
    inside = np.linalg.norm(positions, axis=1) < 0.1
    reached = int(np.argmax(inside)) if inside.any() else None
    entered = [segment_distance(positions, np.asarray(ENVS[env][o])) < RADIUS for o in ("vase", "toy")]
    return positions, tuple(fallbacks), reached, entered, ctrl.relinearisations, ctrl.rescues


@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
@pytest.mark.parametrize("solver", sorted(TOLERANCE))
def test_every_solver_gives_the_reference_closed_loop(solver, scenario):
    ref_positions, ref_fallbacks, ref_reached, ref_entered, ref_relin, _ = episode(scenario, "clarabel-tight")
    positions, fallbacks, reached, entered, relin, _ = episode(scenario, solver)
    assert ref_reached is not None and not any(ref_entered)  # every scenario ends well
    assert (reached, entered) == (ref_reached, ref_entered)
    assert np.max(np.linalg.norm(positions - ref_positions, axis=1)) <= TOLERANCE[solver]
    if solver != "osqp":  # ADMM's 1e-8 tolerances may flip a knife-edge feasibility, not the path
        assert fallbacks == ref_fallbacks and relin == ref_relin


def test_the_scenarios_cover_the_fallbacks_and_the_retry():
    # Otherwise the comparison above would not reach the slack QP or the relinearisation.
    _, fallbacks, *_, rescues = episode("B-H6-rescue", "daqp")
    assert "soft_barrier" in fallbacks and rescues > 0
    *_, relin, _ = episode("A-H20-retune", "daqp")
    assert relin >= 1
    _, late, *_ = episode("A-H8-late", "daqp")
    assert "soft_barrier" in late
