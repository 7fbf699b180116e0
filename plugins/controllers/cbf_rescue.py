"""The slack QP that CBF-MPC solves when its barrier QP cannot keep an obstacle out.

See "Why a check beyond the horizon" in :mod:`chatmpc_plugins.controllers.cbf_mpc`.

The slack QP ("rescue", built by the controller when first needed) has the same model,
input bounds and barrier over ``rescue_horizon`` steps, both barrier conditions soft with exact
L1 penalties in two tiers: the decay rate h_{i+1} ≥ (1 - θ) h_i - σ_i (1e3 per unit) and staying
out h_{i+1} ≥ -ρ, ρ the deepest entry into each obstacle (1e6 per unit). It is always feasible;
it is linearised first about the plan it starts from followed by braking and then about its own
plan, up to four rounds (each keeps or lowers the entry, as a plan is feasible for the QP
linearised about itself). When every ρ is zero its plan keeps every predicted position outside
every disc of radius R + margin (the tangents under-estimate h).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from chatmpc_plugins.controllers.cbf_qp import _DEFAULT_SOLVER_OPTIONS, _SUCCESS, barrier

if TYPE_CHECKING:
    from chatmpc_plugins.controllers.cbf_params import CbfMpcParams

# The rescue QP's exact penalties (per m² of barrier value): a decay-rate violation is tolerated
# before any entry; both dominate the goal-tracking cost near an obstacle.
_DECAY_PENALTY = 1e3
_ENTRY_PENALTY = 1e6
# A rescue plan is accepted as keeping the obstacles out when its largest entry slack is below
# this (m², the solver's tolerance on a barrier of order R²).
_ENTRY_TOLERANCE = 1e-7
# Rounds of re-linearisation of the rescue QP about its own plan.
_RESCUE_ITERATIONS = 4


class _Rescue:
    """The barrier QP with slack, solved when the hard QP is infeasible (see "Fallback").

    Same model, input bounds and barrier as ``_Problem`` but over ``rescue_horizon`` steps (it
    must see far enough to brake or swerve), with the two barrier conditions soft, exact (L1)
    penalties in two tiers:

        h_{i+1} ≥ (1 - θ) h_i - σ_i      (the decay rate; penalty ``_DECAY_PENALTY`` per unit)
        h_{i+1} ≥ -ρ                     (staying out, ρ the deepest entry per obstacle;
                                          penalty ``_ENTRY_PENALTY`` per unit)
        σ, ρ ≥ 0

    and the goal tracked with the stage weights only, so that the penalties dominate. It is
    always feasible; when every ρ is zero the plan keeps every predicted position outside
    every obstacle (the tangents under-estimate h).
    """

    def __init__(self, A, B, goal_state, centers, radii, params: CbfMpcParams) -> None:
        import cvxpy as cp

        nx, nu = B.shape
        n, H = len(radii), params.rescue_horizon
        self.H, self.n = H, n
        self.goal_state, self.centers, self.radii = goal_state, centers, radii
        self.bound = params.input_bound
        self.e0 = cp.Parameter(nx, name="e0")
        self.theta = cp.Parameter(n, name="theta")
        self.gx = cp.Parameter((n, H), name="gx")
        self.gy = cp.Parameter((n, H), name="gy")
        self.bconst = cp.Parameter((n, H), name="bconst")
        self.h0 = cp.Parameter(n, name="h0")
        self.z = cp.Variable((nx, H), name="e")
        self.U = cp.Variable((nu, H), name="u")
        drift = ((A - np.eye(nx)) @ goal_state).reshape(nx, 1)
        E_prev = cp.hstack([cp.reshape(self.e0, (nx, 1), order="F"), self.z[:, :-1]])
        constraints = [
            self.z == A @ E_prev + B @ self.U + drift, self.U <= self.bound, self.U >= -self.bound,
        ]
        # The deepest entry into each obstacle over the plan: a sum over steps would favour
        # pushing through an obstacle quickly over braking.
        self.entry = cp.Variable(n, nonneg=True, name="entry")
        decay = cp.Variable((n, H), nonneg=True, name="decay")
        h, keep, defined = barrier(self, self.z, n, H)
        constraints += [
            *defined,
            h[:, 1:] >= cp.multiply(keep, h[:, :-1]) - decay,
            h[:, 1:] >= -cp.reshape(self.entry, (n, 1), order="F") @ np.ones((1, H)),
        ]
        objective = (
            params.stage_state_weight * cp.sum_squares(self.z)
            + params.stage_input_weight * cp.sum_squares(self.U)
            + _DECAY_PENALTY * cp.sum(decay)
            + _ENTRY_PENALTY * cp.sum(self.entry)
        )
        self.problem = cp.Problem(cp.Minimize(objective), constraints)
        # The controller's solver_options are Clarabel settings only when its solver is Clarabel.
        own = params.solver_options if params.solver == "clarabel" else {}
        self.solver_options = {**_DEFAULT_SOLVER_OPTIONS, **own}

    def best(self, x: np.ndarray, theta: np.ndarray, reference: np.ndarray):
        """(U, E, largest entry) of the plan that enters least, or None when no round solved.

        Sequential convex programming: linearised first about ``reference`` (where the robot
        goes if it follows the rest of its last plan and then brakes), then about its own last
        plan, up to ``_RESCUE_ITERATIONS`` times. A plan is feasible for the QP linearised about
        itself with no more slack (the tangent at p̄ equals h(p̄)), so every round keeps or lowers
        the entry; it stops once no obstacle is entered.
        """
        best = None
        for _ in range(_RESCUE_ITERATIONS):
            try:
                found = self.solve(x, theta, reference)
            except Exception:  # noqa: BLE001 - the loop must go on whatever the solver does
                found = None
            if found is None:
                break
            if best is None or found[2] < best[2]:
                best = found
            if found[2] <= _ENTRY_TOLERANCE:
                break
            reference = found[1][:2].T
        return best

    def solve(self, x: np.ndarray, theta: np.ndarray, reference: np.ndarray):
        """(U (nu, H), predicted states (nx, H), largest entry) linearised about ``reference``
        (H, 2), or None when the solver fails."""
        import cvxpy as cp

        e0 = x - self.goal_state
        c, r2 = self.centers, self.radii**2
        self.e0.value = e0
        self.theta.value = np.asarray(theta, dtype=float)
        ref = reference - self.goal_state[:2]
        rc = c - self.goal_state[:2]
        self.gx.value = 2.0 * (ref[None, :, 0] - rc[:, 0:1])
        self.gy.value = 2.0 * (ref[None, :, 1] - rc[:, 1:2])
        self.bconst.value = (rc**2).sum(axis=1)[:, None] - (ref**2).sum(axis=1)[None, :] - r2[:, None]
        self.h0.value = ((x[:2] - c) ** 2).sum(axis=1) - r2
        self.problem.solve(solver=cp.CLARABEL, **self.solver_options)
        if self.problem.status not in _SUCCESS or self.U.value is None:
            return None
        U = np.array(self.U.value)
        E = np.array(self.z.value) + self.goal_state[:, None]
        if not (np.all(np.isfinite(U)) and np.all(np.isfinite(E))):
            return None
        return U, E, float(np.max(self.entry.value, initial=0.0))
