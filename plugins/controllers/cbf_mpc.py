"""Linear MPC with discrete control barrier functions (paper §V-A), solved by Clarabel.

The plant must offer ``linear_model()`` -> (A, B) with the position in the first two states.
Each step solves the QP

    min  Σ_{i=1..H} w_x |e_i|² + w_u Σ_{i=0..H-1} |u_i|² + w_T |e_H|²,   e = x - [goal, 0, ...]
    s.t. x_{i+1} = A x_i + B u_i,  |u_i|_∞ ≤ input_bound,
         h_o(x_{i+1}) ≥ (1 - θ_o) h_o(x_i)  for every obstacle o and i = 0..H-1,

with h_o(p) = |p - c_o|² - (R_o + margin)². Smaller θ_o is more cautious (SPEC erratum 4): h may only
shrink by the factor (1 - θ_o) per step.

Linearisation. h_o is convex, so its tangent at a reference point p̄ is a lower bound:
h_o(p) ≥ 2 (p̄ - c_o)·p + |c_o|² - |p̄|² - (R_o + margin)². The constraint for x_{i+1} (i ≥ 0) uses
the tangent at p̄_{i+1}; h_o(x_0) is exact. Because the tangent under-estimates h, every
predicted position keeps h_o ≥ (1 - θ_o)^i h_o(x_0) ≥ 0, and the applied step satisfies the
exact discrete CBF condition h_o(x(k+1)) ≥ (1 - θ_o) h_o(x(k)): the closed loop is forward
invariant whenever the optimiser succeeds.

Reference trajectory. p̄ is the last successful plan shifted by the number of steps since it
was computed, its last point repeated. After ``reset`` (or once the old plan is used up) there
is no plan and p̄ is the current position repeated: its tangent is well defined whenever the
robot is outside every obstacle, whereas a straight line to the goal may cross an obstacle's
centre, where the tangent vanishes and the constraint becomes infeasible. When the QP
linearised about the shifted plan fails, it is solved once more linearised about the current
position before any fallback: after θ is lowered mid-run the new path is slower than the old
plan, and the old plan's tangents (taken beside or past an obstacle) can exclude every slower
path although tangents at the current position admit one. Both are lower bounds of h, so the
retry keeps every guarantee above; ``relinearisations`` counts these retries.

Compile once. The cvxpy problem is built a single time with θ, the linearisation and x0 as
``cp.Parameter``; it is DPP thanks to an auxiliary variable h[o, i] (a parameter times a
variable), so re-solving after ``set_theta`` never recompiles. By default each step then maps
the parameter values to Clarabel's data with the affine map cvxpy compiled, updates a
persistent ``clarabel.DefaultSolver`` in place and solves it; that map is checked against
cvxpy's own problem data when it is built, and ``backend="cvxpy"`` (or any mismatch) uses
``problem.solve`` instead.

Why a check beyond the horizon. The barrier condition binds only over the horizon: with a short
horizon the robot may speed towards an obstacle along a plan that is safe for H steps and end in
a state from which no input keeps it out (bounded inputs cannot brake or swerve in time; with
``horizon: 6`` in environment B the bare controller ends 0.16 m inside the toy). With ``rescue``
(the default) every solved plan is therefore checked for a way out after it, on the model:

* if following the plan and then braking keeps every predicted position (``rescue_horizon``
  steps) outside every obstacle, the plan is applied as it is (the common case; nothing changes
  then, and the paper's runs are the same);
* else, if the slack QP below finds an entry-free plan from the state the plan's first input
  leads to, that first input is still safe to take and the plan is applied;
* else the slack QP's plan from the current state is applied (fallback ``"soft_barrier"``,
  status "optimal; cannot stop in time") when it enters no obstacle.

The slack QP ("rescue") has the same model, input bounds and barrier over ``rescue_horizon``
steps, with both barrier conditions soft and exact L1 penalties in two tiers: the decay rate
h_{i+1} ≥ (1 - θ) h_i - σ_i (1e3 per unit) and staying out h_{i+1} ≥ -ρ, ρ the deepest entry into each obstacle (1e6 per unit). It is
always feasible; it is linearised first about the plan it starts from followed by braking and then
about its own plan, up to four rounds (each round keeps or lowers the entry, as a plan is
feasible for the QP linearised about itself). When every ρ is zero its plan keeps every
predicted position outside every disc of radius R + margin (the tangents under-estimate h).

Fallback. ``act`` never raises on a solver failure (a status other than optimal /
optimal_inaccurate, an exception from the solver, or a non-finite solution) of both the solve
and its retry. Then, in this order:

1. ``"soft_barrier"``: the slack QP's plan, when it enters no obstacle.
2. ``"shifted_plan"``: while the last successful plan still has inputs left, apply its next
   input. Its predicted positions were all strictly safe, so this keeps the robot out of the
   obstacles as long as the model is exact.
3. ``"soft_barrier"`` again, when the slack QP could be solved but every plan enters: its plan
   enters least (status "... (rescue plan enters by ρ)").
4. ``"safe_stop"``: otherwise brake: the input that brings the velocity states closest to zero
   in one step (u = -v/Δt for the double integrator), clipped to ±input_bound. Braking from
   high speed may take several steps; it is a last resort, not a safety guarantee.

What is guaranteed, for an exact model: every applied input either comes from a plan whose
predicted positions satisfy the barrier (h ≥ 0 with the margin) or, with ``rescue``, from a state
the check found a way out of. An entry can only follow a state from which the slack QP finds no
entry-free plan over ``rescue_horizon`` steps; ``benchmarks/cbf_safety.py`` counts entries over
horizons 2–20 in both environments, with and without rescue.

For the double integrator the position reacts to u(k) only one step later, so h(x(k+1)) is
fixed by x(k): lowering θ while rushing at an obstacle can make the QP truly infeasible, and
the robot then follows the slack QP's plan, or the plan made under the old θ, which is safe,
until it is feasible again.

``Action.status`` carries the solver's status in cvxpy's words ("optimal", "infeasible",
"solver_error", ...).
"""

