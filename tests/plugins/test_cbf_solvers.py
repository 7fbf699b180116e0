"""CBF-MPC's solver paths: the condensed QP is the cvxpy one, the solvers' settings are checked,
``backend: cvxpy`` works with every solver, and the braking-room check is the plain rollout."""

from __future__ import annotations

import numpy as np
import pytest

from chatmpc_core import Obstacle
from chatmpc_plugins.controllers.cbf_braking import _Braking
from chatmpc_plugins.controllers.cbf_condensed import _Condensed
from chatmpc_plugins.controllers.cbf_qp import _Problem
from test_cbf_mpc import THETAS, make, solver_params, workspace

# --- the condensed QP is the cvxpy problem -----------------------------------------------------


@pytest.mark.parametrize("horizon, with_plan", [(20, True), (8, False), (1, False)])
def test_condensed_qp_has_the_objective_and_barrier_rows_of_the_cvxpy_problem(horizon, with_plan):
    _, ctrl = make("B", horizon=horizon, backend="cvxpy")
    args = (ctrl.A, ctrl.B, ctrl.goal_state, ctrl._obstacles, ctrl.params, np.array([0.3, 0.7]))
    full, condensed = _Problem(*args), _Condensed(*args)
    rng = np.random.default_rng(horizon)
    x = np.array([0.4, -7.0, 0.3, 1.2])
    reference = x[:2] + np.cumsum(rng.normal(0.3, 0.2, (horizon, 2)), axis=0) if with_plan else None
    full.load(x, reference)
    full.sync()
    condensed.load(x, reference)
    q, G, lower, violation = condensed.data()
    h_var = next(v for v in full.problem.variables() if v.name() == "h")
    barrier = full.problem.constraints[-1]
    values = full.values
    nu, H, n = ctrl.B.shape[1], horizon, 2

    def evaluate(u):
        z = condensed._predict @ np.concatenate([x - ctrl.goal_state, u]) + condensed._offset - np.tile(ctrl.goal_state, H)
        E = z.reshape(H, -1).T
        full.z.value, full.U.value = z, u.reshape(H, nu).T
        tangent = values[full.gx.id] * E[0] + values[full.gy.id] * E[1] + values[full.bconst.id]
        h_var.value = np.hstack([values[full.h0.id][:, None], tangent])
        # The states are the model's (the problem's first constraint, written out).
        before = np.hstack([(x - ctrl.goal_state)[:, None], E[:, :-1]])
        drift = (ctrl.A - np.eye(4)) @ ctrl.goal_state
        np.testing.assert_allclose(E, ctrl.A @ before + ctrl.B @ u.reshape(H, nu).T + drift[:, None], atol=1e-9)
        return full.problem.objective.value, -barrier.expr.value  # h[:, 1:] - (1 - θ) h[:, :-1]

    u1, u2 = rng.uniform(-1, 1, (2, H * nu))
    (f1, rows1), (f2, rows2) = evaluate(u1), evaluate(u2)
    quadratic = lambda u: 0.5 * u @ condensed.P @ u + q @ u  # noqa: E731
    assert f1 - f2 == pytest.approx(quadratic(u1) - quadratic(u2), rel=1e-9)
    live = condensed.live
    for u, rows in ((u1, rows1), (u2, rows2)):
        mine = (G @ u - lower).reshape(n, live.size)  # rows obstacle by obstacle
        np.testing.assert_allclose(mine, rows[:, live], rtol=1e-10, atol=1e-9)
    dead = condensed.dead
    assert dead.tolist() == [0]  # the double integrator's x(1) does not depend on u(0)
    np.testing.assert_allclose(rows1[:, dead], rows2[:, dead], atol=1e-9)
    assert violation == pytest.approx(-rows1[:, dead].min(), abs=1e-9)


# --- the kept workspace ---------------------------------------------------------------------


