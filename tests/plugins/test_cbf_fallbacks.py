"""CBF-MPC fallbacks (paper §V-A): a failing or infeasible QP never crashes the loop, and the
braking-room check with its slack QP keeps short horizons out of the obstacles; every solver."""

from __future__ import annotations

import numpy as np
import pytest

from test_cbf_mpc import ENVS, RADIUS, make, run_with_retune, segment_distance

SOLVERS = ("daqp", "osqp", "clarabel")


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("rescue, used", [(False, "shifted_plan"), (True, "soft_barrier")])
def test_lowering_theta_too_late_falls_back_and_stays_safe(rescue, used, solver):
    positions, actions, _ = run_with_retune("A", 8, {"vase": 0.2}, rescue=rescue, solver=solver)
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


class BrokenDaqp:
    """Stands in for ``daqp.solve``: raises, or reports the iteration limit (exit flag -4)."""

    def __init__(self, raises):
        self.raises = raises

    def __call__(self, H, f, *args, **settings):
        if self.raises:
            raise RuntimeError("solver crashed")
        return np.full(len(f), np.nan), np.nan, -4, {}


class BrokenOsqp:
    """Stands in for ``osqp.OSQP``: raises, or reports the iteration limit."""

    def __init__(self, raises):
        self.raises = raises

    def setup(self, *args, **settings):
        pass

    def update(self, **data):
        pass

    def solve(self, raise_error=None):
        import osqp

        if self.raises:
            raise RuntimeError("solver crashed")

        class Info:
            status_val = int(osqp.SolverStatus.OSQP_MAX_ITER_REACHED)

        class Result:
            info = Info()
            x = None

        return Result()


def break_solver(ctrl, monkeypatch, how):
    """``how``: "cvxpy raises", or "<solver> raises" / "<solver> status" for the direct path."""
    solver, _, mode = how.partition(" ")
    raises = mode == "raises"
    if solver == "cvxpy":
        import cvxpy as cp

        def fail(*args, **kwargs):
            raise cp.SolverError("forced")

        monkeypatch.setattr(ctrl.problem, "solve", fail)
    elif solver == "clarabel":
        monkeypatch.setattr(ctrl._qp.direct, "solver", BrokenSolver(raises))
    elif solver == "daqp":
        import daqp

        # DAQP is called afresh every step: daqp.solve itself fails.
        monkeypatch.setattr(daqp, "solve", BrokenDaqp(raises))
    else:
        import osqp

        # The adapter makes a new workspace after a failed solve: every new one is broken too.
        monkeypatch.setattr(osqp, "OSQP", lambda: BrokenOsqp(raises))
        monkeypatch.setattr(ctrl._qp.adapter, "solver", BrokenOsqp(raises))
        monkeypatch.setattr(ctrl._qp.adapter, "fresh", False)


@pytest.mark.parametrize(
    "backend, how",
    [("cvxpy", "cvxpy raises")] + [("direct", f"{s} {m}") for s in SOLVERS for m in ("raises", "status")],
)
def test_solver_failure_uses_shifted_plan_then_safe_stop(backend, how, monkeypatch):
    plant, ctrl = make(backend=backend, rescue=False, solver="clarabel" if backend == "cvxpy" else how.split()[0])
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


@pytest.mark.parametrize("solver", SOLVERS)
def test_failure_right_after_reset_is_a_safe_stop(solver, monkeypatch):
    plant, ctrl = make(rescue=False, solver=solver)
    x = plant.reset()
    ctrl.reset(x)
    break_solver(ctrl, monkeypatch, f"{solver} raises")
    action = ctrl.act(np.array([-5.0, -5.0, 0.1, 0.3]))
    assert action.fallback == "safe_stop"
    assert "solver_error" in action.status
    np.testing.assert_allclose(action.u, [-0.5, -1.0])


@pytest.mark.parametrize("solver", SOLVERS)
def test_infeasible_state_is_reported_and_falls_back(solver):
    plant, ctrl = make(theta0=0.01, rescue=False, solver=solver)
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


@pytest.mark.parametrize("solver", SOLVERS)
def test_short_horizon_enters_the_toy_bare_and_stays_out_with_rescue(solver):
    # Environment B, trial 3 of the paper's session (θ_vase 0.2, θ_toy 0.8) with horizon 6: the
    # plan is safe for 6 steps but ends too fast to swerve round the toy.
    theta = {"vase": 0.2, "toy": 0.8}
    bare, bare_actions = drive("B", theta, horizon=6, rescue=False, solver=solver)
    assert segment_distance(bare, np.asarray(ENVS["B"]["toy"])) < RADIUS - 0.05
    assert any(a.fallback for a in bare_actions)
    safe, actions = drive("B", theta, horizon=6, solver=solver)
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


@pytest.mark.parametrize("solver", SOLVERS)
def test_solver_failure_with_rescue_uses_an_entry_free_slack_plan(solver, monkeypatch):
    plant, ctrl = make(solver=solver)
    x = plant.reset()
    ctrl.reset(x)
    for _ in range(10):
        x = plant.step(ctrl.act(x).u)
    break_solver(ctrl, monkeypatch, f"{solver} raises")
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
