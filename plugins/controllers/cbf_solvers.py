"""QP solvers for the condensed CBF-MPC problem (``cbf_condensed``), warm-started where it pays.

Every adapter takes the QP  min ½ uᵀ P u + qᵀ u  s.t.  -b ≤ u ≤ b,  G u ≥ l  with P fixed for
the run; a kept workspace lasts one episode, its q, G and l updated in place:

* ``daqp``: the dual active-set solver DAQP (dense), a fresh solve every step (faster here than a
  kept workspace; ``warm_start: true`` keeps one, started from the last active set).
* ``osqp``: the ADMM solver OSQP (sparse, with G's pattern kept dense so that every step's
  data fit it), started from the last primal and dual solution.

Statuses are reported in cvxpy's words ("optimal", "infeasible", "user_limit", ...), as the
Clarabel path does. Settings (``solver_options``) are checked when the controller is built.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from chatmpc_core import ComponentError

# Bounds this large are "no bound" for DAQP.
_DAQP_INF = 1e30
_DAQP_STATUS = {1: "optimal", 2: "optimal", -1: "infeasible", -3: "unbounded", -4: "user_limit", -6: "infeasible"}
# DAQP settings that must not be negative (eps_prox, eta_prox and eq_reduction may be: automatic).
_DAQP_NONNEGATIVE = {"primal_tol", "dual_tol", "zero_tol", "pivot_tol", "progress_tol", "cycle_tol",
                     "iter_limit", "fval_bound", "rho_soft", "w_soft", "rel_subopt", "abs_subopt",
                     "sing_tol", "refactor_tol", "time_limit", "presolve"}
# OSQP's default tolerances (1e-3) leave plans centimetres from the optimum; these keep them
# within 1e-6 of an interior-point solution. Polishing is off: it prints on every solve.
_OSQP_DEFAULTS = {"verbose": False, "eps_abs": 1e-8, "eps_rel": 1e-8, "max_iter": 20000,
                  "polishing": False, "warm_starting": True}
_OSQP_STATUS = {
    "OSQP_SOLVED": "optimal",
    "OSQP_SOLVED_INACCURATE": "optimal_inaccurate",
    "OSQP_PRIMAL_INFEASIBLE": "infeasible",
    "OSQP_PRIMAL_INFEASIBLE_INACCURATE": "infeasible_inaccurate",
    "OSQP_DUAL_INFEASIBLE": "unbounded",
    "OSQP_DUAL_INFEASIBLE_INACCURATE": "unbounded_inaccurate",
    "OSQP_MAX_ITER_REACHED": "user_limit",
    "OSQP_TIME_LIMIT_REACHED": "user_limit",
}


_DEFAULT_SOLVER_OPTIONS = {"verbose": False, "max_threads": 1}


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


def _number(key: str, value: Any, solver: str) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ComponentError(f"{solver} setting {key!r} must be a number, got {value!r}", f"solver_options.{key}")
    if not math.isfinite(value):
        raise ComponentError(f"{solver} setting {key!r} must be a finite number, got {value}", f"solver_options.{key}")


def _clarabel_hint(key: str, solver: str) -> str:
    """A pointer for settings written for Clarabel, the solver before ``solver`` existed."""
    try:
        import clarabel
    except ImportError:
        return ""
    if not hasattr(clarabel.DefaultSettings(), key):
        return ""
    return f"; it is a Clarabel setting, and the solver is {solver!r} (set solver: clarabel to use it)"


def daqp_settings(options: dict[str, Any]) -> tuple[dict[str, Any], bool]:
    """(DAQP settings, warm_start) from the options; a ComponentError names a misspelt or
    invalid one. ``warm_start`` is this adapter's own option, not DAQP's."""
    try:
        import daqp
    except ImportError:
        raise ComponentError("solver 'daqp' needs the daqp package (pip install daqp)", "solver") from None
    settings = dict(options)
    warm = settings.pop("warm_start", False)
    if not isinstance(warm, bool):
        raise ComponentError(f"'warm_start' must be true or false, got {warm!r}", "solver_options.warm_start")
    known = daqp.Model().settings
    for key, value in settings.items():
        if key not in known:
            raise ComponentError(
                f"{key!r} is not a DAQP setting (known: warm_start, {', '.join(sorted(known))})"
                + _clarabel_hint(key, "daqp"),
                f"solver_options.{key}",
            )
        _number(key, value, "DAQP")
        if key in _DAQP_NONNEGATIVE and value < 0:
            raise ComponentError(f"DAQP setting {key!r} must be 0 or more, got {value}", f"solver_options.{key}")
        if isinstance(known[key], int) and not isinstance(value, int):
            raise ComponentError(f"DAQP setting {key!r} must be an integer, got {value!r}", f"solver_options.{key}")
        try:  # both ways of calling DAQP must take it
            daqp.solve(np.eye(1), np.zeros(1), np.zeros((0, 1)), np.ones(1), -np.ones(1), **{key: value})
        except TypeError as exc:
            raise ComponentError(f"DAQP does not take {key!r} here ({exc})", f"solver_options.{key}") from None
    return settings, warm


def osqp_settings(options: dict[str, Any]) -> dict[str, Any]:
    """Defaults plus the options as OSQP settings, tried on a tiny problem; a ComponentError
    names a misspelt or invalid one."""
    try:
        import osqp
        import scipy.sparse as sp
    except ImportError:
        raise ComponentError("solver 'osqp' needs the osqp package (pip install osqp)", "solver") from None
    settings = {**_OSQP_DEFAULTS, **options}
    eye = sp.identity(1, format="csc")
    tiny = osqp.OSQP()
    tiny.setup(eye, np.zeros(1), eye, -np.ones(1), np.ones(1), **_OSQP_DEFAULTS)
    known = {name for name in dir(tiny.settings) if not name.startswith("_")}
    for key, value in options.items():
        if key not in known:
            raise ComponentError(f"{key!r} is not an OSQP setting" + _clarabel_hint(key, "osqp"), f"solver_options.{key}")
        if not isinstance(value, bool):
            _number(key, value, "OSQP")
        try:  # OSQP checks the ranges itself (max_iter > 0, eps_abs ≥ 0, ...)
            osqp.OSQP().setup(eye, np.zeros(1), eye, -np.ones(1), np.ones(1), **{**_OSQP_DEFAULTS, key: value})
        except Exception as exc:  # noqa: BLE001 - OSQP raises its own exception types
            raise ComponentError(f"OSQP rejected {key}={value!r} ({type(exc).__name__} {exc})", f"solver_options.{key}") from None
    return settings


def _csc(data, indices, indptr, shape):
    import scipy.sparse as sp

    return sp.csc_matrix(
        (np.asarray(data, dtype=float), np.asarray(indices, dtype=np.int32), np.asarray(indptr, dtype=np.int32)),
        shape=shape,
    )


class _Daqp:
    """DAQP on the condensed QP.

    By default every step is a fresh ``daqp.solve`` (setup and solve): on this QP that is about as
    fast as updating a kept ``daqp.Model`` in place, or faster (17 µs against 21 µs at horizon
    20, 7 µs against 5.5 µs at horizon 8): a new G makes DAQP rebuild its factors anyway, and
    the warm start saves only one or two iterations. ``solver_options: {warm_start: true}``
    keeps one ``daqp.Model`` per episode, updated in place and started from the last active set.
    """

    # How far a barrier row may miss (m²): DAQP's default primal tolerance.
    tolerance = 1e-6

    def __init__(self, qp, options: dict[str, Any]) -> None:
        self.settings, self.warm = daqp_settings(options)
        self.P = np.ascontiguousarray(qp.P)
        self.nvar = qp.nvar
        self.bupper = np.concatenate([np.full(qp.nvar, qp.bound), np.full(qp.m, _DAQP_INF)])
        # The QP writes its rows' bounds into this buffer itself (after the inputs' bounds):
        # a step copies nothing on the way to DAQP.
        self.blower = qp.bounded_lower
        self._in_place = qp.lower
        self.model = None
        self.fresh = True
        import daqp

        self._daqp = daqp  # its solve looked up at every call (tests patch it)

    def solve(self, q: np.ndarray, G: np.ndarray, lower: np.ndarray):
        if lower is not self._in_place:  # the retry's relaxed bounds
            self.blower[self.nvar :] = lower
        if not self.warm:
            if self.settings:
                u, _, exitflag, _ = self._daqp.solve(self.P, q, G, self.bupper, self.blower, **self.settings)
            else:  # an empty ** costs as much as the rest of this method
                u, _, exitflag, _ = self._daqp.solve(self.P, q, G, self.bupper, self.blower)
        elif self.fresh or self.model is None:
            import daqp

            self.fresh, self.model = False, None
            model = daqp.Model()
            model.settings = self.settings
            flag, _ = model.setup(self.P, q, G, self.bupper, self.blower)
            if flag < 0:
                return _DAQP_STATUS.get(flag, "solver_error"), None
            self.model = model
            u, _, exitflag, _ = model.solve()
        else:
            flag = self.model.update(f=q, A=G, blower=self.blower)
            if flag < 0:
                self.fresh = True
                return _DAQP_STATUS.get(flag, "solver_error"), None
            u, _, exitflag, _ = self.model.solve()
        if exitflag < 0:
            self.fresh = True  # no warm start from a failed solve
        return _DAQP_STATUS.get(exitflag, "solver_error"), (u if exitflag > 0 else None)


class _Osqp:
    """OSQP on the condensed QP: one ``osqp.OSQP`` per episode, updated in place."""

    # How far a barrier row may miss (m²): ADMM meets a row to about eps_rel |G u|, with |G u| up
    # to a few hundred here.
    tolerance = 1e-5

    def __init__(self, qp, options: dict[str, Any]) -> None:
        self.settings = osqp_settings(options)
        import scipy.sparse as sp

        nvar, m = qp.nvar, qp.m
        self.P = sp.triu(sp.csc_matrix(qp.P), format="csc")
        self.P = _csc(self.P.data, self.P.indices, self.P.indptr, self.P.shape)
        # A = [I; G] column by column: the identity's entry, then every row of G.
        self.shape = (nvar + m, nvar)
        column_rows = np.concatenate([[0], nvar + np.arange(m)])
        self.indices = (column_rows[None, :] + np.c_[np.arange(nvar), np.zeros((nvar, m), dtype=int)]).ravel()
        self.indptr = np.arange(nvar + 1) * (m + 1)
        self.values = np.ones((m + 1, nvar))
        self.l = np.concatenate([np.full(nvar, -qp.bound), np.zeros(m)])
        self.u = np.concatenate([np.full(nvar, qp.bound), np.full(m, np.inf)])
        self.nvar = nvar
        self.solver = None
        self.fresh = True

    def solve(self, q: np.ndarray, G: np.ndarray, lower: np.ndarray):
        import osqp

        self.values[1:] = G
        Ax = self.values.ravel(order="F")
        self.l[self.nvar :] = lower
        if self.fresh or self.solver is None:
            self.fresh = False
            self.solver = osqp.OSQP()
            self.solver.setup(self.P, q, _csc(Ax, self.indices, self.indptr, self.shape), self.l, self.u, **self.settings)
        else:
            self.solver.update(q=q, l=self.l, Ax=Ax)
        result = self.solver.solve(raise_error=False)
        status = _osqp_status(result.info.status_val)
        if status not in ("optimal", "optimal_inaccurate"):
            self.fresh = True
            return status, None
        return status, np.array(result.x)


_OSQP_BY_VALUE: dict[int, str] = {}


def _osqp_status(value: int) -> str:
    if not _OSQP_BY_VALUE:
        import osqp

        _OSQP_BY_VALUE.update({int(getattr(osqp.SolverStatus, k)): v for k, v in _OSQP_STATUS.items()})
    return _OSQP_BY_VALUE.get(int(value), "solver_error")


ADAPTERS = {"daqp": _Daqp, "osqp": _Osqp}


def check_options(solver: str, options: dict[str, Any]) -> None:
    """Raise a ComponentError naming the first setting the solver would not take."""
    if solver == "daqp":
        daqp_settings(options)
    elif solver == "osqp":
        osqp_settings(options)
    else:

        _clarabel_settings({**_DEFAULT_SOLVER_OPTIONS, **options})


def cvxpy_options(solver: str, options: dict[str, Any]) -> dict[str, Any]:
    """Keyword arguments of ``problem.solve`` for the solver with the controller's settings."""
    if solver == "osqp":
        return {**{k: v for k, v in _OSQP_DEFAULTS.items() if k != "warm_starting"}, **options}
    if solver == "daqp":
        return daqp_settings(options)[0]

    return {**_DEFAULT_SOLVER_OPTIONS, **options}
