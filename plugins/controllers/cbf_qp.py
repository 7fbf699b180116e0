"""The CBF-MPC barrier QP, compiled once, and the fast path that feeds it to Clarabel.

``problem.solve`` (``backend: cvxpy``) uses the controller's ``solver``; the direct path here is
Clarabel's (``cbf_condensed`` is DAQP's and OSQP's).

Used by :mod:`chatmpc_plugins.controllers.cbf_mpc` (the controller and its documentation).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from chatmpc_plugins.controllers.cbf_solvers import cvxpy_options

if TYPE_CHECKING:
    from chatmpc_plugins.controllers.cbf_params import CbfMpcParams

_SUCCESS = ("optimal", "optimal_inaccurate")
# Clarabel's status names in cvxpy's vocabulary, so both backends report the same words.
_CLARABEL_STATUS = {
    "Solved": "optimal",
    "AlmostSolved": "optimal_inaccurate",
    "PrimalInfeasible": "infeasible",
    "AlmostPrimalInfeasible": "infeasible_inaccurate",
    "DualInfeasible": "unbounded",
    "AlmostDualInfeasible": "unbounded_inaccurate",
    "MaxIterations": "user_limit",
    "MaxTime": "user_limit",
}
# Settings that differ from Clarabel's defaults: a controller must not print every step, and a
# QP of a few hundred variables solves faster on one thread than it spends starting more.
from chatmpc_plugins.controllers.cbf_solvers import _DEFAULT_SOLVER_OPTIONS, _clarabel_settings  # noqa: F401 - used by cbf_rescue too


def _to_status(raw: Any) -> str:
    text = str(raw)
    if text in _CLARABEL_STATUS:
        return _CLARABEL_STATUS[text]
    return "solver_error"


def barrier(qp, E, n: int, H: int):
    """The linearised barrier along predicted positions ``E[:2]`` (goal-relative): the variable
    h (n, H + 1) with h[:, 0] = h(x0) and h[:, i] the tangent bound at step i, the factor
    (1 - θ) per obstacle and step, and the equalities that define h. ``qp`` holds the parameters
    theta, gx, gy, bconst and h0 (``_Problem`` and the slack QP)."""
    import cvxpy as cp

    h = cp.Variable((n, H + 1), name="h")
    spread = np.ones((n, 1))
    keep = cp.reshape(1 - qp.theta, (n, 1), order="F") @ np.ones((1, H))
    defined = [
        h[:, 0] == qp.h0,
        h[:, 1:] == cp.multiply(qp.gx, spread @ E[0:1, :]) + cp.multiply(qp.gy, spread @ E[1:2, :]) + qp.bconst,
    ]
    return h, keep, defined


class _Problem:
    """The parametrised QP, built once; ``solve`` reads the current parameter values."""

    def __init__(self, A, B, goal_state, obstacles, params: CbfMpcParams, theta: np.ndarray):
        import cvxpy as cp
        import scipy.sparse as sp

        nx, nu = B.shape
        H = params.horizon
        n = len(obstacles)
        self.nx, self.nu, self.H, self.n = nx, nu, H, n
        self.goal_state = goal_state
        self.centers = np.array([o.center for o in obstacles], dtype=float).reshape(n, 2)
        self.radii = np.array([o.radius for o in obstacles], dtype=float) + params.margin
        # Goal-relative coordinates keep the objective a pure quadratic form of a variable, which
        # cvxpy passes to the solver without auxiliary copies.
        self.rel_centers = self.centers - goal_state[:2]

        self.z = cp.Variable(nx * H, name="e")
        self.U = cp.Variable((nu, H), name="u")
        E = cp.reshape(self.z, (nx, H), order="F")
        self.e0 = cp.Parameter(nx, name="e0")
        drift = ((A - np.eye(nx)) @ goal_state).reshape(nx, 1)
        E_prev = cp.hstack([cp.reshape(self.e0, (nx, 1), order="F"), E[:, :-1]])
        bound = params.input_bound
        constraints = [E == A @ E_prev + B @ self.U + drift, self.U <= bound, self.U >= -bound]

        self.theta = cp.Parameter(n, name="theta")
        self.gx = cp.Parameter((n, H), name="gx")
        self.gy = cp.Parameter((n, H), name="gy")
        self.bconst = cp.Parameter((n, H), name="bconst")
        self.h0 = cp.Parameter(n, name="h0")
        if n:
            h, keep, defined = barrier(self, E, n, H)
            constraints += [*defined, h[:, 1:] >= cp.multiply(keep, h[:, :-1])]

        weights = np.full((nx, H), params.stage_state_weight)
        weights[:, -1] += params.terminal_weight
        objective = cp.quad_form(self.z, sp.diags(weights.ravel(order="F")), assume_PSD=True)
        objective = objective + params.stage_input_weight * cp.sum_squares(self.U)
        self.problem = cp.Problem(cp.Minimize(objective), constraints)

        self.solver = params.solver
        self.exact_states = False  # the solver's states meet the model to its tolerance only
        self.checks_finite = False  # the controller checks the solution is finite
        self.solver_options = cvxpy_options(params.solver, params.solver_options)
        self.values: dict[int, np.ndarray] = {}
        self.set_theta(theta)
        # cvxpy needs values to compile; the first act overwrites them.
        self.load(goal_state + 1.0, None)
        self.sync()
        self.direct = None
        if params.backend == "direct" and params.solver == "clarabel":
            self.direct = _DirectClarabel.build(self)

    def set_theta(self, theta: np.ndarray) -> None:
        value = np.array(theta, dtype=float)
        self.theta.value = value
        self.values[self.theta.id] = value

    def load(self, x: np.ndarray, reference: np.ndarray | None) -> None:
        """Compute x(k) and the tangents about ``reference`` (H, 2) for the next solve.

        The values are kept in ``self.values`` and written into the cvxpy parameters only by
        ``sync``: the direct path reads them as they are, and cvxpy's validation of every
        assignment would cost a third of a step.
        """
        e0 = x - self.goal_state
        p0 = e0[:2]
        ref = np.tile(p0, (self.H, 1)) if reference is None else reference - self.goal_state[:2]
        c = self.rel_centers
        r2 = self.radii**2
        values = self.values
        values[self.e0.id] = e0
        values[self.gx.id] = 2.0 * (ref[None, :, 0] - c[:, 0:1])
        values[self.gy.id] = 2.0 * (ref[None, :, 1] - c[:, 1:2])
        values[self.bconst.id] = (
            (c**2).sum(axis=1)[:, None] - (ref**2).sum(axis=1)[None, :] - r2[:, None]
        )
        values[self.h0.id] = ((p0 - c) ** 2).sum(axis=1) - r2

    def sync(self) -> None:
        """Write the values of the last ``load`` into the cvxpy parameters."""
        for parameter in (self.e0, self.gx, self.gy, self.bconst, self.h0):
            parameter.value = self.values[parameter.id]

    def solve(self) -> tuple[str, np.ndarray | None, np.ndarray | None]:
        """(status, U (nu, H), predicted states (nx, H)); the arrays are None on failure."""
        if self.direct is not None:
            return self.direct.solve()
        import cvxpy as cp

        self.sync()
        self.problem.solve(solver=getattr(cp, self.solver.upper()), **self.solver_options)
        status = self.problem.status
        if status not in _SUCCESS or self.U.value is None:
            return status, None, None
        E = np.reshape(self.z.value, (self.nx, self.H), order="F") + self.goal_state[:, None]
        return status, np.array(self.U.value), E


class _DirectClarabel:
    """Clarabel fed with the data cvxpy's compiled, parametrised program gives.

    cvxpy compiles the DPP problem into an affine map from the stacked parameter vector to the
    entries of the conic program (P, q, A, b). Applying it through cvxpy rebuilds scipy matrices
    every call and costs about as much as the solve itself; here the map is restricted once to
    Clarabel's fixed sparsity pattern, so a step is three sparse products, an in-place update of
    one solver (no new symbolic factorisation) and the solve.
    """

    @classmethod
    def build(cls, qp: _Problem) -> "_DirectClarabel | None":
        try:
            direct = cls(qp)
        except (AttributeError, KeyError, TypeError, ValueError, IndexError):
            return None
        return direct if direct.matches_cvxpy() else None

    def __init__(self, qp: _Problem) -> None:
        import clarabel
        import cvxpy as cp
        import scipy.sparse as sp

        self.qp = qp
        data, _, _ = qp.problem.get_problem_data(cp.CLARABEL, solver_opts=qp.solver_options)
        self.reference_data = data
        program = data[cp.settings.PARAM_PROB]
        dims = data["dims"]
        if dims.soc or dims.psd or dims.exp or dims.p3d or dims.pnd:
            raise ValueError("only zero and nonnegative cones are expected")
        nvar = program.x.size

        self.slots = []
        constant_cols = []
        for pid, col in program.param_id_to_col.items():
            if pid in qp.values:
                self.slots.append((col, col + program.param_id_to_size[pid], pid))
            else:
                constant_cols.append(col)
        self.pvec = np.zeros(program.total_param_size + 1)
        self.pvec[constant_cols] = 1.0

        program.reduced_A.cache(keep_zeros=False)
        self.A_map, self.A_pattern, self.b_map = self._split_matrix_and_offset(
            program.reduced_A.reduced_mat, program.reduced_A.problem_data_index, nvar, sign=-1.0
        )
        program.reduced_P.cache(keep_zeros=False)
        self.P_map, self.P_pattern, _ = self._split_matrix_and_offset(
            program.reduced_P.reduced_mat, program.reduced_P.problem_data_index, nvar,
            upper_only=True,
        )
        q_tensor = sp.csr_array(program.q)
        self.q_map = q_tensor[:nvar]
        # The objective does not depend on θ or the state here; then the solver keeps it and
        # each step sends only A and b.
        parameter_cols = np.setdiff1d(np.arange(self.pvec.size), constant_cols)
        self.objective_varies = any(
            m[:, parameter_cols].count_nonzero() for m in (self.P_map, self.q_map)
        )

        self.u_cols = self._columns(program, qp.U)
        self.z_cols = self._columns(program, qp.z)

        self.cones = []
        if dims.zero:
            self.cones.append(clarabel.ZeroConeT(dims.zero))
        if dims.nonneg:
            self.cones.append(clarabel.NonnegativeConeT(dims.nonneg))
        self.settings = _clarabel_settings(qp.solver_options)
        self.solver = None
        self._primed: tuple[np.ndarray, np.ndarray] | None = None

    def prime(self) -> None:
        """A new solver created from the current data (its scaling then comes from them)."""
        import clarabel

        P_values, q, A_values, b = self._data()
        P, A = self._matrices(P_values, A_values)
        self.solver = clarabel.DefaultSolver(P, q, A, b, self.cones, self.settings)
        self._primed = (A_values, b)

    @staticmethod
    def _columns(program, variable) -> slice:
        start = program.var_id_to_col[variable.id]
        return slice(start, start + variable.size)

    @staticmethod
    def _split_matrix_and_offset(tensor, index, nvar, sign=1.0, upper_only=False):
        """Sparse maps parameter vector → CSC values of the matrix part, and → dense offset.

        cvxpy stores the matrix [M | offset] column by column; entries that land on the same
        position are summed, and for P only the upper triangle is kept (Clarabel's convention).
        """
        import scipy.sparse as sp

        indices, indptr, shape = index
        nrows = shape[0]
        rows = np.asarray(indices)
        cols = np.repeat(np.arange(shape[1]), np.diff(indptr))
        tensor = sp.csr_array(tensor)
        in_matrix = cols < nvar
        if upper_only:
            in_matrix &= rows <= cols
        keys = cols[in_matrix] * nrows + rows[in_matrix]
        positions, slot = np.unique(keys, return_inverse=True)
        gather = sp.csr_array(
            (np.full(slot.size, sign), (slot, np.arange(slot.size))),
            shape=(positions.size, slot.size),
        )
        matrix_map = sp.csr_array(gather @ tensor[np.flatnonzero(in_matrix)])
        pattern_cols = positions // nrows
        pattern_rows = positions % nrows
        colptr = np.concatenate([[0], np.cumsum(np.bincount(pattern_cols, minlength=nvar))])
        pattern = (pattern_rows.astype(np.int64), colptr.astype(np.int64), (nrows, nvar))

        in_offset = np.flatnonzero(cols == nvar)
        offset_map = None
        if not upper_only:
            scatter = sp.csr_array(
                (np.ones(in_offset.size), (rows[in_offset], np.arange(in_offset.size))),
                shape=(nrows, in_offset.size),
            )
            offset_map = sp.csr_array(scatter @ tensor[in_offset])
        return matrix_map, pattern, offset_map

    def _data(self, objective: bool = True):
        """(P values, q, A values, b) for the current parameters; P and q None if not asked."""
        values = self.qp.values
        for start, stop, pid in self.slots:
            self.pvec[start:stop] = np.ravel(values[pid], order="F")
        p = self.pvec
        if not objective:
            return None, None, self.A_map @ p, self.b_map @ p
        return self.P_map @ p, self.q_map @ p, self.A_map @ p, self.b_map @ p

    def _matrices(self, P_values, A_values):
        import scipy.sparse as sp

        rows, colptr, shape = self.P_pattern
        P = sp.csc_matrix((P_values, rows, colptr), shape=(shape[1], shape[1]))
        rows, colptr, shape = self.A_pattern
        A = sp.csc_matrix((A_values, rows, colptr), shape=shape)
        return P, A

    def matches_cvxpy(self) -> bool:
        import scipy.sparse as sp

        ref = self.reference_data
        P_values, q, A_values, b = self._data()
        P, A = self._matrices(P_values, A_values)
        scale = 1e-9 * (1.0 + np.abs(A_values).max(initial=0.0))
        return (
            abs(P - sp.triu(ref["P"])).max() <= scale
            and abs(A - ref["A"]).max() <= scale
            and np.allclose(q, ref["c"], rtol=0, atol=1e-9)
            and np.allclose(b, ref["b"], rtol=0, atol=1e-9)
        )

    def solve(self):
        import clarabel

        fresh = self.solver is None or not self.solver.is_data_update_allowed()
        P_values, q, A_values, b = self._data(objective=fresh or self.objective_varies)
        primed, self._primed = self._primed, None
        if fresh:
            P, A = self._matrices(P_values, A_values)
            self.solver = clarabel.DefaultSolver(P, q, A, b, self.cones, self.settings)
        elif primed is not None and not self.objective_varies and all(
            np.array_equal(old, new) for old, new in zip(primed, (A_values, b))
        ):
            pass  # the solver was just created from exactly these data
        elif self.objective_varies:
            self.solver.update(P=P_values, q=q, A=A_values, b=b)
        else:
            self.solver.update(A=A_values, b=b)
        solution = self.solver.solve()
        status = _to_status(solution.status)
        if status not in _SUCCESS:
            return status, None, None
        x = np.asarray(solution.x)
        qp = self.qp
        U = x[self.u_cols].reshape((qp.nu, qp.H), order="F")
        E = x[self.z_cols].reshape((qp.nx, qp.H), order="F") + qp.goal_state[:, None]
        return status, U, E