from __future__ import annotations

import math
import time
from typing import Any, Literal, Sequence

import numpy as np
from pydantic import Field, field_validator, model_validator

from chatmpc_core import Action, ComponentError, Controller, LinearModelPlant, ParameterSpec, Params, hookimpl

_PAPER_THETA0 = 0.4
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
_DEFAULT_SOLVER_OPTIONS = {"verbose": False, "max_threads": 1}
# The rescue QP's exact penalties (per m² of barrier value): a decay-rate violation is tolerated
# before any entry; both dominate the goal-tracking cost near an obstacle.
_DECAY_PENALTY = 1e3
_ENTRY_PENALTY = 1e6
# A rescue plan is accepted as keeping the obstacles out when its largest entry slack is below
# this (m², the solver's tolerance on a barrier of order R²).
_ENTRY_TOLERANCE = 1e-7
# Rounds of re-linearisation of the rescue QP about its own plan.
_RESCUE_ITERATIONS = 4


class CbfMpcParams(Params):
    horizon: int = Field(20, ge=1, le=1000, description="Prediction horizon H in steps.")
    stage_state_weight: float = Field(
        1.0, ge=0, description="Weight of |x - x_goal|² on every predicted state x(k+1..k+H)."
    )
    stage_input_weight: float = Field(
        1.0, ge=0, description="Weight of |u|² on every predicted input u(k..k+H-1)."
    )
    terminal_weight: float = Field(
        1000.0, ge=0, description="Extra weight of |x - x_goal|² on the last state x(k+H)."
    )
    input_bound: float = Field(
        1.0, gt=0, description="Bound on every input component, |u_i| ≤ bound."
    )
    margin: float = Field(
        0.05,
        ge=0,
        description=(
            "Clearance (m) added to every obstacle radius in the barrier. The CBF holds at the "
            "samples only; a straight step of length s between two points outside a disc of "
            "radius sqrt(R² + s²/4) stays outside the disc of radius R, so 0.05 keeps the "
            "continuous path out for steps up to 0.46 m (2.3 m/s at Δt = 0.2) when R = 0.5. "
            "0 is the paper's barrier exactly."
        ),
    )
    theta0: float | dict[str, float] = Field(
        _PAPER_THETA0,
        description=(
            "Initial CBF decay rate θ for every obstacle, or a mapping obstacle name → θ "
            f"(obstacles it does not name start at {_PAPER_THETA0}, clamped to the bounds)."
        ),
    )
    theta_bounds: tuple[float, float] = Field(
        (0.01, 1.0),
        description="Designer bounds (lower, upper) on every θ; 0 < lower ≤ upper ≤ 1.",
    )
    solver_options: dict[str, Any] = Field(
        default_factory=dict,
        description="Clarabel settings (e.g. max_iter, tol_gap_abs), passed to the solver as is.",
    )
    rescue: bool = Field(
        True,
        description=(
            "Check every plan for a way out after it and solve the slack QP when the barrier QP "
            "is infeasible (see the module's 'Fallback'); false: the bare controller."
        ),
    )
    rescue_horizon: int = Field(
        20,
        ge=1,
        le=200,
        description=(
            "Horizon (steps) of the slack QP solved when the barrier QP is infeasible; longer "
            "than the controller's own so that it sees far enough to brake or swerve."
        ),
    )
    backend: Literal["clarabel", "cvxpy"] = Field(
        "clarabel",
        description=(
            "'clarabel': feed cvxpy's compiled problem data to a persistent Clarabel solver "
            "(fast); 'cvxpy': call problem.solve every step (reference)."
        ),
    )

    @field_validator("theta_bounds")
    @classmethod
    def _bounds_in_unit_interval(cls, value: tuple[float, float]) -> tuple[float, float]:
        lower, upper = value
        if not 0 < lower <= upper <= 1:
            raise ValueError(
                f"theta_bounds must satisfy 0 < lower ≤ upper ≤ 1 (θ = 0 forbids any approach "
                f"and θ > 1 lets h change sign in one step); got ({lower}, {upper})"
            )
        return value

    @model_validator(mode="after")
    def _theta0_within_bounds(self) -> "CbfMpcParams":
        lower, upper = self.theta_bounds
        values = self.theta0.items() if isinstance(self.theta0, dict) else [("theta0", self.theta0)]
        for name, value in values:
            if not lower <= value <= upper:
                raise ValueError(
                    f"theta0 for {name!r} is {value}, outside theta_bounds [{lower}, {upper}]"
                )
        return self


