"""The CBF-MPC barrier QP condensed onto the inputs, for the dense and ADMM solvers.

Used by :mod:`chatmpc_plugins.controllers.cbf_mpc` (``solver: daqp`` or ``osqp``). The problem is
the one ``cbf_qp`` builds with cvxpy, with the predicted states and the barrier values h
eliminated: the model is linear, so e = Φ e0 + Γ u + δ (e the goal-relative states
e(1..H), u = [u(0); ...; u(H-1)]), and the QP becomes

    min ½ uᵀ P u + qᵀ u   s.t.   -input_bound ≤ u ≤ input_bound,   G u ≥ l

with P fixed (it depends on the weights only), q affine in e0, and one row of G per obstacle
and step: h_o(x(i+1)) - (1 - θ_o) h_o(x(i)) ≥ 0 with the tangents of h_o about the reference.
Rows that no input can change (for the double integrator the position x(1) does not depend on
u(0)) are checked here instead of being handed to the solver: they hold or the QP is infeasible.

The solvers are in ``cbf_solvers``: DAQP solves afresh every step (or, with ``warm_start``,
keeps a workspace), OSQP keeps one workspace updated in place and warm-started. A kept
workspace lasts one episode (``reset`` of the controller starts a fresh one), so an episode's
numbers never depend on what was solved before it. That this QP is the cvxpy one is checked by
the tests (its objective and barrier rows, and the same closed loops as Clarabel's).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from chatmpc_plugins.controllers.cbf_solvers import ADAPTERS


if TYPE_CHECKING:
    from chatmpc_plugins.controllers.cbf_params import CbfMpcParams


def prediction(A: np.ndarray, B: np.ndarray, H: int, drift: np.ndarray):
    """(Φ, Γ, δ) with [x(1); ...; x(H)] = Φ x(0) + Γ [u(0); ...; u(H-1)] + δ for
    x(i+1) = A x(i) + B u(i) + drift."""
    nx, nu = B.shape
    Phi = np.empty((H * nx, nx))
    Gam = np.zeros((H * nx, H * nu))
    delta = np.empty(H * nx)
    power, offset = np.eye(nx), np.zeros(nx)
    for i in range(H):
        rows = slice(i * nx, (i + 1) * nx)
        if i:
            Gam[rows, : i * nu] = A @ Gam[rows.start - nx : rows.start, : i * nu]
        Gam[rows, i * nu : (i + 1) * nu] = B
        power, offset = A @ power, A @ offset + drift
        Phi[rows], delta[rows] = power, offset
    return Phi, Gam, delta


class _Condensed:
    """The barrier QP in u alone; same interface as ``cbf_qp._Problem`` for the controller.

    The data are built with as few array operations as possible (a step is a few dozen
    microseconds). With goal-relative reference points r_i, centres c_o and free positions
    f_i (where x(i) goes with u = 0), the tangent of h_o about r_i at a position p is
    2 r_i·p - 2 c_o·p + |c_o|² - R_o² - |r_i|², so each step needs the products r_i·Γ_i (Γ_i: the
    position rows of step i) once for all obstacles; c_o·Γ_i is fixed for the run.
    """

    def __init__(self, A, B, goal_state, obstacles, params: CbfMpcParams, theta: np.ndarray):
        nx, nu = B.shape
        H, n = params.horizon, len(obstacles)
        self.nx, self.nu, self.H, self.n = nx, nu, H, n
        self.nvar, self.bound = H * nu, params.input_bound
        self.exact_states = True  # plans are the model's rollout of u, not a solver's estimate
        self.goal_state = goal_state
        self.centers = np.array([o.center for o in obstacles], dtype=float).reshape(n, 2)
        self.radii = np.array([o.radius for o in obstacles], dtype=float) + params.margin
        c = self.centers - goal_state[:2]

        Phi, Gam, delta = prediction(A, B, H, (A - np.eye(nx)) @ goal_state)
        # Plan states (nx, H) from u: [Φ | Γ] [e0; u] + δ, the goal added back.
        self._predict = np.hstack([Phi, Gam])
        self._offset = delta + np.tile(goal_state, H)
        weights = np.full((H, nx), params.stage_state_weight)
        weights[-1] += params.terminal_weight
        WG = weights.reshape(-1, 1) * Gam
        P = 2.0 * (Gam.T @ WG + params.stage_input_weight * np.eye(self.nvar))
        self.P = 0.5 * (P + P.T)
        # One product gives q and the free positions f_0..f_H (x rows, then y rows) from e0.
        pos = [np.vstack([np.eye(nx)[d], Phi[d::nx]]) for d in (0, 1)]
        pos_0 = [np.concatenate([[0.0], delta[d::nx]]) for d in (0, 1)]
        self._from_e0 = np.vstack([2.0 * WG.T @ Phi, *pos])
        self._from_1 = np.concatenate([2.0 * WG.T @ delta, *pos_0])
        # A row of G is live when an input moves h at step i + 1 or at step i.
        gains = np.stack([Gam[0::nx], Gam[1::nx]], axis=1)  # (H, 2, nvar): Γ_i
        moves = np.abs(gains).sum(axis=(1, 2)) > 0
        self.live = np.flatnonzero(moves | np.concatenate([[False], moves[:-1]]))
        self.dead = np.setdiff1d(np.arange(H), self.live)
        self.m = self.live.size * n
        # Slices where the live rows are one contiguous run (the usual case): no gathering.
        contiguous = self.live.size and self.live[-1] - self.live[0] + 1 == self.live.size
        first = int(self.live[0]) if self.live.size else 0
        self._rows = slice(first, first + self.live.size) if contiguous else self.live
        self._rows_next = slice(first + 1, first + 1 + self.live.size) if contiguous else self.live + 1
        self._dead = int(self.dead[0]) if self.dead.size == 1 else self.dead
        self._gains2 = 2.0 * gains
        self._c_gains2 = np.einsum("od,idj->oij", c, self._gains2)  # 2 c_o·Γ_i
        self._minus_2c = -2.0 * c
        self._const = ((c**2).sum(axis=1) - self.radii**2)[:, None]
        # h's gradients M[o, 1 + i] at steps i = 0..H-1 (M[o, 0] = 0: h(x(0)) is fixed).
        self._M = np.zeros((n, H + 1, self.nvar))
        self._r_gains = np.empty((H, 1, self.nvar))
        self._R = np.empty((2, H + 1))
        self.set_theta(theta)
        self.adapter = ADAPTERS[params.solver](self, params.solver_options)
        self.load(goal_state + 1.0, None)

    # --- the controller's interface ---------------------------------------------------------

    def set_theta(self, theta: np.ndarray) -> None:
        self.theta = np.array(theta, dtype=float)
        self._keep = (1.0 - self.theta)[:, None]
        self._keep3 = self._keep[:, :, None]

    def load(self, x: np.ndarray, reference: np.ndarray | None) -> None:
        """Keep x(k) and the reference (H, 2) of the next solve (the data are built there)."""
        self.e0 = x - self.goal_state
        self.reference = reference

    def prime(self) -> None:
        """Start the next solve from a fresh workspace (no warm start from another episode)."""
        self.adapter.fresh = True

    def solve(self):
        """(status, U (nu, H), predicted states (nx, H)); the arrays are None on failure."""
        q, G, lower, violation = self.data()
        # A barrier row may miss by the solver's tolerance (m², on a barrier of order R²): a row
        # no input changes is often active to the last solve's accuracy (that plan made
        # h(x(1)) = (1 - θ) h(x(0))); and a QP infeasible by less is one an interior-point solver
        # calls solved (Clarabel returns such plans, 1e-7 inside), so it is solved once more
        # with every barrier row relaxed by half of it before it counts as infeasible (half: the
        # next step's fixed row, that plan's first, then still passes).
        tolerance = self.adapter.tolerance
        if violation > tolerance:
            return "infeasible", None, None
        status, u = self.adapter.solve(q, G, lower)
        if u is None and status.startswith("infeasible"):
            status, u = self.adapter.solve(q, G, lower - 0.5 * tolerance)
        if u is None:
            return status, None, None
        z = self._predict @ np.concatenate((self.e0, u)) + self._offset
        return status, u.reshape(self.H, self.nu).T, z.reshape(self.H, self.nx).T

    # --- data -------------------------------------------------------------------------------

    def data(self):
        """(q, G (m, nvar), l (m,), largest violation of the rows no input changes)."""
        nvar = self.nvar
        out = self._from_e0 @ self.e0 + self._from_1
        F = out[nvar:].reshape(2, -1)  # free positions f_0 = p0, f_1..f_H (goal-relative)
        R = self._R  # tangent points (x row, y row): p0 (exact h at step 0), then the reference
        if self.reference is None:
            R[:] = F[:, :1]
        else:
            R[:, 0] = F[:, 0]
            np.subtract(self.reference.T, self.goal_state[:2, None], out=R[:, 1:])
        # h at u = 0, steps 0..H: tangent about r_i at f_i (h(x(0)) exactly at step 0).
        rf = R * (2.0 * F - R)
        h = self._minus_2c @ F + (rf[0] + rf[1]) + self._const
        lower = self._keep * h[:, :-1] - h[:, 1:]  # (n, H): G u ≥ lower
        np.matmul(R.T[1:, None, :], self._gains2, out=self._r_gains)
        M = self._M
        np.subtract(self._r_gains.reshape(1, self.H, nvar), self._c_gains2, out=M[:, 1:])
        rows = self._rows
        G = M[:, self._rows_next] - self._keep3 * M[:, rows]
        violation = lower[:, self._dead].max(initial=-np.inf) if self.dead.size else -np.inf
        return out[:nvar], G.reshape(self.m, nvar), lower[:, rows].ravel(), float(violation)
