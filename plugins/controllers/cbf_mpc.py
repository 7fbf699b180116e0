"""Linear MPC with discrete control barrier functions (paper §V-A), solved by DAQP, OSQP or Clarabel.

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

Solvers (field ``solver``). The same QP is solved, in one of two equivalent forms:

* ``daqp`` (the default): the QP condensed onto the inputs (module ``cbf_condensed``: states and
  h eliminated through the linear model; 2H variables, the input bounds and one row per obstacle
  and step) solved afresh each step by the dual active-set solver DAQP (module ``cbf_solvers``;
  ``solver_options: {warm_start: true}`` keeps a workspace per episode, no faster here). Its
  solutions are exact: plans are Clarabel's to Clarabel's tolerance. Dense, its cost grows as
  H³: beyond a horizon of about 100 ``clarabel`` is faster.
* ``osqp``: the condensed QP solved by OSQP (ADMM, tolerances 1e-8), one workspace per episode
  updated in place and warm-started from the last primal and dual solution.
* ``clarabel``: the cvxpy problem (module ``cbf_qp``), built once with θ, the linearisation and
  x0 as ``cp.Parameter`` (DPP thanks to an auxiliary variable h[o, i], so ``set_theta`` never
  recompiles); each step maps the parameters to Clarabel's data with the affine map cvxpy
  compiled (checked when built; a mismatch uses ``problem.solve``) and solves a persistent
  ``clarabel.DefaultSolver`` updated in place (interior point: no warm start).

On the condensed QP a barrier row counts as met within the solver's tolerance (1e-6 m² for
DAQP, 1e-5 for OSQP), as an interior-point solver's plans meet it: a QP infeasible by less is
solved once more with its rows relaxed by half that. ``backend="cvxpy"`` calls ``problem.solve``
with the chosen solver every step (the reference). ``solver_options`` are the chosen solver's
settings, checked when the controller is built (a misspelt one is an error naming it); the
slack QP below is always Clarabel's, with ``solver_options`` only under ``solver: clarabel``.
cvxpy and Clarabel are imported only when the slack QP or ``solver: clarabel`` needs them.

Kernels (field ``kernels``). With ``daqp`` or ``osqp`` the step's own numeric work (the
condensed QP's data, the plan's states, the braking-room check, the kept plan) runs in numba
kernels (module ``cbf_kernels``) when ``kernels`` is ``numba``, or ``auto`` (the default) and
numba is installed; else in numpy, with the same plans (to 1e-12). numba is imported, and the
kernels compiled or loaded from the user's cache folder, when the controller is built, never in
a step. ``benchmarks/bench_cbf_mpc.py`` times ``act`` against the solvers called directly on
the same QPs.

Why a check beyond the horizon. The barrier condition binds only over the horizon: with a short
horizon the robot may speed towards an obstacle along a plan that is safe for H steps and end in
a state from which no input keeps it out (bounded inputs cannot brake or swerve in time; with
``horizon: 6`` in environment B the bare controller ends 0.16 m inside the toy). With ``rescue``
(the default) every solved plan is therefore checked for a way out after it, on the model
(module ``cbf_braking``: one matrix product while the plan lasts, braking step by step only
while it is clipped and an obstacle is within reach):

* if following the plan and then braking keeps every predicted position (``rescue_horizon``
  steps) outside every obstacle, the plan is applied as it is (the common case; nothing changes
  then, and the paper's runs are the same);
* else, if the slack QP below finds an entry-free plan from the state the plan's first input
  leads to, that first input is still safe to take and the plan is applied;
* else the slack QP's plan from the current state is applied (fallback ``"soft_barrier"``,
  status "optimal; cannot stop in time") when it enters no obstacle.

The slack QP ("rescue", module ``cbf_rescue``, built when first needed, where it is described)
has the same model, input bounds and barrier over ``rescue_horizon`` steps, the barrier soft
with exact L1 penalties; it is always feasible, and its plan enters no obstacle when it can.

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
from typing import Sequence

import numpy as np

from chatmpc_core import Action, ComponentError, Controller, LinearModelPlant, ParameterSpec, hookimpl
from chatmpc_plugins.controllers.cbf_params import _PAPER_THETA0, CbfMpcParams
from chatmpc_plugins.controllers.cbf_plan import keep_plan
from chatmpc_plugins.controllers.cbf_qp import _DirectClarabel, _Problem  # noqa: F401  (patched by tests)
from chatmpc_plugins.controllers.cbf_rescue import _ENTRY_TOLERANCE
from chatmpc_plugins.controllers.cbf_solvers import check_options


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
        check_options(params.solver, params.solver_options)
        # Compiled here, if at all, never in a step (module cbf_kernels).
        self._condensed = params.backend == "direct" and params.solver != "clarabel"
        self._kernels = None
        if self._condensed and params.kernels != "numpy":
            from chatmpc_plugins.controllers.cbf_condensed import compiled_kernels
            self._kernels = compiled_kernels(params.kernels)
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
            ParameterSpec(name=n, initial=float(initial[n]), lower=lower, upper=upper,
                          description=f"CBF decay rate for {n}; smaller keeps more distance")
            for n in names
        )
        self._theta = np.array([s.initial for s in self._specs], dtype=float)

        # Velocity states are those after the position; braking drives them to zero.
        self._brake = np.linalg.pinv(B[2:]) if nx > 2 else np.zeros((B.shape[1], 0))
        self._qp = None
        self._cvxpy: _Problem | None = None
        self._rescue_qp = None
        self._braking_check = None
        # Steps whose input came from the slack QP ("soft_barrier").
        self.rescues = 0
        self.compile_count = 0
        # Solves retried with tangents at the current position after the shifted plan's failed.
        self.relinearisations = 0
        # The last plan followed: inputs, positions padded with the last one (module cbf_plan).
        self._plan_u = self._plan_p = None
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
        qp = self._ensure_built()
        if isinstance(qp, _Problem):
            return qp.problem
        if self._cvxpy is None:  # the condensed solvers do without it; built for reference
            self._cvxpy = _Problem(self.A, self.B, self.goal_state, self._obstacles, self.params, self._theta)
        return self._cvxpy.problem

    @property
    def kernels(self) -> str:
        """Which code runs the step's numeric work: 'numba' (compiled kernels) or 'numpy'."""
        return "numpy" if self._kernels is None else "numba"

    @property
    def backend(self) -> str:
        """Which path solves the QP: the solver fed directly ('daqp', 'osqp', 'clarabel'), or
        'cvxpy' (problem.solve)."""
        qp = self._ensure_built()
        if not isinstance(qp, _Problem):
            return self.params.solver
        return "clarabel" if qp.direct is not None else "cvxpy"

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
        if not isinstance(qp, _Problem):
            qp.prime()  # a fresh workspace: no warm start from the last episode
        elif qp.direct is not None:
            # Clarabel keeps the scaling of the problem it was created with: create it afresh
            # from the same problem (x0, θ0, no plan) every episode, so an episode's numbers never
            # depend on what was solved before it.
            qp.set_theta(np.array([s.initial for s in self._specs], dtype=float))
            qp.load(np.asarray(x0, dtype=float), None)
            qp.direct.prime()
            qp.set_theta(self._theta)

    def act(self, x) -> Action:
        start = time.perf_counter()
        qp = self._qp if self._qp is not None else self._ensure_built()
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
            exact = E if qp.exact_states else None  # the condensed QP's plan: the model's rollout
            if not self.params.rescue or self._braking().can_stop(x, U.T, exact):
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
            plan = self._plan_p[shift : shift + self.params.horizon + 1].copy()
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
        self._plan_p, self._plan_u, u, plan = keep_plan(
            U, E, x, self.params.horizon, self.params.input_bound, self._kernels
        )
        self._since_plan = 0
        return Action(u, self._ms(start), fallback, status, plan)

    def _braking(self):
        """The braking-room check (module ``cbf_braking``), built on first use."""
        if self._braking_check is None:
            from chatmpc_plugins.controllers.cbf_braking import _Braking

            qp = self._ensure_built()
            self._braking_check = _Braking(
                self.A, self.B, qp.centers, qp.radii, self.params.rescue_horizon, self.params.input_bound,
                self._kernels,
            )
        return self._braking_check

    def _rescue(self, x: np.ndarray, inputs: np.ndarray | None):
        """(U, E, largest entry) of the slack QP, or None when it cannot be solved; linearised
        first about where the robot goes if it follows ``inputs`` and then brakes."""
        if self._rescue_qp is None:
            from chatmpc_plugins.controllers.cbf_rescue import _Rescue

            qp = self._ensure_built()
            self._rescue_qp = _Rescue(self.A, self.B, self.goal_state, qp.centers, qp.radii, self.params)
        best = self._rescue_qp.best(x, self._theta, self._braking().positions(x, inputs))
        if best is not None:
            self.rescues += 1
        return best

    @staticmethod
    def _solve(qp, x: np.ndarray, reference: np.ndarray | None):
        qp.load(x, reference)
        try:
            status, U, E = qp.solve()
        except Exception as exc:  # noqa: BLE001 - the loop must go on whatever the solver does
            return f"solver_error ({type(exc).__name__})", None, None
        # A sum is finite only if every entry is (NaN and ±inf propagate; overflow is no plan).
        if U is not None and not qp.checks_finite and not math.isfinite(U.sum() + E.sum()):
            return "solver_error (non-finite solution)", None, None
        return status, U, E

    def _ensure_built(self):
        if self._qp is None:
            args = (self.A, self.B, self.goal_state, self._obstacles, self.params, self._theta)
            from chatmpc_plugins.controllers.cbf_condensed import _Condensed

            self._qp = _Condensed(*args, kernels=self._kernels) if self._condensed else _Problem(*args)
            self.compile_count += 1
        return self._qp

    def _forget_plan(self) -> None:
        self._plan_u = self._plan_p = None
        self._since_plan = 0

    def _reference(self, shift: int) -> np.ndarray | None:
        """p̄ for predicted steps 1..H: the plan computed ``shift`` steps ago, moved on."""
        if self._plan_p is None:
            return None
        return self._plan_p[shift + 1 : shift + 1 + self.params.horizon]

    @staticmethod
    def _ms(start: float) -> float:
        return (time.perf_counter() - start) * 1e3


@hookimpl
def register_controllers(register):
    register("cbf_mpc", CbfMpc)


__all__ = ["CbfMpc", "CbfMpcParams", "register_controllers"]