def _clarabel_settings(options: dict[str, Any]):
    import clarabel

    settings = clarabel.DefaultSettings()
    for key, value in options.items():
        default = getattr(settings, key, None)
        if isinstance(value, float) and not (math.isfinite(value) or (key == "time_limit" and value > 0)):
            raise ComponentError(f"must be a finite number, got {value}", f"solver_options.{key}")
        if isinstance(value, int) and not isinstance(value, bool) and isinstance(default, int) and value < 0:
            raise ComponentError(f"must be 0 or more, got {value}", f"solver_options.{key}")
        try:
            setattr(settings, key, value)
        except (AttributeError, TypeError, ValueError, OverflowError) as exc:
            raise ComponentError(f"invalid Clarabel setting {value!r}: {exc}", f"solver_options.{key}") from None
    return settings


def _to_status(raw: Any) -> str:
    text = str(raw)
    if text in _CLARABEL_STATUS:
        return _CLARABEL_STATUS[text]
    return "solver_error"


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
            h = cp.Variable((n, H + 1), name="h")
            spread = np.ones((n, 1))
            keep = cp.reshape(1 - self.theta, (n, 1), order="F") @ np.ones((1, H))
            constraints += [
                h[:, 0] == self.h0,
                h[:, 1:]
                == cp.multiply(self.gx, spread @ E[0:1, :])
                + cp.multiply(self.gy, spread @ E[1:2, :])
                + self.bconst,
                h[:, 1:] >= cp.multiply(keep, h[:, :-1]),
            ]

        weights = np.full((nx, H), params.stage_state_weight)
        weights[:, -1] += params.terminal_weight
        objective = cp.quad_form(self.z, sp.diags(weights.ravel(order="F")), assume_PSD=True)
        objective = objective + params.stage_input_weight * cp.sum_squares(self.U)
        self.problem = cp.Problem(cp.Minimize(objective), constraints)

        self.solver_options = {**_DEFAULT_SOLVER_OPTIONS, **params.solver_options}
        self.values: dict[int, np.ndarray] = {}
        self.set_theta(theta)
        # cvxpy needs values to compile; the first act overwrites them.
        self.load(goal_state + 1.0, None)
        self.sync()
        self.direct = None
        if params.backend == "clarabel":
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
        self.problem.solve(solver=cp.CLARABEL, **self.solver_options)
        status = self.problem.status
        if status not in _SUCCESS or self.U.value is None:
            return status, None, None
        E = np.reshape(self.z.value, (self.nx, self.H), order="F") + self.goal_state[:, None]
        return status, np.array(self.U.value), E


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
        self.A, self.B, self.H, self.n = A, B, H, n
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
        h = cp.Variable((n, H + 1), name="h")
        spread = np.ones((n, 1))
        keep = cp.reshape(1 - self.theta, (n, 1), order="F") @ np.ones((1, H))
        constraints += [
            h[:, 0] == self.h0,
            h[:, 1:]
            == cp.multiply(self.gx, spread @ self.z[0:1, :])
            + cp.multiply(self.gy, spread @ self.z[1:2, :])
            + self.bconst,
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
        self.solver_options = {**_DEFAULT_SOLVER_OPTIONS, **params.solver_options}
        # Velocity states are those after the position; braking drives them to zero.
        self._brake = np.linalg.pinv(B[2:]) if nx > 2 else np.zeros((nu, 0))

    def rollout(self, x: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """Positions (H, 2) of x(1..H) under ``inputs`` (then braking once they run out)."""
        out = np.empty((self.H, 2))
        for i in range(self.H):
            if i < len(inputs):
                u = inputs[i]
            else:
                u = np.clip(-self._brake @ (self.A[2:] @ x), -self.bound, self.bound)
            x = self.A @ x + self.B @ u
            out[i] = x[:2]
        return out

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


class CbfMpc(Controller):
    """CBF-MPC whose θ (one decay rate per recognised obstacle) the user retunes by chat."""

    Params = CbfMpcParams
    requires = {"plant": LinearModelPlant}

    def __init__(self, params: CbfMpcParams, context) -> None:
        super().__init__(params, context)
        plant = context.plant
        if not isinstance(plant, LinearModelPlant):  # built by hand, outside the builder
            raise ComponentError(
                "the cbf_mpc controller needs a plant with a linear model (a linear_model() "
                f"method returning (A, B)); got {type(plant).__name__}", "type"
            )
        A, B = (np.asarray(m, dtype=float) for m in plant.linear_model())
        square = A.ndim == 2 and A.shape[0] == A.shape[1] >= 2
        if not (square and B.ndim == 2 and B.shape[0] == A.shape[0]):
            raise ValueError(
                f"cbf_mpc: linear_model() must give A (n, n) with n ≥ 2 and B (n, m); got "
                f"A {A.shape}, B {B.shape}"
            )
        self.A, self.B = A, B
        # A misspelt setting must stop the run here, not turn every step into a fallback.
        _clarabel_settings({**_DEFAULT_SOLVER_OPTIONS, **params.solver_options})
        nx = A.shape[0]
        self.goal_state = np.zeros(nx)
        self.goal_state[:2] = context.environment.goal

        self._obstacles = tuple(context.environment.recognized)
        names = [o.name for o in self._obstacles]
        if len(set(names)) != len(names):
            raise ValueError(f"cbf_mpc: obstacle names must be unique, got {names}")
        lower, upper = params.theta_bounds
        theta0 = params.theta0
        if isinstance(theta0, dict):
            unknown = sorted(set(theta0) - set(names))
            if unknown:
                raise ComponentError(
                    f"names obstacles that are not recognised: {unknown} (known: {names})", "theta0"
                )
            initial = {n: theta0.get(n, min(max(_PAPER_THETA0, lower), upper)) for n in names}
        else:
            initial = {n: float(theta0) for n in names}
        self._specs = tuple(
            ParameterSpec(
                name=n,
                initial=float(initial[n]),
                lower=lower,
                upper=upper,
                description=f"CBF decay rate for {n}; smaller keeps more distance",
            )
            for n in names
        )
        self._theta = np.array([s.initial for s in self._specs], dtype=float)

        # Velocity states are those after the position; braking drives them to zero.
        self._brake = np.linalg.pinv(B[2:]) if nx > 2 else np.zeros((B.shape[1], 0))
        self._qp: _Problem | None = None
        self._rescue_qp: _Rescue | None = None
        # Steps whose input came from the slack QP ("soft_barrier").
        self.rescues = 0
        self.compile_count = 0
        # Solves retried with tangents at the current position after the shifted plan's failed.
        self.relinearisations = 0
        self._plan_u: np.ndarray | None = None
        self._plan_p: np.ndarray | None = None
        self._since_plan = 0

    # --- Controller -------------------------------------------------------------------------

    def parameters(self) -> Sequence[ParameterSpec]:
        return self._specs

    @property
    def theta(self) -> dict[str, float]:
        return {s.name: float(v) for s, v in zip(self._specs, self._theta)}

    @property
    def problem(self):
        """The cvxpy problem (built on first use, then reused for the whole run)."""
        return self._ensure_built().problem

    @property
    def backend(self) -> str:
        """Which path solves the QP: 'clarabel' (direct) or 'cvxpy' (problem.solve)."""
        return "clarabel" if self._ensure_built().direct is not None else "cvxpy"

    def set_theta(self, theta, x) -> None:
        index = {s.name: i for i, s in enumerate(self._specs)}
        unknown = sorted(set(theta) - set(index))
        if unknown:
            raise KeyError(f"cbf_mpc has no parameter {unknown}; it has {list(index)}")
        bad = {name: value for name, value in theta.items() if not np.isfinite(value)}
        if bad:
            raise ValueError(f"cbf_mpc: θ must be finite, got {bad}")
        for name, value in theta.items():
            self._theta[index[name]] = self._specs[index[name]].clamp(float(value))
        if self._qp is not None:
            self._qp.set_theta(self._theta)

    def describe_change(self, name: str, before: float, after: float) -> str | None:
        """θ_o is the barrier's decay rate: h_o may shrink by at most the fraction θ_o per step."""
        if before == after or name not in {s.name for s in self._specs}:
            return None
        how = "faster and closer" if after > before else "only more slowly, keeping more distance"
        return (
            f"may approach the {name} {how}: each step the margin to it may shrink by at most "
            f"{100 * after:.0f}% instead of {100 * before:.0f}%"
        )

    def reset(self, x0) -> None:
        qp = self._ensure_built()
        self._forget_plan()
        if qp.direct is not None:
            # Clarabel keeps the scaling of the problem it was created with: create it afresh
            # from the same problem (x0, θ0, no plan) every episode, so an episode's numbers never
            # depend on what was solved before it.
            qp.set_theta(np.array([s.initial for s in self._specs], dtype=float))
            qp.load(np.asarray(x0, dtype=float), None)
            qp.direct.prime()
            qp.set_theta(self._theta)

    def act(self, x) -> Action:
        start = time.perf_counter()
        qp = self._ensure_built()
        x = np.asarray(x, dtype=float)
        shift = self._since_plan + 1
        reference = self._reference(shift)
        status, U, E = self._solve(qp, x, reference)
        if U is None and reference is not None:
            # Tangents about a plan the robot no longer follows (θ just lowered, say) can exclude
            # every slower path; tangents at the current position are valid bounds too.
            status, U, E = self._solve(qp, x, None)
            self.relinearisations += 1

        if U is not None:
            if not self.params.rescue or self._can_stop(x, U.T):
                return self._adopt(U, E, x, start, None, status)
            # Braking after the plan would not do: is there still a way out from where its
            # first input leads? Then that input is safe to take.
            after = self.A @ x + self.B @ U[:, 0]
            onward = self._rescue(after, U[:, 1:].T)
            if onward is not None and onward[2] <= _ENTRY_TOLERANCE:
                return self._adopt(U, E, x, start, None, status)
            # The plan is safe over its horizon but ends too fast to stop or swerve afterwards.
            rescue = self._rescue(x, U.T)
            if rescue is not None and rescue[2] <= _ENTRY_TOLERANCE:
                return self._adopt(
                    rescue[0], rescue[1], x, start, "soft_barrier", f"{status}; cannot stop in time"
                )
            return self._adopt(U, E, x, start, None, status)

        rest = self._plan_u[shift:] if self._plan_u is not None else None
        rescue = self._rescue(x, rest) if self.params.rescue else None
        if rescue is not None and rescue[2] <= _ENTRY_TOLERANCE:
            return self._adopt(rescue[0], rescue[1], x, start, "soft_barrier", status)

        if self._plan_u is not None and shift < len(self._plan_u):
            self._since_plan = shift
            u = self._plan_u[shift].copy()
            plan = self._plan_p[np.minimum(np.arange(shift, shift + qp.H + 1), len(self._plan_p) - 1)]
            return Action(u, self._ms(start), "shifted_plan", status, plan)

        if rescue is not None:
            # No plan keeps the obstacles out any more: the rescue plan enters least.
            return self._adopt(
                rescue[0], rescue[1], x, start, "soft_barrier",
                f"{status} (rescue plan enters by {rescue[2]:.3g})",
            )

        self._forget_plan()
        bound = self.params.input_bound
        u = np.clip(-self._brake @ (self.A[2:] @ x), -bound, bound)
        return Action(u, self._ms(start), "safe_stop", status, None)

    # --- internals ----------------------------------------------------------------------------

    def _adopt(self, U, E, x, start, fallback, status) -> Action:
        """Follow a freshly solved plan: keep it for the shifted-plan fallback, apply u_0."""
        plan_p = np.vstack([x[:2], E[:2].T])
        self._plan_u, self._plan_p, self._since_plan = U.T.copy(), plan_p, 0
        u = np.clip(U[:, 0], -self.params.input_bound, self.params.input_bound)
        return Action(u, self._ms(start), fallback, status, plan_p.copy())

    def _rescue_problem(self) -> _Rescue:
        if self._rescue_qp is None:
            qp = self._qp
            self._rescue_qp = _Rescue(
                self.A, self.B, self.goal_state, qp.centers, qp.radii, self.params
            )
        return self._rescue_qp

    def _can_stop(self, x: np.ndarray, inputs: np.ndarray) -> bool:
        """Whether following ``inputs`` from x and then braking keeps every position outside
        every obstacle (with its margin) for ``rescue_horizon`` steps, on the exact model."""
        if not self._obstacles:
            return True
        rescue = self._rescue_problem()
        p = rescue.rollout(x, inputs)
        d2 = ((p[:, None, :] - rescue.centers[None, :, :]) ** 2).sum(axis=2)
        return bool(np.all(d2 >= rescue.radii[None, :] ** 2))

    def _rescue(self, x: np.ndarray, inputs: np.ndarray | None):
        """(U, E, largest entry) of the slack QP, or None when it cannot be solved.

        Sequential convex programming: linearised first about where the robot goes if it
        follows the rest of its last plan and then brakes, then about its own last plan, up to
        ``_RESCUE_ITERATIONS`` times. A plan is feasible for the QP linearised about itself with
        no more slack (the tangent at p̄ equals h(p̄)), so every round keeps or lowers the entry;
        it stops once no obstacle is entered.
        """
        rescue = self._rescue_problem()
        reference = rescue.rollout(x, np.zeros((0, self.B.shape[1])) if inputs is None else inputs)
        best = None
        for _ in range(_RESCUE_ITERATIONS):
            try:
                found = rescue.solve(x, self._theta, reference)
            except Exception:  # noqa: BLE001 - the loop must go on whatever the solver does
                found = None
            if found is None:
                break
            if best is None or found[2] < best[2]:
                best = found
            if found[2] <= _ENTRY_TOLERANCE:
                break
            reference = found[1][:2].T
        if best is not None:
            self.rescues += 1
        return best

    @staticmethod
    def _solve(qp: _Problem, x: np.ndarray, reference: np.ndarray | None):
        qp.load(x, reference)
        try:
            status, U, E = qp.solve()
        except Exception as exc:  # noqa: BLE001 - the loop must go on whatever the solver does
            return f"solver_error ({type(exc).__name__})", None, None
        if U is not None and not (np.all(np.isfinite(U)) and np.all(np.isfinite(E))):
            return "solver_error (non-finite solution)", None, None
        return status, U, E

    def _ensure_built(self) -> _Problem:
        if self._qp is None:
            self._qp = _Problem(
                self.A, self.B, self.goal_state, self._obstacles, self.params, self._theta
            )
            self.compile_count += 1
        return self._qp

    def _forget_plan(self) -> None:
        self._plan_u = self._plan_p = None
        self._since_plan = 0

    def _reference(self, shift: int) -> np.ndarray | None:
        """p̄ for predicted steps 1..H: the plan computed ``shift`` steps ago, moved on."""
        if self._plan_p is None:
            return None
        last = len(self._plan_p) - 1
        return self._plan_p[np.minimum(np.arange(1, self.params.horizon + 1) + shift, last)]

    @staticmethod
    def _ms(start: float) -> float:
        return (time.perf_counter() - start) * 1e3


@hookimpl
def register_controllers(register):
    register("cbf_mpc", CbfMpc)


__all__ = ["CbfMpc", "CbfMpcParams", "register_controllers"]