@pytest.mark.parametrize(
    "backend, solver, path",
    [("direct", "daqp-warm", "daqp"), ("direct", "osqp", "osqp"), ("direct", "clarabel", "clarabel"),
     ("cvxpy", "clarabel", "cvxpy"), ("cvxpy", "daqp", "cvxpy"), ("cvxpy", "osqp", "cvxpy")],
)
def test_retuning_reuses_the_compiled_problem_and_the_solver(backend, solver, path):
    plant, ctrl = make(backend=backend, **solver_params(solver))
    x = plant.reset()
    ctrl.reset(x)
    problem = ctrl.problem
    assert ctrl.backend == path
    solver_before = None
    for k in range(30):
        if k % 5 == 0:
            ctrl.set_theta({"vase": THETAS[k % 3], "toy": THETAS[(k + 1) % 3]}, x)
        action = ctrl.act(x)
        assert action.fallback is None and action.status == "optimal"
        if path != "cvxpy":
            solver_before = solver_before or workspace(ctrl)
            assert workspace(ctrl) is solver_before is not None  # updated in place, not rebuilt
        x = plant.step(action.u)
    assert ctrl.compile_count == 1
    assert ctrl.problem is problem
    if path in ("daqp", "osqp"):
        ctrl.reset(plant.reset())
        ctrl.act(plant.reset())
        assert workspace(ctrl) is not solver_before  # a new episode starts a fresh workspace


@pytest.mark.parametrize("solver", ["daqp-warm", "osqp"])
def test_an_episode_does_not_depend_on_the_warm_start_of_the_last(solver):
    plant, ctrl = make("B", horizon=8, **solver_params(solver))

    def run(theta):
        x = plant.reset()
        ctrl.reset(x)
        ctrl.set_theta(theta, x)
        out = []
        for _ in range(40):
            action = ctrl.act(x)
            out.append(action.u.tolist())
            x = plant.step(action.u)
        return out

    first = run({"vase": 0.3, "toy": 0.5})
    kept = workspace(ctrl)
    run({"vase": 0.9, "toy": 0.05})
    assert run({"vase": 0.3, "toy": 0.5}) == first
    assert kept is not None and workspace(ctrl) is not kept


def test_default_daqp_solves_afresh_each_step():
    plant, ctrl = make("A")
    x = plant.reset()
    ctrl.reset(x)
    for _ in range(5):
        x = plant.step(ctrl.act(x).u)
    assert ctrl.backend == "daqp" and workspace(ctrl) is None and not ctrl._qp.adapter.warm


# --- settings ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "solver, options, words",
    [
        ("daqp", {"iter_limit": -1}, "0 or more"),
        ("daqp", {"iter_limit": 2.5}, "integer"),
        ("daqp", {"primal_tol": "tight"}, "must be a number"),
        ("daqp", {"primal_tol": float("nan")}, "finite"),
        ("daqp", {"warm_start": "yes"}, "true or false"),
        ("daqp", {"max_iter": 50}, "Clarabel setting, and the solver is 'daqp' .set solver: clarabel"),
        ("osqp", {"tol_gap_abs": 1e-9}, "Clarabel setting, and the solver is 'osqp'"),
        ("osqp", {"max_iter": -1}, "OSQP rejected max_iter=-1"),
        ("osqp", {"eps_abs": float("inf")}, "finite"),
        ("osqp", {"polishing": 3}, "OSQP rejected polishing=3"),
    ],
)
def test_a_bad_solver_setting_names_the_setting(solver, options, words):
    with pytest.raises(ValueError, match=words) as error:
        make(solver=solver, solver_options=options)
    assert error.value.field == f"solver_options.{next(iter(options))}"


def test_daqp_settings_are_used():
    plant, ctrl = make(solver="daqp", solver_options={"iter_limit": 1}, rescue=False)
    x = plant.reset()
    ctrl.reset(x)
    action = ctrl.act(x)  # from rest the input bounds bind: more than one active-set change
    assert (action.status, action.fallback) == ("user_limit", "safe_stop")
    _, warm = make(solver="daqp", solver_options={"iter_limit": 1, "warm_start": True}, rescue=False)
    warm.reset(x)
    action = warm.act(x)
    assert (action.status, action.fallback) == ("user_limit", "safe_stop")
    _, ctrl = make(solver="daqp", solver_options={"primal_tol": 1e-9, "warm_start": True})
    ctrl.reset(x)
    ctrl.act(x)
    assert ctrl._qp.adapter.model.settings["primal_tol"] == 1e-9


def test_osqp_settings_are_used():
    plant, ctrl = make(solver="osqp", solver_options={"max_iter": 1}, rescue=False)
    x = plant.reset()
    ctrl.reset(x)
    action = ctrl.act(x)
    assert (action.status, action.fallback) == ("user_limit", "safe_stop")


