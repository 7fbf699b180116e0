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

import importlib.util
import warnings
from typing import TYPE_CHECKING

import numpy as np

from chatmpc_core import ComponentError
from chatmpc_plugins.controllers.cbf_solvers import ADAPTERS


if TYPE_CHECKING:
    from chatmpc_plugins.controllers.cbf_params import CbfMpcParams


def compiled_kernels(choice: str):
    """The module ``cbf_kernels``, its kernels compiled (or loaded from the cache), for
    ``kernels: numba``, or ``auto`` with numba installed; None for the numpy path."""
    if choice == "numpy" or (choice == "auto" and importlib.util.find_spec("numba") is None):
        return None
    try:
        from chatmpc_plugins.controllers import cbf_kernels

        cbf_kernels.warm_up()
    except Exception as exc:  # noqa: BLE001 - numba missing, or it cannot compile here
        if choice == "auto":
            warnings.warn(f"cbf_mpc: numba kernels unavailable ({type(exc).__name__}: {exc}); using numpy",
                          RuntimeWarning, stacklevel=2)
            return None
        raise ComponentError(
            f"kernels 'numba' needs a working numba (pip install numba): {type(exc).__name__}: {exc}; "
            "kernels: numpy runs without it", "kernels",
        ) from None
    return cbf_kernels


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

    A step is a few dozen microseconds, so everything that depends only on the model, the
    weights, the bounds and θ is built beforehand, and a step is a dozen array operations into
    preallocated buffers. With goal-relative reference points r_i, centres c_o and free positions
    f_i (where x(i) goes with u = 0), the tangent of h_o about r_i at f_i is
    2 r_i·f_i - |r_i|² - 2 c_o·f_i + |c_o|² - R_o²: one product of e0 gives q, the f_i, the
    c_o-terms and the free rollout at once; the r-terms are added to it. A barrier row is a
    combination of two steps' tangent gradients 2 (r_i - c_o)·Γ_i (Γ_i: the position rows of step
    i): G = W Γ with W = K2 ⊙ r - KC, where K2 and KC (fixed for θ) hold the rows' +1 and -(1 - θ_o)
    coefficients; the bounds l = K h are one product with the matrix K of those coefficients.
    """

    def __init__(self, A, B, goal_state, obstacles, params: CbfMpcParams, theta: np.ndarray, kernels=None):
        nx, nu = B.shape
        self.kernels = kernels  # the module cbf_kernels (compiled data and states), or None: numpy
        self.checks_finite = kernels is not None  # solve() then reports a non-finite plan itself
        H, n = params.horizon, len(obstacles)
        self.nx, self.nu, self.H, self.n = nx, nu, H, n
        self.nvar, self.bound = H * nu, params.input_bound
        self.exact_states = True  # plans are the model's rollout of u, not a solver's estimate
        self.goal_state = goal_state
        self.centers = np.array([o.center for o in obstacles], dtype=float).reshape(n, 2)
        self.radii = np.array([o.radius for o in obstacles], dtype=float) + params.margin
        c = self.centers - goal_state[:2]
        self._c = c

        Phi, Gam, delta = prediction(A, B, H, (A - np.eye(nx)) @ goal_state)
        # Plan states (nx, H) from u: [Φ | Γ] [e0; u] + δ, the goal added back.
        self._predict = np.hstack([Phi, Gam])
        self._offset = delta + np.tile(goal_state, H)
        self._Gam = np.ascontiguousarray(Gam)
        weights = np.full((H, nx), params.stage_state_weight)
        weights[-1] += params.terminal_weight
        WG = weights.reshape(-1, 1) * Gam
        P = 2.0 * (Gam.T @ WG + params.stage_input_weight * np.eye(self.nvar))
        self.P = np.ascontiguousarray(0.5 * (P + P.T))
        # One product of e0 gives: q, the free positions f_0..f_H (x row, then y row), the
        # c-terms -2 c_o·f_i + |c_o|² - R_o² of h (n, H + 1), and the free rollout (the plan's
        # states at u = 0, the goal added back).
        pos = [np.vstack([np.eye(nx)[d], Phi[d::nx]]) for d in (0, 1)]
        pos_0 = [np.concatenate([[0.0], delta[d::nx]]) for d in (0, 1)]
        F_e0, F_1 = np.vstack(pos), np.concatenate(pos_0)  # (2 (H + 1), nx), (2 (H + 1),)
        const = (c**2).sum(axis=1) - self.radii**2
        h_e0 = -2.0 * np.einsum("od,dik->oik", c, F_e0.reshape(2, H + 1, nx)).reshape(n * (H + 1), nx)
        h_1 = (-2.0 * c @ F_1.reshape(2, H + 1) + const[:, None]).ravel()
        self._from_e0 = np.ascontiguousarray(np.vstack([2.0 * WG.T @ Phi, F_e0, h_e0, Phi]))
        self._from_1 = np.concatenate([2.0 * WG.T @ delta, F_1, h_1, self._offset])
        self._out = np.empty(self._from_1.size)
        cut = np.cumsum([self.nvar, 2 * (H + 1), n * (H + 1)])
        self._q = self._out[: cut[0]]
        self._F = self._out[cut[0] : cut[1]].reshape(2, H + 1)
        self._h = self._out[cut[1] : cut[2]]  # h at u = 0, flat (n, H + 1), once the r-terms are in
        self._free = self._out[cut[2] :]
        self._h2 = self._h.reshape(n, H + 1)
        # A row of G is live when an input moves h at step i + 1 or at step i.
        gains = np.stack([Gam[0::nx], Gam[1::nx]], axis=1)  # (H, 2, nvar): Γ_i
        moves = np.abs(gains).sum(axis=(1, 2)) > 0
        self.live = np.flatnonzero(moves | np.concatenate([[False], moves[:-1]]))
        self.dead = np.setdiff1d(np.arange(H), self.live)
        self.m = self.live.size * n
        # The gradients' rows, x then y, of steps 1..H: W (m, 2H) times this is G.
        self._gains = np.ascontiguousarray(2.0 * gains.transpose(1, 0, 2).reshape(2 * H, self.nvar))
        self._G = np.empty((self.m, self.nvar))
        self._W = np.empty((self.m, 2, H))
        self._W2 = self._W.reshape(self.m, 2 * H)
        # DAQP's lower bounds (the inputs', then the live rows' obstacle by obstacle, which are
        # the solver's own buffer), then the rows no input changes.
        self._bounds_lower = np.empty(self.nvar + self.m + self.dead.size * n)
        self._bounds_lower[: self.nvar] = -self.bound
        self.bounded_lower = self._bounds_lower[: self.nvar + self.m]
        self._lower_all = self._bounds_lower[self.nvar :]
        self.lower = self._lower_all[: self.m]
        self._dead_lower = self._lower_all[self.m :]
        self._R = np.empty((2, H + 1))
        self._t = np.empty((2, H + 1))
        self._rf = np.empty(H + 1)
        self._z = np.empty(H * nx)
        if kernels is not None:  # the same data, packed for the kernels
            self._lin = np.ascontiguousarray(np.hstack([self._from_e0, self._from_1[:, None]]))
            self._steps = np.concatenate([self.live, self.dead]).astype(np.intp)
            self._obst = np.zeros((n, 3))
            self._obst[:, :2] = c
            self._no_reference = np.zeros((H, 2))
            self._E = self._z.reshape(H, nx).T  # the plan's states (nx, H), a view of the buffer
        self.set_theta(theta)
        self.adapter = ADAPTERS[params.solver](self, params.solver_options)
        self.load(goal_state + 1.0, None)

    # --- the controller's interface ---------------------------------------------------------

    def set_theta(self, theta: np.ndarray) -> None:
        self.theta = np.array(theta, dtype=float)
        keep = 1.0 - self.theta
        H, n, L = self.H, self.n, self.live.size
        # K (rows, n (H + 1)): row (o, i) of the barrier is h[o, i + 1] - (1 - θ_o) h[o, i].
        rows = [(o, i) for o in range(n) for i in self.live] + [(o, i) for o in range(n) for i in self.dead]
        K = np.zeros((len(rows), n * (H + 1)))
        for r, (o, i) in enumerate(rows):
            K[r, o * (H + 1) + i] = keep[o]
            K[r, o * (H + 1) + i + 1] = -1.0  # G u ≥ l: l = (1 - θ) h_i - h_{i+1} at u = 0
        self._K = K
        # The gradient of row (o, i) in the tangents' gradients of steps 1..H (step 0 has none).
        Kg = -K[: n * L].reshape(n * L, n, H + 1)[np.arange(n * L), np.repeat(np.arange(n), L), 1:]
        self._K2 = np.ascontiguousarray(np.broadcast_to(Kg[:, None, :], (n * L, 2, H)))
        owner = np.repeat(np.arange(n), L)
        self._KC = np.ascontiguousarray(self._K2 * self._c[owner][:, :, None])
        if self.kernels is not None:
            self._obst[:, 2] = keep

    def load(self, x: np.ndarray, reference: np.ndarray | None) -> None:
        """Keep x(k) and the reference (H, 2) of the next solve (the data are built there)."""
        if self.kernels is not None:  # the kernels read exactly these shapes (no bounds checks)
            if reference is not None:
                reference = np.ascontiguousarray(reference, dtype=float)
            if np.shape(x) != (self.nx,) or (reference is not None and reference.shape != (self.H, 2)):
                raise ValueError(
                    f"cbf_mpc: the state must have shape ({self.nx},) and the reference ({self.H}, 2); got "
                    f"{np.shape(x)} and {None if reference is None else reference.shape}"
                )
        self.e0 = x - self.goal_state
        self.reference = reference

    def prime(self) -> None:
        """Start the next solve from a fresh workspace (no warm start from another episode)."""
        self.adapter.fresh = True

    def solve(self):
        """(status, U (nu, H), predicted states (nx, H)); the arrays are None on failure.
        The states are a buffer of this QP, valid until the next solve."""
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
        if self.kernels is not None:
            if not self.kernels.states(self._Gam, u, self._free, self._z):
                return "solver_error (non-finite solution)", None, None
            return status, u.reshape(self.H, self.nu).T, self._E
        else:
            z = np.matmul(self._Gam, u, out=self._z)
            z += self._free
        return status, u.reshape(self.H, self.nu).T, z.reshape(self.H, self.nx).T

    # --- data -------------------------------------------------------------------------------

    def data(self):
        """(q, G (m, nvar), l (m,), largest violation of the rows no input changes); q, G and l
        are buffers of this QP, overwritten by the next call."""
        if self.kernels is not None:
            reference = self.reference
            violation = self.kernels.condensed_data(
                self.e0, self.goal_state, self._no_reference if reference is None else reference,
                reference is not None, self._lin, self._out, self.H, self.nvar, self._obst, self._steps,
                self.live.size, self._gains, self._G, self._lower_all, self._R,
            )
            return self._q, self._G, self.lower, violation
        np.matmul(self._from_e0, self.e0, out=self._out)
        self._out += self._from_1
        F, R, t = self._F, self._R, self._t  # R: tangent points (x row, y row), p0 first
        if self.reference is None:
            R[:] = F[:, :1]
        else:
            R[:, 0] = F[:, 0]
            np.subtract(self.reference.T, self.goal_state[:2, None], out=R[:, 1:])
        # The r-terms of h at u = 0, steps 0..H: r·(2f - r) (h(x(0)) exactly at step 0).
        np.subtract(F, R, out=t)
        t += F
        t *= R
        np.add(t[0], t[1], out=self._rf)
        self._h2 += self._rf
        np.matmul(self._K, self._h, out=self._lower_all)
        W = np.multiply(self._K2, R[None, :, 1:], out=self._W)
        W -= self._KC
        np.matmul(self._W2, self._gains, out=self._G)
        dead = self._dead_lower
        violation = float(dead.max()) if dead.size else -np.inf
        return self._q, self._G, self.lower, violation