@pytest.mark.parametrize("solver", ["daqp", "osqp", "clarabel"])
def test_cvxpy_backend_with_each_solver_gives_the_direct_path_inputs(solver):
    plant, direct = make("A", solver=solver, horizon=8)
    _, reference = make("A", solver=solver, horizon=8, backend="cvxpy")
    x = plant.reset()
    direct.reset(x)
    reference.reset(x)
    assert reference.backend == "cvxpy" and direct.backend == solver
    for k in range(40):
        a, b = direct.act(x), reference.act(x)
        assert a.fallback is None and b.fallback is None and b.status == "optimal"
        np.testing.assert_allclose(a.u, b.u, atol=1e-5, rtol=0)
        x = plant.step(a.u)


# --- the braking-room check -------------------------------------------------------------------


def plain_rollout(A, B, x, inputs, steps, bound):
    """The check's reference: follow the inputs, then brake, one step at a time."""
    brake = np.linalg.pinv(B[2:])
    out = []
    for i in range(steps):
        u = inputs[i] if i < len(inputs) else np.clip(-brake @ (A[2:] @ x), -bound, bound)
        x = A @ x + B @ u
        out.append(x[:2])
    return np.array(out)


def damped_model(dt=0.2):
    """Not a double integrator: drag on the velocity and the input acting on the position too."""
    A = np.eye(4)
    A[0, 2] = A[1, 3] = dt
    A[2, 2] = A[3, 3] = 0.9
    B = np.zeros((4, 2))
    B[0, 0] = B[1, 1] = 0.5 * dt**2
    B[2, 0] = B[3, 1] = dt
    return A, B


def double_integrator(dt=0.2):
    A = np.eye(4)
    A[0, 2] = A[1, 3] = dt
    B = np.zeros((4, 2))
    B[2, 0] = B[3, 1] = dt
    return A, B


@pytest.mark.parametrize("model", [double_integrator, damped_model])
def test_braking_check_is_the_plain_rollout(model, monkeypatch):
    A, B = model()
    obstacles = (Obstacle("vase", (-1.0, -3.0), 0.5), Obstacle("toy", (-3.0, -1.0), 0.5))
    centers = np.array([o.center for o in obstacles])
    radii = np.array([o.radius for o in obstacles]) + 0.05
    check = _Braking(A, B, centers, radii, 20, 1.0)
    tails = []
    original = check._tail
    monkeypatch.setattr(check, "_tail", lambda x, steps: tails.append(steps) or original(x, steps))
    rng = np.random.default_rng(0)
    verdicts = []
    for trial in range(300):
        # Near the obstacles or far from them; at rest or fast (braking clipped for many steps).
        near = trial % 2 == 0
        x = np.concatenate([rng.uniform(-4.5, 0.5, 2) if near else rng.uniform(25, 40, 2), rng.normal(0, 1.5, 2)])
        length = int(rng.choice([0, 1, 3, 8, 19, 20, 25]))
        inputs = rng.uniform(-1, 1, (length, 2))
        expected = plain_rollout(A, B, x, inputs, 20, 1.0)
        tails.clear()
        np.testing.assert_allclose(check.positions(x, inputs), expected, rtol=0, atol=1e-11)
        tails.clear()
        d2 = ((expected[:, None, :] - centers[None]) ** 2).sum(axis=2)
        verdict = bool(np.all(d2 >= radii**2))
        assert check.can_stop(x, inputs) == verdict
        verdicts.append((near, length, verdict, bool(tails)))
    # Both answers occur; far from the obstacles the step-by-step tail is skipped.
    assert {v for _, _, v, _ in verdicts} == {True, False}
    assert not any(tail for near, _, _, tail in verdicts if not near)
    assert any(tail for near, length, _, tail in verdicts if near and length < 20)


@pytest.mark.parametrize("solver", ["daqp", "osqp", "clarabel"])
def test_without_obstacles_every_solver_reaches_the_goal(solver):
    from chatmpc_core import Context, Environment
    from chatmpc_plugins.controllers.cbf_mpc import CbfMpc
    from chatmpc_plugins.plants.double_integrator import DoubleIntegrator

    plant = DoubleIntegrator(DoubleIntegrator.Params(dt=0.2, x0=(-5, -5, 0, 0)), Context())
    ctx = Context(environment=Environment(obstacles=(), goal=(0.0, 0.0)), plant=plant)
    ctrl = CbfMpc(CbfMpc.Params(horizon=8, solver=solver), ctx)
    assert ctrl.parameters() == ()
    x = plant.reset()
    ctrl.reset(x)
    for _ in range(80):
        action = ctrl.act(x)
        assert action.fallback is None and action.status == "optimal"
        x = plant.step(action.u)
    assert np.linalg.norm(x) < 1e-3
